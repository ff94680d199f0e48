# docs/MODEL.md 5 variant: printed M11 = k1 + k2 + ... (I-1). Expected 0.31/0.36 deg (energy not conserved).
base: ../default.yaml

model:
  mass_matrix: paper            # printed M11
