# sim_node: the simulated drive stack (docs/sim.md, topics in docs/topics.md).
sim_node:
  ros__parameters:
    use_sim_time: false          # sim_node is the source of /clock
    scenario: config/scenarios/paper_sine.yaml
    mode: lockstep               # lockstep (deterministic) | realtime (wall clock)
    internal_step: 1.0e-4        # s, RK4 step of the plant (control_period must be a multiple)
    integration_step: 0.0        # s, real time: longest RK4 step over a held command (0 = internal_step; --realtime: 5e-4)
    coulomb_width: 0.1           # rad/s at the rotor: Mc = Mfr tanh(alpha'/width); 0 = sign()
    command_timeout: 1.0         # wall s without a valid /drive_commands -> 0 V and ERROR
    expected_subscribers: 1      # start once /joint_states has this many subscribers ...
    start_delay: 0.5             # ... and /drive_commands a publisher, then wait this long (wall s)
    diagnostics_period: 1.0      # sim s between /diagnostics reports
    arm_urdf: ""                 # "" = the scenario's arm and drives files
    arm_hydro: ""
    drives: ""
    joint_names: []              # order of drive_commands; [] = the URDF's
    publish_drive_states: false  # also publish drive_states (rotor side)
    publish_clock: true          # lockstep: /clock for the nodes on sim time
    clock_period: 0.01           # lockstep: sim s between /clock messages (0: every state; the last always)
