# The omni model's figure (c): large angular, small translational error (as Figure 5.8c/5.9c).
# Units: alpha1 rad^2/rad^2, alpha2 rad^2/m^2, alpha3 and alpha5 m^2/m^2, alpha4 m^2/rad^2.
/**:
  ros__parameters:
    model: omni
    omni:
      alpha1: 0.2
      alpha2: 0.02
      alpha3: 0.002
      alpha4: 0.002
      alpha5: 0.002
