"""
Maximum-likelihood calibration of the motion models' alphas from data (ROS-free: numpy, scipy).

Given intervals of (control, true relative motion) -- odometry poses or velocity commands against
reference poses from motion capture, SLAM or a simulator -- the maximum-likelihood alphas
maximise the summed log-density of the model over all intervals. The density is the one the
node's samplers draw from: Table 5.6 with the variances taken from the control
(``variance_from='control'``, the exact density of the odometry sampler) and Table 5.1 / 5.3 for
the velocity model, with normal or triangular noise.

The three error variables of an interval do not depend on the alphas, and the variances are
linear in them (``var = F @ alpha``). :class:`NoiseProblem` therefore holds, per interval, the
errors and the ``(3, p)`` matrix ``F``, both computed with the core's own
``odometry_deltas`` / ``odometry_variances`` / ``velocity_inverse`` / ``velocity_variances``
over all intervals at once; every evaluation of the log-likelihood and its analytic gradient
is a few whole-array operations (no loop over intervals). The optimiser is L-BFGS-B in
``s = log(alpha)`` with a lower bound (``alpha = 0`` is legal: an alpha at the bound is reported
with a profile-likelihood upper limit), from several starts (a moment estimate, the Nav2
defaults and two scaled starts). Uncertainty: the inverse Hessian of the log-likelihood in
``log(alpha)`` space (numerical, from the analytic gradient), plus a sandwich estimate that
stays honest when the model is wrong.

Real data is not the model. The pipeline (:func:`calibrate_odometry`,
:func:`calibrate_velocity`) aligns the streams (SE(2) interpolation of the reference to the
control's stamps, optional time offset), cuts intervals exactly like the node (update gates
``update_min_d`` / ``update_min_a``, or the velocity model's update grid), drops and counts what
cannot be used (reference gaps, odometry jumps, standing still, ill-conditioned inverses),
estimates the systematic errors a zero-mean model cannot represent (translation and rotation
scale, heading offset and lever arm of the reference, offsets at rest, time offset), optionally
corrects the reference for them, fits with an outlier component (a mixture with a broad uniform
density, so that slips and kidnappings do not drag the fit), and evaluates the fit on held-out
blocks of intervals against the Nav2 defaults: log-likelihood and coverage of the predicted
cloud's 50/90/99 % regions, split by kind of motion. The pose-space stage also fits a Student-t
and writes it (``noise.distribution: student_t``) when its held-out log-likelihood is the
better (:func:`.pose.choose_distribution`).

Units: metres, radians, seconds; alphas in the units of :mod:`motion_model_ros.core.alphas`.

Where each part lives: :mod:`.se2` (planar motions), :mod:`.streams` (pose and velocity
streams, interpolation), :mod:`.intervals` (cut like the node, kinds of motion), :mod:`.problem`
(errors and variance features, log-likelihood), :mod:`.fit` (the optimiser, uncertainty),
:mod:`.systematic` (biases and corrections), :mod:`.heldout` (cross-validation),
:mod:`.settings`, :mod:`.pipeline` (streams to result), :mod:`.report` (text, JSON, plot,
parameter file), :mod:`.readers` (bags, CSV), :mod:`.logs` (public logs: corrected CARMEN,
MRCLAM), :mod:`.keyframes` (a keyframe log's intervals to result), :mod:`.judge` and
:mod:`.pose` (every interval in pose space, the model convolved with the reference noise;
the joint fit of alphas and reference noise), :mod:`.robot` (robot-side corrections the node
applies) and :mod:`.cli` (``motion_model_calibrate``).
"""

from ..engine.gates import VelocityGrid
from ..params import ALPHA_MAX
from .errors import CalibrationError
from .fit import (ALPHA_MIN, AlphaFit, fit_alphas, fit_odometry_alphas, fit_omni_alphas,
                  fit_velocity_alphas, moment_alphas, NAV2_DEFAULT_ALPHA)
from .heldout import cross_validate, HeldOut
from .intervals import classify_motion, KINDS, odometry_gate_intervals, velocity_grid_intervals
from .keyframes import calibrate_keyframes
from .logs import KeyframeIntervals, read_carmen, read_log, read_mrclam
from .pipeline import calibrate_odometry, calibrate_omni, calibrate_velocity, CalibrationResult
from .pose import fit_pose, PoseFit, PoseProblem, PoseStage
from .problem import (interval_log_likelihood, noise_statistic, NoiseProblem, odometry_problem,
                      omni_problem, region_threshold, velocity_problem)
from .report import format_report, parameter_values, parameter_yaml
from .se2 import se2_compose, se2_interpolate, se2_relative
from .settings import CalibrationSettings, LEVELS
from .streams import estimate_reference_jitter, interpolate_poses, PoseStream, VelocityStream
from .systematic import (correct_reference, Estimate, estimate_systematic_errors,
                         estimate_time_offset, RestOffsets, SystematicErrors)

__all__ = [
    'ALPHA_MAX', 'ALPHA_MIN', 'AlphaFit', 'CalibrationError', 'CalibrationResult',
    'CalibrationSettings', 'Estimate', 'HeldOut', 'KINDS', 'KeyframeIntervals', 'PoseFit',
    'PoseProblem', 'PoseStage', 'calibrate_keyframes', 'fit_pose', 'read_carmen', 'read_log',
    'read_mrclam', 'LEVELS', 'NAV2_DEFAULT_ALPHA',
    'NoiseProblem', 'PoseStream', 'RestOffsets', 'SystematicErrors', 'VelocityGrid',
    'VelocityStream', 'calibrate_odometry', 'calibrate_velocity', 'classify_motion',
    'correct_reference', 'cross_validate', 'estimate_reference_jitter',
    'estimate_systematic_errors', 'estimate_time_offset', 'fit_alphas', 'fit_odometry_alphas',
    'fit_velocity_alphas', 'format_report', 'interpolate_poses', 'interval_log_likelihood',
    'moment_alphas', 'noise_statistic', 'odometry_gate_intervals', 'odometry_problem',
    'parameter_values', 'parameter_yaml', 'region_threshold', 'se2_compose', 'se2_interpolate',
    'se2_relative', 'velocity_grid_intervals', 'velocity_problem', 'calibrate_omni',
    'fit_omni_alphas', 'omni_problem',
]
