# docs/MODEL.md 5 variant: muscles cannot push (I-8). Expected 0.31/0.36 deg.
base: ../default.yaml

model:
  tension_only: true            # negative muscle forces clipped to 0
