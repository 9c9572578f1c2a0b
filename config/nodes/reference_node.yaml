# reference_node: the scenario's tool path -> joint reference (IK), published once (transient local).
reference_node:
  ros__parameters:
    use_sim_time: true
    scenario: config/scenarios/paper_sine.yaml
    path_decimation: 10        # /reference_path keeps every 10th point (10 ms)
    frame_id: base_link
    start_time: 0.0            # s of ROS time the path starts at (t = stamp + time_from_start); 0: at the first state of the run
