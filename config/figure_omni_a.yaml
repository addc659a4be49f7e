# The omni model's figure (a): a typical error, in the style of Figures 5.8a/5.9a.
# Read by motion_model_figures (docs/images); the node loads the same noise with
#   --ros-args --params-file config/figure_omni_a.yaml
# Units: alpha1 rad^2/rad^2, alpha2 rad^2/m^2, alpha3 and alpha5 m^2/m^2, alpha4 m^2/rad^2
# (Nav2's OmniMotionModel: along the step, rotation, across the step).
/**:
  ros__parameters:
    model: omni
    omni:
      alpha1: 0.05
      alpha2: 0.01
      alpha3: 0.005
      alpha4: 0.01
      alpha5: 0.005
