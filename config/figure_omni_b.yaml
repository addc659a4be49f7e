# The omni model's figure (b): small angular, large translational error (as Figure 5.8b/5.9b).
# Units: alpha1 rad^2/rad^2, alpha2 rad^2/m^2, alpha3 and alpha5 m^2/m^2, alpha4 m^2/rad^2.
/**:
  ros__parameters:
    model: omni
    omni:
      alpha1: 0.01
      alpha2: 0.001
      alpha3: 0.05
      alpha4: 0.02
      alpha5: 0.02
