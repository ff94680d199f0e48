# docs/MODEL.md 5 variant: paper angle convention (from the horizontal, I-6). Expected: hip stuck below 0 deg, RMS 29.6 deg.
base: ../default.yaml

model:
  convention: paper             # psi = theta, no anatomical mapping
