# Preset: odometry motion model (Probabilistic Robotics Table 5.6) with AMCL-like gating.
# Parameters not given here keep their defaults (see motion_model.yaml).
/**:
  ros__parameters:
    model: odometry
    odometry:
      alpha1: 0.2  # rad^2/rad^2: rotation noise from rotation
      alpha2: 0.2  # rad^2/m^2: rotation noise from translation
      alpha3: 0.2  # m^2/m^2: translation noise from translation
      alpha4: 0.2  # m^2/rad^2: translation noise from rotation
      min_translation: 0.01  # m: below, a motion is a rotation in place
      fold_reverse: true     # reversing is as noisy as driving forwards
    update_min_d: 0.25  # m moved before an update
    update_min_a: 0.2   # rad turned before an update
    num_particles: 2000
    initial_pose_from_odom: true  # start the cloud at the first odometry pose
