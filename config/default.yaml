# Project default configuration: the settled defaults of docs/MODEL.md section 0.
# Units are part of every key name. Angles in degrees only where the key says _deg.
# Corrections of the printed paper (Cao et al. 2018, Table I) are marked with docs/MODEL.md's
# issue numbers (I-1 ... I-13). config/paper_literal.yaml keeps every printed value.

model:
  convention: anatomical        # theta1 = hip flexion from the downward vertical, theta2 = knee flexion (I-6: paper's cos() gravity means angles from the horizontal)
  mass_matrix: lagrangian       # M11 = k1 + 2 k2 + m2 a1^2 + m1 l1^2 + I1 (I-1: paper prints k2 once)
  moment_arm: abs_sin           # r |sin theta|, faithful to eq. 5-6 (I-7: flagged, const/abs_cos are options)
  damping: fixed                # muscle a uses inflation, b deflation coefficients (I-11: unspecified in the paper)
  tau1_sign: corrected          # tau1 = ... - b1a dxa - b1b dxb (I-3: paper prints + b1b dxb)
  tension_only: false           # faithful model lets muscles push (I-8); true clips forces at 0
  alpha:                        # knee transmission alpha = alpha0 + alpha1 cos(theta1) (I-9: never given)
    mode: cos_hip               # cosine of the hip angle: > 0 over the hip range, 1 when hanging
    alpha0: 0.0                 # [-]
    alpha1: 1.0                 # [-]
  gravity_m_per_s2: 9.8         # Table I (I-10: unit printed as m/s)
  links:
    m1_kg: 2.0                  # thigh mass, Table I
    m2_kg: 2.3                  # shank mass (I-5: printed x10^1 = 23 kg, a typo)
    a1_m: 0.48                  # thigh length, Table I
    a2_m: 0.39                  # shank length, Table I (not used by the model, I-10)
    l1_m: 0.24                  # thigh COM = a1/2 (I-10/I-12: not given)
    l2_m: 0.195                 # shank COM = a2/2 (I-10/I-12: not given)
    I1_kg_m2: 0.411             # thigh inertia about its COM, Table I (I-5 caveat: ~10x a rod)
    I2_kg_m2: 0.250             # shank inertia about its COM, Table I
  pma:
    f0_n: 720.0                 # Table I: 7.2 x10^2 N
    f1_n_per_bar: 560.0         # I-4: printed 5.6 N/bar is 100x too small (= 5.6 N/kPa)
    k0_n_per_m: 22800.0         # Table I: 2.28 x10^4 N/m ("k01")
    k1_n_per_m_bar: 0.123       # Table I ("k11"), kept as printed although implausibly small (I-4)
    b0_inflation_n_s_per_m: 4040.0      # Table I b0i
    b1_inflation_n_s_per_m_bar: 0.028   # Table I b1i
    b0_deflation_n_s_per_m: 2400.0      # Table I b0d
    b1_deflation_n_s_per_m_bar: 0.010   # Table I b1d
    pulley_radius_m: 0.075      # Table I r (I-10: unit printed as N s/m)
  nominal_pressure_bar:         # P0a = P0b = 4 bar keeps every PMA in tension (I-8, I-12: not given)
    hip:
      a: 4.0                    # flexor P0a [bar]
      b: 4.0                    # extensor P0b [bar]
    knee:
      a: 4.0                    # flexor P0a [bar]
      b: 4.0                    # extensor P0b [bar]
  pressure_clip_bar: null       # no clip: with |DP| <= F <= P0 pressures stay in [0, 8] bar anyway
  joint_limits:                 # +-90 deg: validity range of eq. 4 (I-13: never touched in default runs)
    hip:
      lower_deg: -90.0          # [deg]
      upper_deg: 90.0           # [deg]
    knee:
      lower_deg: -90.0          # [deg]
      upper_deg: 90.0           # [deg]
    stop_stiffness_n_m_per_rad: 2000.0  # penalty stop spring, push only
    stop_damping_n_m_s_per_rad: 40.0    # penalty stop damper, push only

