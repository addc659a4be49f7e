# Figure 5.10: the belief of a non-sensing robot along a path.
# Read by motion_model_figures (docs/images); the node loads the same noise with
#   --ros-args --params-file config/figure_path.yaml
# Units: alpha1 rad^2/rad^2, alpha2 rad^2/m^2, alpha3 m^2/m^2, alpha4 m^2/rad^2
# (Tables 5.5, 5.6).
/**:
  ros__parameters:
    model: odometry
    odometry:
      alpha1: 0.01
      alpha2: 0.0002
      alpha3: 0.005
      alpha4: 0.001
