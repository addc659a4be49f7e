"""
motion_model_ros: the motion models of Probabilistic Robotics, chapter 5, for ROS 2.

Layers, each importing only those before it: ``core`` (the book, numpy only; which table lives
where: :mod:`motion_model_ros.core`), ``engine`` (the predictor, its configuration and update
gates), ``params`` (the node's parameters and parameter files), ``ros`` (the node, its message
handling and encoding), ``bags`` (bag tools: play, record, offline, sample bag), ``calibration``
and ``figures``; ``cli`` is the command-line convention of every tool. The names below are the
core's public API.
"""

from .core import (DISTRIBUTIONS, draw_sampler_noise, log_motion_model_odometry,
                   log_motion_model_omni, log_motion_model_stationary,
                   log_motion_model_velocity, log_prob_normal_distribution,
                   log_prob_triangular_distribution, motion_model_odometry, motion_model_omni,
                   motion_model_stationary, motion_model_velocity, odometry_deltas,
                   OdometryAlphas, OmniAlphas, ParticleSet, prob_normal_distribution,
                   prob_triangular_distribution, quaternion_from_yaw, sample_gaussian,
                   sample_motion_model_odometry, sample_motion_model_omni,
                   sample_motion_model_stationary, sample_motion_model_velocity,
                   sample_normal_distribution, sample_triangular_distribution,
                   StationaryDiffusion, velocity_inverse, VelocityAlphas, wrap_angle,
                   yaw_from_quaternion)

__all__ = [
    'DISTRIBUTIONS', 'OdometryAlphas', 'draw_sampler_noise', 'ParticleSet', 'VelocityAlphas',
    'log_motion_model_odometry', 'log_motion_model_velocity', 'log_prob_normal_distribution',
    'log_prob_triangular_distribution', 'motion_model_odometry', 'motion_model_velocity',
    'odometry_deltas', 'prob_normal_distribution', 'prob_triangular_distribution',
    'quaternion_from_yaw', 'sample_gaussian', 'sample_motion_model_odometry',
    'sample_motion_model_velocity', 'sample_normal_distribution',
    'sample_triangular_distribution', 'velocity_inverse', 'wrap_angle',
    'yaw_from_quaternion', 'OmniAlphas', 'StationaryDiffusion', 'log_motion_model_omni',
    'log_motion_model_stationary', 'motion_model_omni', 'motion_model_stationary',
    'sample_motion_model_omni', 'sample_motion_model_stationary',
]
