# docs/MODEL.md 5 variant: damping set chosen by the sign of dDP/dt (I-11). Expected 0.31/0.36 deg.
base: ../default.yaml

model:
  damping: switch               # a inflates while DP rises
