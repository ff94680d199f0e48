# docs/MODEL.md 5 step test: (10, 20) -> (40, 65) deg at 5 s with the controller holding the start
# posture from t = 0. Expected: PSMC overshoot 0.000/0.000 deg, 0.5-deg settling 0.85/0.92 s.
base: ../default.yaml

reference:
  type: step                    # reference.step of default.yaml: (10, 20) -> (40, 65) deg at 5 s
experiment:
  control_start_s: 0.0          # hold the start posture, do not let the leg swing down first
  initial_position_deg:         # at rest on the step's initial value
    hip: 10.0                   # [deg]
    knee: 20.0                  # [deg]
