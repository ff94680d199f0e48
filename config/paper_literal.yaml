# Every value as printed in the paper (Cao et al. 2018, Table I and eq. 7, 13), for comparison.
# docs/MODEL.md I-5: this model is ill-posed (indefinite mass matrix near theta2 = 0 with 23 kg and
# the printed M11) and diverges after about 0.05 s. Values the paper never gives (l1, l2, P0,
# alpha, gains, reference) stay at the project defaults.
base: default.yaml

model:
  convention: paper             # angles from the horizontal, as the cos() gravity terms imply (I-6)
  mass_matrix: paper            # printed M11 = k1 + k2 + ... (I-1: Lagrangian has 2 k2)
  tau1_sign: paper              # printed tau1 with + b1b dxb (I-3)
  links:
    m2_kg: 23.0                 # printed "2.3 (x10^1) kg" (I-5: typo for 2.3 kg)
  pma:
    f1_n_per_bar: 5.6           # printed "5.6 (x10^0) N/bar" (I-4: 100x too small)
