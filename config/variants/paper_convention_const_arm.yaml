# docs/MODEL.md 5 variant: paper convention with a constant arm (I-6, I-7). Expected 0.26/0.35 deg.
base: ../default.yaml

model:
  convention: paper             # psi = theta
  moment_arm: const             # r
