# observer_node: per-drive sliding-mode observers (paper eq. 17) and the friction-defect detector.
# docs/observer.md explains every value.
observer_node:
  ros__parameters:
    use_sim_time: true
    drives: config/paper_drives.yaml
    joint_names: []            # [] = the drives file's joints
    K: 10.0                    # 1/s (paper)
    g_star: 7000.0             # rad/s^2 (paper)
    filter_tau: 0.001          # s, LPF on K e + v with estimate_filter: lowpass (paper gives none)
    variant: boundary_layer    # sign (paper, chatters at 1 kHz) | boundary_layer
    substeps: 10               # internal Euler steps per sample (inputs first-order held)
    boundary: 0.0              # rad/s, boundary layer phi; 0 = 2 g* dt/substeps
    friction_at: measured      # speed of the nominal friction: measured | estimate
    estimate_filter: lowpass   # control estimate: lowpass (filter_tau) | tracking (type 2, bandwidth from the noise)
    diagnosis_observer: angle  # angle: Kalman filter on the measured angle | sliding_mode: eq. 17 on the speed
    control_estimate: sliding_mode  # observer/disturbance: sliding_mode (eq. 17 on the speed) | diagnosis (the angle filter)
    diagnosis_boundary: 14.0   # rad/s, boundary layer of the diagnosis observer (g*/phi = 500 1/s)
    noise_target: 0.006        # rotor N m, noise std allowed on the diagnosis D^ (0.1 Mfr)
    bandwidth_min: 50.0        # rad/s
    bandwidth_max: 400.0       # rad/s (no noise)
    noise_window: 0.5          # s, forgetting of the noise estimate
    detect_threshold: 0.1      # relative friction rise: WARN (window method); ERROR above 3x
    detect_window: 0.1         # s, forgetting window of the friction-rise estimate
    detect_hold_off: 20        # samples above threshold before WARN (and below 0.8x before clearing)
    detect_error_factor: 3.0   # ERROR above 3x threshold
    detect_method: cusum       # cusum | window (the former: theta > threshold for hold_off samples)
    detect_rise: 0.2           # relative friction rise the CUSUM is tuned to (the paper's +20 %)
    detect_arl0: 600.0         # s, mean time between false alarms: h = ln(arl0 / Tc) (Lorden)
    detect_learn: 1.0          # s of healthy run after detect_ignore_before: sigma and Tc of D^
    detect_sigma_min: 0.001    # rotor N m, floor of sigma
    detect_reversal_hold: 0.05 # s after a speed reversal not counted as evidence
    detect_lag_weight: 3.0     # sigma^2 = sigma_0^2 + (3 (L/R) d(P/ip)/dt)^2: eq. 23 leaves the lag out
    detect_ignore_before: 0.8  # s, start-up transient (the arm catching up with the reference) neither judged nor learnt
    use_drive_commands: true   # the angle filter predicts the current from /drive_commands (eq. 1's L I' = kg u - kw alpha' - R I)
    command_interface: voltage # what /drive_commands carries, as controller_node's: voltage (V) | current (A) | effort (N m)
    command_transport: 0.0     # s, realtime: observer's receipt of a drive command -> the drive applies it (where it switches in the interval)
    timing: lockstep           # lockstep: pair each state with its P | realtime: wait at most input_wait
    control_period: 0.001      # s, the drive stack's period (the launcher passes the scenario's)
    input_wait: 0.3            # realtime: x control_period, longest wait of a state for its own P
    use_drive_states: false    # true: alpha' and km I from drive_states instead of joint_states
    publish_residual: true     # observer/residual (analysis)
    pairing_timeout: 0.5       # s wall time to wait for the /idp/torques of a state
    diagnostics_period: 1.0    # s wall time
