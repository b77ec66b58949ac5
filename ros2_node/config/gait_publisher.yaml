# Parameters of compass_dmoc_ros/gait_publisher (every one is described by
# `ros2 param describe /gait_publisher <name>`).
gait_publisher:
  ros__parameters:
    # Either a gait file written by compass_dmoc (.npz) ...
    gait_file: ""
    # ... or the name of a gait computed at startup (controlled-symmetries, passive, ...).
    # With both empty: controlled-symmetries. Setting both is an error.
    gait: ""
    n_intervals: 200        # intervals per step of a named gait
    rate: 200.0             # JointState / torque rate [Hz]
    loop: true              # walk forever; false: walk `steps` steps and exit
    steps: 1                # steps in the JointTrajectory (and walked when loop is false)
    first_stance_leg: left
    frame_id: world
    joint_states_topic: joint_states
    torques_topic: joint_torques
    trajectory_topic: gait_trajectory
    step_topic: gait_step
    stance_leg_topic: stance_leg
