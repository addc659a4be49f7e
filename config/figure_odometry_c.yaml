# Figures 5.8c/5.9c: unusually large rotational error (alpha1, alpha2).
# Read by motion_model_figures (docs/images); the node loads the same noise with
#   --ros-args --params-file config/figure_odometry_c.yaml
# Units: alpha1 rad^2/rad^2, alpha2 rad^2/m^2, alpha3 m^2/m^2, alpha4 m^2/rad^2
# (Tables 5.5, 5.6).
/**:
  ros__parameters:
    model: odometry
    odometry:
      alpha1: 0.2
      alpha2: 0.02
      alpha3: 0.002
      alpha4: 0.002
