# Preset: omnidirectional motion model (Nav2 AMCL's nav2_amcl::OmniMotionModel) for
# holonomic bases, gated like AMCL. Parameters not given here keep their defaults (see
# motion_model.yaml). A Nav2 parameter file works too: see nav2_amcl_omni.yaml.
/**:
  ros__parameters:
    model: omni
    omni:
      alpha1: 0.2  # rad^2/rad^2: rotation noise from rotation
      alpha2: 0.2  # rad^2/m^2: rotation noise from translation
      alpha3: 0.2  # m^2/m^2: noise along the step from translation
      alpha4: 0.2  # m^2/rad^2: noise along and across the step from rotation
      alpha5: 0.2  # m^2/m^2: noise across the step (strafe) from translation
    update_min_d: 0.25  # m moved before an update
    update_min_a: 0.2   # rad turned before an update
    num_particles: 2000
    initial_pose_from_odom: true  # start the cloud at the first odometry pose
