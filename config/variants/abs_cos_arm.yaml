# docs/MODEL.md 5 variant: moment arm r|cos theta| (perpendicular lever at 0; I-7). Expected 0.29/0.37 deg.
base: ../default.yaml

model:
  moment_arm: abs_cos           # r|cos theta| instead of r|sin theta|
