# docs/MODEL.md 5 variant: printed f1 = 5.6 N/bar (I-4). Expected 26.6/43.8 deg: nothing moves.
base: ../default.yaml

model:
  pma:
    f1_n_per_bar: 5.6           # printed 5.6 x10^0 N/bar
