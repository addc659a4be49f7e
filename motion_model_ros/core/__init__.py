"""
The book, numpy and the standard library only: Probabilistic Robotics, chapter 5.

=========  =================================================================  ===============
book       function                                                           module
=========  =================================================================  ===============
Table 5.1  :func:`motion_model_velocity`, :func:`log_motion_model_velocity`    velocity_model
Table 5.2  :func:`prob_normal_distribution`, :func:`prob_triangular_distribution`  noise
Table 5.3  :func:`sample_motion_model_velocity`                               velocity_model
Table 5.4  :func:`sample_normal_distribution`,                                noise
           :func:`sample_triangular_distribution`, :func:`sample_gaussian`
Table 5.5  :func:`motion_model_odometry`, :func:`log_motion_model_odometry`    odometry_model
Table 5.6  :func:`sample_motion_model_odometry`                               odometry_model
Nav2 omni  :func:`sample_motion_model_omni`, :func:`motion_model_omni`          omni_model
Beluga     :func:`sample_motion_model_stationary`,                            stationary_model
           :func:`motion_model_stationary`
=========  =================================================================  ===============

``reference`` has the same tables literally, one pose at a time (the tests' oracle);
``particles`` the particle set, ``prefetch`` the noise drawn ahead on a thread, ``_kernels`` the
whole-array steps the models share.
"""

from ._kernels import draw_sampler_noise
from .alphas import OdometryAlphas, OmniAlphas, StationaryDiffusion, VelocityAlphas
from .angles import quaternion_from_yaw, wrap_angle, yaw_from_quaternion
from .noise import (DISTRIBUTIONS, log_prob_normal_distribution,
                    log_prob_triangular_distribution, prob_normal_distribution,
                    prob_triangular_distribution, sample_gaussian, sample_normal_distribution,
                    sample_triangular_distribution)
from .odometry_model import (log_motion_model_odometry, motion_model_odometry,
                             odometry_deltas, sample_motion_model_odometry)
from .omni_model import (log_motion_model_omni, motion_model_omni, omni_deltas,
                         sample_motion_model_omni)
from .particles import ParticleSet
from .prefetch import NoisePrefetcher
from .stationary_model import (log_motion_model_stationary, motion_model_stationary,
                               sample_motion_model_stationary)
from .velocity_model import (log_motion_model_velocity, motion_model_velocity,
                             sample_motion_model_velocity, velocity_inverse)

__all__ = [
    'DISTRIBUTIONS', 'NoisePrefetcher', 'OdometryAlphas', 'ParticleSet', 'VelocityAlphas',
    'draw_sampler_noise', 'log_motion_model_odometry', 'log_motion_model_velocity',
    'log_prob_normal_distribution', 'log_prob_triangular_distribution', 'motion_model_odometry',
    'motion_model_velocity', 'odometry_deltas', 'prob_normal_distribution',
    'prob_triangular_distribution', 'quaternion_from_yaw', 'sample_gaussian',
    'sample_motion_model_odometry', 'sample_motion_model_velocity', 'sample_normal_distribution',
    'sample_triangular_distribution', 'velocity_inverse', 'wrap_angle', 'yaw_from_quaternion',
    'OmniAlphas', 'StationaryDiffusion', 'log_motion_model_omni', 'log_motion_model_stationary',
    'motion_model_omni', 'motion_model_stationary', 'omni_deltas', 'sample_motion_model_omni',
    'sample_motion_model_stationary',
]
