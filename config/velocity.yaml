# Preset: velocity motion model (Probabilistic Robotics Table 5.3) driven by cmd_vel.
# Parameters not given here keep their defaults (see motion_model.yaml).
/**:
  ros__parameters:
    model: velocity
    velocity:
      # v in m/s, omega in rad/s; each alpha in [0, 10]
      alpha1: 0.1   # variance of v from v^2
      alpha2: 0.05  # variance of v from omega^2
      alpha3: 0.05  # variance of omega from v^2
      alpha4: 0.1   # variance of omega from omega^2
      alpha5: 0.02  # variance of the final rotation rate from v^2
      alpha6: 0.02  # variance of the final rotation rate from omega^2
      source: cmd_vel  # or odom: the measured twist of nav_msgs/Odometry
    update_rate: 10.0     # Hz: updates on the grid k / update_rate
    cmd_vel_timeout: 0.5  # s: an older command counts as a stop
    cmd_vel_stamped: false  # true: geometry_msgs/TwistStamped on cmd_vel
    num_particles: 2000
    # start the cloud at the first odometry pose; commands before it are ignored. A robot
    # without odometry sets false: the cloud starts at initial_pose at once.
    initial_pose_from_odom: true
