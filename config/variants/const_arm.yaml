# docs/MODEL.md 5 variant: constant moment arm r (pulley, consistent with eq. 4; I-7). Expected hip/knee RMS 0.29/0.37 deg.
base: ../default.yaml

model:
  moment_arm: const             # r instead of r|sin theta|
