# docs/MODEL.md 5 step test with the PID baseline (same gains, clipped to +-F, no anti-windup).
# Expected: overshoot 11.1/8.5 deg from windup at the clip, settling 0.93/1.11 s.
base: step_test.yaml

controller:
  type: pid                     # clipped PID, no anti-windup (Kikuuwe's comparison)
