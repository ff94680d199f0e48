# ROS parameters of the rig's nodes (a ROS 2 params file):
#   ros2 run exo_sim plant --ros-args --params-file config/nodes.yaml
# Only node matters live here: loop mode, rates, timeouts, QoS depth. The model, the
# controller gains, the reference and the experiment timing come from the experiment config
# (parameter config_file, default: the installed share/exo_rig/config/default.yaml), read
# with exo_rig.config. Later --params-file / -p arguments override these values.
# `/**/name` matches the node in any namespace. Units are in the parameter names.

/**/plant:
  ros__parameters:
    mode: realtime                # realtime | lockstep (publish /clock, step on the command)
    command_timeout_s: 0.02       # held command older than this -> safe state (delta_p = 0)
    command_wait_s: 0.0003        # wait this long past a deadline for the fresh command
    realtime_priority: 50         # SCHED_FIFO priority of the plant's threads (0 = normal scheduling;
                                  # without the right to it the node warns and runs normally)
    reception_priority: 60        # the middleware's shared-memory reception threads, above every
                                  # loop (0 = as the other threads; docs/REALTIME.md)
    diagnostics_decimation: 10    # plant_diagnostics every 10th sample (200 Hz): on a 2-core machine
                                  # the 2 kHz stream (plant + recorder) costs the loop its margin
    effort_decimation: 10         # joint_states effort (a second muscle-model evaluation) on every
                                  # 10th sample, with plant_diagnostics; empty on the others (1 = all)
    diagnostics_period_s: 1.0     # /diagnostics
    qos_depth: 100                # docs/TOPICS.md
    input_reliability: best_effort  # realtime valve_command taken as it comes (docs/TOPICS.md)
    duration_s: 0.0               # 0 = run until shut down (scripts/run_rig.sh sets 30 s)
    wait_for_subscribers: 0       # joint_states subscribers to wait for before the first sample
    wait_timeout_s: 30.0
    start_delay_s: 0.0            # settling time after the subscribers are there (lockstep run: 1 s)
    final_ack_timeout_s: 5.0      # after duration_s: wait for subscribers to acknowledge
    lockstep_wait_s: 2.0          # wall time to wait for a command before stepping anyway
    lockstep_republish_s: 0.1
    max_catchup_ticks: 20         # realtime: resync instead of a burst after a stall
    # delta_p_limit_bar: [4.0, 4.0]  # |delta_p| clip per joint; default min(P0a, P0b) of the config

/**/controller:
  ros__parameters:
    mode: realtime                # realtime | lockstep (hold a sample until its reference arrives)
    autostart: true               # configure + activate at start-up
    realtime_priority: 48         # SCHED_FIFO priority of the controller's threads (0 = normal)
    reception_priority: 60
    feedback_timeout_s: 0.02      # older feedback, or a longer gap -> delta_p = 0 and reset
    lockstep_reference_wait_s: 5.0
    state_decimation: 10          # controller_state for every 10th sample (200 Hz) in realtime: a
                                  # second 2 kHz stream costs controller and recorder about a
                                  # third of their CPU (1 = every sample; lockstep: always 1)
    qos_depth: 1                  # joint_states kept for the controller: the newest only, so a
                                  # late controller answers the newest sample, not a queue
    input_reliability: best_effort  # realtime input taken as it comes (docs/TOPICS.md)
    diagnostics_period_s: 1.0
    # controller_type, control_start_s, <joint>.{K_bar_per_rad, B_bar_s_per_rad,
    # L_bar_per_rad_s, H_s, F_bar, P0a_bar, P0b_bar}: default from the experiment config;
    # all of them can be changed at run time with `ros2 param set /controller ...`.

/**/reference:
  ros__parameters:
    time_origin: first_joint_state  # epoch: first_joint_state | zero (sim time) | now
    window_s: 0.5                 # samples per window = window_s / controller.sample_time_s
    lead_s: 1.0                   # each window is published this long before its start
    check_period_s: 0.02
    qos_depth: 10
    reception_priority: 60        # its own threads: normal, or what `chrt` gives them
    duration_s: 0.0               # 0 = windows for ever
    reference_type: ""            # "" = the config's reference.type
    csv_file: ""                  # reference_type csv: file to play ("" = config's)
