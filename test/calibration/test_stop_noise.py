"""The noise after a stop: cut as the node cuts it, fitted back, written for the node."""

import math

import numpy as np
import pytest

from motion_model_ros import calibration as cal, params
from motion_model_ros.calibration.judge import ReferenceNoise
from motion_model_ros.calibration.pose import PoseProblem
from motion_model_ros.calibration.stop_noise import (fit_stop_noise, MIN_GAIN, RestSegments,
                                                     rest_segments, StopNoise)
from motion_model_ros.engine import MotionPredictor
from motion_model_ros.params import config_from_parameters

from .synthetic import biased_recording  # noqa: F401  (the package's synthetic data)


def _drive_and_stop(seed, count=400):
    """Commands at 20 Hz in runs of driving and of zero commands, with gaps past the timeout."""
    rng = np.random.default_rng(seed)
    stamps = 1000.0 + np.cumsum(rng.choice([0.05, 0.05, 0.05, 0.8], count))
    moving = (np.arange(count) // 15) % 2 == 0
    velocities = np.where(moving[:, None], [[0.4, 0.2]], 0.0)
    return cal.VelocityStream(stamps, velocities)


@pytest.mark.parametrize('seed', [0, 1])
def test_rest_segments_weigh_each_interval_as_the_node_does(seed):
    decay, timeout = 0.3, 0.5
    commands = _drive_and_stop(seed)
    engine = MotionPredictor(config_from_parameters({
        'model': 'velocity', 'num_particles': 1, 'initial_pose_from_odom': False,
        'cmd_vel_timeout': timeout, 'velocity.stop_diffusion_position': 1e-4,
        'velocity.stop_diffusion_theta': 1e-4, 'velocity.stop_diffusion_decay': decay}))
    applied, seen = [], -math.inf

    def collect():  # the history keeps 10 s: read it as the updates come
        nonlocal seen
        applied.extend(engine.history.since(max(seen, engine.history.start)))
        seen = applied[-1].stamp if applied else seen

    for stamp, (v, omega) in zip(commands.stamps, commands.velocities):
        engine.handle_command(float(stamp), float(v), float(omega))
        collect()
    engine.advance(float(commands.stamps[-1]) + 10.0)
    collect()
    ends = np.array([motion.stamp for motion in applied])
    settled = np.array([motion.settling for motion in applied])
    engine.close()
    assert np.count_nonzero(settled) > 20  # the stops and the timeouts were seen
    ticks = np.round(ends * 10.0)  # the grid k / rate, as the engine computes its times
    segments = rest_segments(commands, (ticks - 1.0) / 10.0, ticks / 10.0, timeout)
    # atol: stamps near 1000 s are resolved to 2e-13 s
    np.testing.assert_allclose(segments.weights(decay), settled, rtol=1e-12, atol=1e-12)
    # every other grid interval weighs nothing: the node made no update there
    grid = np.arange(math.ceil(commands.stamps[0] * 10.0), math.floor(ends[-1] * 10.0) + 1) / 10.0
    others = grid[~np.isin(np.round(grid, 6), np.round(ends, 6))]
    assert np.all(rest_segments(commands, others - 0.1, others, timeout).weights(decay) == 0.0)


def _negative_log_likelihood(problem, segments, noise, x):
    stop = StopNoise(math.exp(x[0]), math.exp(x[1]), math.exp(x[2]), 0.0, 0, True)
    covariance = problem.covariance(np.zeros(6), noise) + stop.covariance(
        segments.weights(stop.decay)) + 1e-12 * np.eye(3)
    residual = problem.residual
    d2 = np.einsum('ni,ni->n', residual, np.linalg.solve(covariance, residual[..., None])[..., 0])
    return 0.5 * float(np.sum(d2 + np.linalg.slogdet(covariance)[1]))


def test_the_fit_recovers_the_rates_and_the_decay():
    """Synthetic rest right after stops: the estimates within 4 standard errors (Fisher)."""
    rng = np.random.default_rng(7)
    n, truth = 6000, (4e-4, 2e-3, 0.25)
    # each interval starts 0 to 1.5 s after its stop; some end in a new motion
    near = rng.uniform(0.0, 1.5, n)
    far = near + np.where(rng.random(n) < 0.8, 0.1, rng.uniform(0.02, 0.1, n))
    segments = RestSegments(np.arange(n), near, far, n)
    weights = segments.weights(truth[2])
    noise = ReferenceNoise(1e-3, 2e-3, 'given')
    base = np.zeros((n, 8, 3, 3))
    base[:, 6] = np.diag([2.0, 2.0, 0.0])
    base[:, 7] = np.diag([0.0, 0.0, 2.0])  # the reference basis of two poses
    cov = (weights[:, None, None] * np.diag([truth[0], truth[0], truth[1]])
           + np.diag([2 * noise.position ** 2, 2 * noise.position ** 2, 2 * noise.heading ** 2]))
    observed = np.einsum('nij,nj->ni', np.linalg.cholesky(cov), rng.standard_normal((n, 3)))
    problem = PoseProblem('velocity', observed, np.zeros((n, 3)), base)
    fit = fit_stop_noise(problem, segments, np.zeros(6), noise, None)
    assert fit.adopted and fit.gain > MIN_GAIN and fit.intervals == n
    # standard errors of the log-parameters from the observed information (central differences)
    x = np.log([fit.position, fit.theta, fit.decay])
    step = 1e-3
    hessian = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            e_i, e_j = np.eye(3)[i] * step, np.eye(3)[j] * step
            hessian[i, j] = (_negative_log_likelihood(problem, segments, noise, x + e_i + e_j)
                             - _negative_log_likelihood(problem, segments, noise, x + e_i - e_j)
                             - _negative_log_likelihood(problem, segments, noise, x - e_i + e_j)
                             + _negative_log_likelihood(problem, segments, noise, x - e_i - e_j)
                             ) / (4 * step * step)
    stderr = np.sqrt(np.diag(np.linalg.inv(hessian)))
    assert np.all(stderr < 0.2)  # the data determine them
    np.testing.assert_array_less(np.abs(x - np.log(truth)), 4.0 * stderr)


def test_without_motion_after_stops_nothing_is_written():
    """Rest that is only the reference's noise: no gain, the rates stay 0 in the file."""
    rng = np.random.default_rng(3)
    n = 2000
    segments = RestSegments(np.arange(n), rng.uniform(0.0, 1.0, n),
                            rng.uniform(1.0, 1.1, n), n)
    noise = ReferenceNoise(1e-3, 2e-3, 'given')
    base = np.zeros((n, 8, 3, 3))
    base[:, 6] = np.diag([2.0, 2.0, 0.0])
    base[:, 7] = np.diag([0.0, 0.0, 2.0])
    observed = rng.standard_normal((n, 3)) * math.sqrt(2.0) * np.array([1e-3, 1e-3, 2e-3])
    fit = fit_stop_noise(PoseProblem('velocity', observed, np.zeros((n, 3)), base), segments,
                         np.zeros(6), noise, None)
    assert not fit.adopted
    assert fit.parameters()['velocity.stop_diffusion_position'] == 0.0
    assert fit.parameters()['velocity.stop_diffusion_theta'] == 0.0


def test_the_written_noise_after_a_stop_loads_into_the_node(tmp_path):
    from .test_logs import synthetic_mrclam
    commands, reference, _ = cal.read_mrclam(synthetic_mrclam(tmp_path))
    result = cal.calibrate_velocity(commands, reference, cal.CalibrationSettings(folds=3))
    assert isinstance(result.stop_noise, StopNoise)
    assert 'noise after a stop' in result.summary()
    high = params.PARAMETER_SPECS['velocity.stop_diffusion_position'].high
    decay_high = params.PARAMETER_SPECS['velocity.stop_diffusion_decay'].high
    result.stop_noise = StopNoise(high, 3e-3, decay_high, 10.0, 50, True)  # at the limits
    path = tmp_path / 'velocity.yaml'
    path.write_text(cal.parameter_yaml([result]))
    values = params.resolve_parameters(params.parameters_for_node(
        params.read_parameter_file(path)))
    config = params.config_from_parameters(values)
    assert config.stop_diffusion.as_tuple() == (high, high, 3e-3)
    assert config.stop_diffusion_decay == decay_high


def test_a_fit_at_the_limits_writes_values_the_node_takes():
    """Rest motion beyond the largest rates: the fit stops at the limits, within the ranges."""
    rng = np.random.default_rng(1)
    n = 500
    near = rng.uniform(0.0, 0.2, n)
    segments = RestSegments(np.arange(n), near, near + 0.1, n)
    base = np.zeros((n, 8, 3, 3))
    base[:, 6] = np.diag([2.0, 2.0, 0.0])
    base[:, 7] = np.diag([0.0, 0.0, 2.0])
    # 30 m and 30 rad per 0.1 s at rest (a misaligned reference): W <= 0.1 s, rates <= 100
    observed = rng.standard_normal((n, 3)) * 30.0
    fit = fit_stop_noise(PoseProblem('velocity', observed, np.zeros((n, 3)), base), segments,
                         np.zeros(6), ReferenceNoise(1e-3, 2e-3, 'given'), None)
    assert fit.adopted
    values = fit.parameters()
    # at least one rate at its upper limit, which exp(log(limit)) exceeds; none above
    limits = {name: params.PARAMETER_SPECS[f'velocity.stop_diffusion_{name}'].high
              for name in ('position', 'theta', 'decay')}
    assert any(values[f'velocity.stop_diffusion_{name}'] == limits[name]
               for name in ('position', 'theta'))
    assert all(values[f'velocity.stop_diffusion_{name}'] <= limit
               for name, limit in limits.items())
    config = config_from_parameters(params.resolve_parameters(values))
    assert config.stop_diffusion.as_tuple() == (values['velocity.stop_diffusion_position'],
                                                values['velocity.stop_diffusion_position'],
                                                values['velocity.stop_diffusion_theta'])


def test_a_fit_without_the_noise_after_a_stop_writes_zero_rates(tmp_path):
    """The noise-space fit's alphas are the book's model's: a file over an earlier one is so."""
    from .test_logs import synthetic_mrclam
    commands, reference, _ = cal.read_mrclam(synthetic_mrclam(tmp_path))
    result = cal.calibrate_velocity(commands, reference,
                                    cal.CalibrationSettings(folds=3, fit_space='noise'))
    assert result.stop_noise is None
    values, _ = cal.parameter_values([result])
    assert values['velocity.stop_diffusion_position'] == 0.0
    assert values['velocity.stop_diffusion_theta'] == 0.0


def test_a_long_decay_is_found_from_rest_long_after_the_stops():
    """Every rest part 7 to 40 s after its stop: the 10 s start finds the 8 s decay."""
    rng = np.random.default_rng(11)
    n, truth = 4000, (2e-4, 1e-3, 8.0)
    near = rng.uniform(7.0, 40.0, n)
    segments = RestSegments(np.arange(n), near, near + 0.1, n)
    weights = segments.weights(truth[2])
    noise = ReferenceNoise(1e-4, 2e-4, 'given')
    base = np.zeros((n, 8, 3, 3))
    base[:, 6] = np.diag([2.0, 2.0, 0.0])
    base[:, 7] = np.diag([0.0, 0.0, 2.0])
    cov = (weights[:, None, None] * np.diag([truth[0], truth[0], truth[1]])
           + np.diag([2 * noise.position ** 2, 2 * noise.position ** 2, 2 * noise.heading ** 2]))
    observed = np.einsum('nij,nj->ni', np.linalg.cholesky(cov), rng.standard_normal((n, 3)))
    fit = fit_stop_noise(PoseProblem('velocity', observed, np.zeros((n, 3)), base), segments,
                         np.zeros(6), noise, None)
    assert fit.adopted
    # the decay within a factor 1.5 (its information here is that of a few hundred intervals)
    assert truth[2] / 1.5 < fit.decay < truth[2] * 1.5
