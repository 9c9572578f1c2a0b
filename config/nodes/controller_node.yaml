# controller_node: TACD (PID) + adaptive compensator (paper eqs. 22/23). docs/controller.md.
controller_node:
  ros__parameters:
    use_sim_time: true
    drives: config/paper_drives.yaml
    joint_names: []             # [] = the drives file's joints (order of drive_commands)
    mode: acd_observer          # pid | acd | acd_observer | acd_observer_ff
    kp: 10.0                    # V/rad (paper)
    ki: 0.01                    # V/(rad s) (paper)
    kd: 0.4                     # V s/rad (paper)
    i_clamp: 1.0                # V, limit of the integral term
    full_compensator: false     # true: eq. 22 (L terms) instead of eq. 23
    estimate_derivative: false  # eq. 22 only: also L D^' (destabilises with the observer; docs)
    derivative_tau: 0.002       # s, filtered derivatives of eq. 22
    control_period: 0.001       # s, dt of the very first step
    timing: lockstep            # lockstep: wait for P and D^ of each state | realtime: never wait
    use_drive_states: false     # true: alpha' from drive_states instead of ip q'
    max_input_age: 0.05         # s, realtime: an older P or D^ counts as missing
    input_timeout: 1.0          # s wall time before a state is computed with the inputs it has
    wait_for_all_inputs: true   # lockstep: wait for P and D^ in every mode (same pipeline, nothing lost)
    diagnostics_period: 1.0     # s wall time
