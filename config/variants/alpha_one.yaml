# docs/MODEL.md 5 variant: alpha = 1 (I-9). Expected 0.31/0.36 deg.
base: ../default.yaml

model:
  alpha:
    mode: const                 # alpha = alpha0
    alpha0: 1.0                 # alpha = 1: knee torque passed through unchanged
