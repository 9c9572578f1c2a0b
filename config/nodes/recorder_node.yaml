# recorder_node: every topic of the run into a rosbag2 MCAP bag (docs/recording.md).
# The launcher passes `bag`, `copy_files` and, in lockstep, `step_period` per run
# (-p bag:=bags/<run> ...). An unknown key or a bad value stops the node (exit 2).
recorder_node:
  ros__parameters:
    use_sim_time: true
    bag: ""                       # bag directory; "" = bags/run_<date>_<time>
    # "/name:pkg/msg/Type" is subscribed at once; "/name" waits for the type to appear in the graph
    # (empty with record_all false is an error: nothing would be recorded)
    topics:
      - /clock:rosgraph_msgs/msg/Clock
      - /joint_states:sensor_msgs/msg/JointState
      - /drive_commands:std_msgs/msg/Float64MultiArray
      - /sim/ground_truth:std_msgs/msg/Float64MultiArray
      - /reference_trajectory:trajectory_msgs/msg/JointTrajectory
      - /reference_path:nav_msgs/msg/Path
      - /idp/torques:sensor_msgs/msg/JointState
      - /observer/disturbance:sensor_msgs/msg/JointState
      - /observer/diagnosis:sensor_msgs/msg/JointState
      - /observer/residual:sensor_msgs/msg/JointState
      - /diagnostics:diagnostic_msgs/msg/DiagnosticArray
    record_all: false             # true: also every other topic that appears (ros2 bag record -a)
    transient_local_topics: [/reference_trajectory, /reference_path]
    best_effort_topics: [/clock]
    queue_depth: 10000            # reader history (keep last): a burst waits here, not overwritten
    copy_files: [""]              # copied into <bag>/inputs/ at start
    discovery_period: 0.1         # s, wall clock
    # lost messages: rmw message-lost events on every topic, plus gaps in the stamps of these
    # topics when step_period > 0 (lockstep: the control period; the launcher sets it)
    step_period: 0.0              # s; 0 = no stamp check
    step_topics: [/joint_states, /drive_states, /idp/torques, /observer/disturbance, /observer/diagnosis, /observer/residual]
    idle_time: 0.3                # wall s without a message = idle (on /diagnostics; ends the drain at stop)
    drain_limit: 10.0             # wall s at most for the drain on SIGINT/SIGTERM
    diagnostics_period: 1.0       # wall s between "recorder_node: recording" statuses on /diagnostics
    realtime_priority: 0          # 0: normal scheduling; 1-99: SCHED_FIFO for the process (--realtime: 40)
