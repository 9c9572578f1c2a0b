# recorder_node: every topic of the run into a rosbag2 MCAP bag (docs/recording.md).
# The launcher passes `bag` and `copy_files` per run (-p bag:=bags/<run> ...).
recorder_node:
  ros__parameters:
    use_sim_time: true
    bag: ""                       # bag directory; "" = bags/run_<date>_<time>
    # "/name:pkg/msg/Type" is subscribed at once; "/name" waits for the type to appear in the graph
    topics:
      - /clock:rosgraph_msgs/msg/Clock
      - /joint_states:sensor_msgs/msg/JointState
      - /drive_commands:std_msgs/msg/Float64MultiArray
      - /sim/ground_truth:std_msgs/msg/Float64MultiArray
      - /reference_trajectory:trajectory_msgs/msg/JointTrajectory
      - /reference_path:nav_msgs/msg/Path
      - /idp/torques:sensor_msgs/msg/JointState
      - /observer/disturbance:sensor_msgs/msg/JointState
      - /observer/residual:sensor_msgs/msg/JointState
      - /diagnostics:diagnostic_msgs/msg/DiagnosticArray
    record_all: false             # true: also every other topic that appears (ros2 bag record -a)
    transient_local_topics: [/reference_trajectory, /reference_path]
    best_effort_topics: [/clock]
    queue_depth: 1000             # reader history (keep last): a burst waits here, not lost
    copy_files: [""]              # copied into <bag>/inputs/ at start
    discovery_period: 0.1         # s, wall clock
