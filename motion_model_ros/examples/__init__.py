"""
Worked examples around the motion model node.

:mod:`.position_fixes`: a measurement step (noisy position fixes, Gaussian weights,
low-variance resampling) that sends the resampled particles back on ``particles_in``; console
script ``motion_model_example_fixes``.
"""
