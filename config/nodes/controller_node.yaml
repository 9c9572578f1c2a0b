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
    arm_urdf: config/paper_arm.urdf          # acd_observer_ff: P* along the reference (launcher: the scenario's)
    arm_hydro: config/paper_arm_hydro.yaml
    inversion: true             # acd_observer_ff: the whole drive inverted along the reference
    inversion_feedback: false   # true: + measured eq. 23 minus its reference value
    coulomb_width: 0.0          # rad/s rotor, inversion's Coulomb flip: 0 = sign, > 0 = tanh(a*'/width)
    identification: true        # acd_observer_ff: friction and hydrodynamic scale identified online (RLS)
    id_forgetting: 0.995        # per sample (memory 0.2 s at 1 kHz)
    id_filter_tau: 0.001        # s, = observer_node filter_tau (the regressors lag like D^)
    id_min_speed: 5.0           # rad/s rotor, no update below (reversals)
    id_bound: 1.0               # projection: each factor within 0 .. 2 x nominal
    id_start: 0.5               # s, no update during the start transient
    id_shared: true             # one hydrodynamic (and payload) factor for the arm, from all joints
    id_payload: true            # also identify a point payload at the tool (kg)
    id_payload_max: 5.0         # kg, projection bound
    control_period: 0.001       # s, dt of the very first step (the launcher passes the scenario's)
    timing: lockstep            # lockstep: wait for P and D^ of each state | realtime: answer at once
    input_wait: 0.0             # realtime: x control_period, longest wait of a state for its own P and D^
    delay_compensation: true    # realtime: predict the state to when the command acts (its age)
    command_transport: 0.0      # s, realtime: command publish -> drive applies it (added to the age)
    use_drive_states: false     # true: alpha' from drive_states instead of ip q'
    max_input_age: 0.05         # s, realtime: an older P or D^ counts as missing
    input_timeout: 1.0          # s wall time before a state is computed with the inputs it has
    wait_for_all_inputs: true   # lockstep: wait for P and D^ in every mode (same pipeline, nothing lost)
    diagnostics_period: 1.0     # s wall time
