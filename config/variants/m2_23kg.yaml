# docs/MODEL.md 5 variant: printed shank mass 23 kg (I-5). Expected 2.26/0.60 deg, saturated 33 %/11 %.
base: ../default.yaml

model:
  links:
    m2_kg: 23.0                 # printed 2.3 x10^1 kg
