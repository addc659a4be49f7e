"""
The prediction engine, numpy only: configuration, update gates, and the predictor.

``config`` names the models (:data:`MODELS`) and holds :class:`PredictorConfig`; ``gates`` says
when an update happens (shared with the calibration); ``predictor`` runs the updates, with
``time_grid`` for the models on the time grid (velocity, stationary), ``blocks`` for several
threads and ``corrections`` for the robot-side input corrections; ``history`` keeps the
motions applied, for particle sets that come back late.
"""

from .config import (MAX_INPUT_MAGNITUDE, MODELS, MotionModel, motion_model, ODOMETRY, OMNI,
                     PredictorConfig, STATIONARY, VELOCITY, VELOCITY_SOURCES)
from .gates import (command_pieces, first_grid_index, gate_passed, is_odometry_jump,
                    odometry_gate_intervals, velocity_grid_intervals, VelocityGrid)
from .history import AppliedMotion, HistoryExceeded, MotionHistory
from .predictor import MotionPredictor, Outcome, PARTICLES_FUTURE_TOLERANCE

__all__ = [
    'AppliedMotion', 'HistoryExceeded', 'MotionHistory', 'PARTICLES_FUTURE_TOLERANCE',
    'MAX_INPUT_MAGNITUDE', 'MODELS', 'MotionModel', 'MotionPredictor', 'ODOMETRY', 'OMNI',
    'Outcome', 'PredictorConfig', 'STATIONARY', 'VELOCITY', 'VELOCITY_SOURCES', 'VelocityGrid',
    'command_pieces', 'first_grid_index', 'gate_passed', 'is_odometry_jump', 'motion_model',
    'odometry_gate_intervals', 'velocity_grid_intervals',
]
