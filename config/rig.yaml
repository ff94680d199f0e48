# A simulated "real exoskeleton" (docs/MODEL.md section 6): the nominal model plus valve and line
# dynamics, encoder quantisation and a parameter set that differs from the nominal one, so that
# replaying a recorded bag through the nominal model shows amplitude and phase differences like
# the paper's Fig. 8 and identification has something real to recover.
base: default.yaml

rig:
  enabled: true                 # Plant(cfg) follows this; Plant(cfg, rig=False) is still nominal
  valve:
    time_constant_s: 0.030      # proportional pressure valve + line: tens of ms
    transport_delay_s: 0.003    # a few ms of line delay (6 steps of 0.5 ms)
    supply_min_bar: 0.0         # atmosphere
    supply_max_bar: 8.0         # supply / common PMA rating
  encoder:
    counts_per_rev: 4096        # 0.088 deg quantisation
    noise_std_rad: 0.0          # an optical encoder has no analog noise; quantisation only
    seed: 1                     # used only with noise_std_rad > 0
  model_overrides:              # the rig's true parameters, a few percent off Table I
    pma.f1_n_per_bar: 540.0     # -3.6 % force gain
    pma.k0_n_per_m: 23500.0     # +3.1 % stiffness
    pma.b0_inflation_n_s_per_m: 4200.0  # +4 % damping
    pma.b0_deflation_n_s_per_m: 2300.0  # -4 % damping
    alpha.alpha0: 0.1           # alpha = 0.1 + 0.9 cos(theta1) instead of cos(theta1) (I-9: alpha unknown)
    alpha.alpha1: 0.9           # (nominal alpha1 = 1)
