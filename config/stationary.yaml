# Preset: stationary model (Beluga's StationaryModel) for a robot without odometry or while
# docked: the cloud stays where it is and spreads as a random walk. Parameters not given
# here keep their defaults (see motion_model.yaml).
/**:
  ros__parameters:
    model: stationary
    stationary:
      diffusion_x: 0.0001      # m^2/s along the heading: 1 cm after 1 s, 10 cm after 100 s
      diffusion_y: 0.0001      # m^2/s across the heading
      diffusion_theta: 0.0001  # rad^2/s: 0.01 rad after 1 s
    update_rate: 10.0  # Hz: the cloud is updated (and published) this often
    num_particles: 2000
    initial_pose_from_odom: false  # no odometry: start at initial_pose
    initial_pose:
      x: 0.0
      y: 0.0
      yaw: 0.0
