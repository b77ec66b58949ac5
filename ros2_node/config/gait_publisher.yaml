# Parameters of compass_dmoc_ros/gait_publisher, keyed /** so that they apply whatever
# the node's name or namespace. Each is described by `ros2 param describe /gait_publisher
# NAME`; rate and loop may change at runtime (`ros2 param set`), the others are read-only.
/**:
  ros__parameters:
    gait_file: ""
    gait: ""
    n_intervals: 200
    rate: 200.0
    loop: true
    steps: 1
    first_stance_leg: left
    frame_id: world
    start_paused: false
    markers: false
    joint_states_topic: joint_states
    torques_topic: joint_torques
    trajectory_topic: gait_trajectory
    step_topic: gait_step
    stance_leg_topic: stance_leg
    robot_description_topic: robot_description
    markers_topic: walker_markers
