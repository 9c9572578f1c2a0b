# idp_node: hydrodynamic inverse dynamics P (paper eq. 3) for every /joint_states message.
idp_node:
  ros__parameters:
    use_sim_time: true
    arm_urdf: config/paper_arm.urdf
    arm_hydro: config/paper_arm_hydro.yaml
    evaluation: measured       # measured: P(q, qd, qdd*(t)); desired: P(q*, qd*, qdd*)
    timing: lockstep           # lockstep: every state | realtime: the freshest state only
    diagnostics_period: 1.0    # s (node clock)