integrator:
  method: rk4                   # classical RK4 (docs/MODEL.md 4: 1e-6 deg vs Ts/10); sie is 4x cheaper, ~0.05 deg error
  step_s: 0.0005                # Ts of the paper; input held (ZOH) over each step

rig:                            # docs/MODEL.md section 6; off: the plant is the nominal ideal model
  enabled: false                # config/rig.yaml switches this on with realistic values
  valve:
    time_constant_s: 0.0        # first-order pressure lag [s], 0 = ideal
    transport_delay_s: 0.0      # transport delay [s], 0 = none
    supply_min_bar: 0.0         # lowest deliverable pressure [bar]
    supply_max_bar: 8.0         # supply / PMA rating [bar]
  encoder:
    counts_per_rev: 0           # 0 = ideal angle measurement
    noise_std_rad: 0.0          # measurement noise std [rad]
    seed: 0                     # noise seed
  model_overrides: {}           # rig parameters differing from the nominal model, {pma.f1_n_per_bar: 540.0, ...}

controller:                     # docs/MODEL.md 1.7 and 4 (gains never given in the paper, I-12)
  type: psmc                    # proxy-based sliding mode control (Kikuuwe closed form)
  sample_time_s: 0.0005         # Ts of the paper
  joints:
    hip:
      K_bar_per_rad: 60.0       # kp (~1.05 bar/deg)
      B_bar_s_per_rad: 2.0      # kd; >= 2 keeps the hip clean at its zero-authority crossings
      L_bar_per_rad_s: 300.0    # ki
      H_s: 0.2                  # lambda: time constant of the overdamped resuming motion
      F_bar: 3.0                # |DP| bound = Fig. 8 hip axis; <= P0
    knee:
      K_bar_per_rad: 60.0       # kp
      B_bar_s_per_rad: 2.0      # kd
      L_bar_per_rad_s: 300.0    # ki
      H_s: 0.2                  # lambda
      F_bar: 4.0                # |DP| bound = Fig. 8 knee axis; <= P0

reference:
  type: sinusoid                # the paper's Fig. 8 motion
  sinusoid:                     # q = c - A cos(2 pi (t - start)/period), held at c - A before start
    period_s: 4.0               # not stated in the paper (I-12)
    start_s: 5.0                # control on at 5 s (Fig. 8)
    hip:
      center_deg: 20.0          # hip -5 ... 45 deg (Fig. 8)
      amplitude_deg: 25.0       # [deg]
    knee:
      center_deg: 37.5          # knee 5 ... 70 deg, in phase with the hip
      amplitude_deg: 32.5       # [deg]
  step:                         # docs/MODEL.md 5 step test (10, 20) -> (40, 65) deg; see variants/step_test.yaml
    time_s: 5.0                 # step time [s]
    hip:
      from_deg: 10.0            # [deg]
      to_deg: 40.0              # [deg]
    knee:
      from_deg: 20.0            # [deg]
      to_deg: 65.0              # [deg]
  ramp:                         # linear from -> to between start_s and end_s
    start_s: 5.0                # ramp start [s]
    end_s: 10.0                 # ramp end [s]
    hip:
      from_deg: -5.0            # the Fig. 8 range, slowly
      to_deg: 45.0              # [deg]
    knee:
      from_deg: 5.0             # [deg]
      to_deg: 70.0              # [deg]
  gait:                         # normative gait (Schwartz et al. 2008), mean of the band
    speed: Free                 # VerySlow | Slow | Free | Fast | VeryFast
    cycle_time_s: 4.0           # slowed down to the rig's pace (the sinusoid's period)
    start_s: 5.0                # first heel strike
    data_path: null             # null = the project's copy (exo_tools/data, Schwartz et al. 2008, CC BY-SA 4.0)
  # csv:                        # samples from a file (relative to this file): reference.type: csv
  #   path: my_reference.csv

experiment:
  duration_s: 30.0              # Fig. 8 length
  control_start_s: 5.0          # "no control signals in the first 5 s"; DP = 0 before
  initial_position_deg:         # at rest at the reference start (I-7: not 0, the degenerate equilibrium)
    hip: -5.0                   # [deg]
    knee: 5.0                   # [deg]
  metric_start_s: 10.0          # steady tracking metrics from here on (after the start-up transient)
