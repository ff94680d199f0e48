# docs/MODEL.md 5: PID baseline with the PSMC gains, clipped to +-F, no anti-windup.
# Expected: identical to PSMC after the start-up on the sinusoid (0.31/0.36 deg RMS).
base: ../default.yaml

controller:
  type: pid                     # clipped PID, no anti-windup
