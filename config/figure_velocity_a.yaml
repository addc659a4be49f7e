# Figures 5.3a/5.4a: moderate error.
# Read by motion_model_figures (docs/images); the node loads the same noise with
#   --ros-args --params-file config/figure_velocity_a.yaml
# Variances (Tables 5.1, 5.3): v: alpha1 v^2 + alpha2 omega^2 in (m/s)^2; omega:
# alpha3 v^2 + alpha4 omega^2 and gamma: alpha5 v^2 + alpha6 omega^2 in (rad/s)^2.
/**:
  ros__parameters:
    model: velocity
    velocity:
      alpha1: 0.005
      alpha2: 0.005
      alpha3: 0.05
      alpha4: 0.05
      alpha5: 0.01
      alpha6: 0.01
