# docs/MODEL.md 5 variant: alpha = cos(theta2) (I-9). Expected 0.31/0.36 deg (knee 0.364).
base: ../default.yaml

model:
  alpha:
    mode: cos_knee              # alpha = alpha0 + alpha1 cos(theta2)
