"""The velocity model's noise after a stop (``velocity.stop_diffusion_*``)."""

import math

import numpy as np
import pytest

from motion_model_ros.engine import MotionPredictor
from motion_model_ros.engine.gates import (motion_spans, settling_weight, STOP_DIFFUSION_HORIZON,
                                           stop_settling)
from motion_model_ros.params import config_from_parameters

DECAY = 0.3
RATES = (1e-3, 4e-3)  # m^2/s along and across the heading, rad^2/s


def _engine(count=1, rates=RATES, decay=DECAY, **more):
    values = {'model': 'velocity', 'velocity.stop_diffusion_position': rates[0],
              'velocity.stop_diffusion_theta': rates[1], 'velocity.stop_diffusion_decay': decay,
              'num_particles': count, 'initial_cov.xx': 0.0, 'initial_cov.yy': 0.0,
              'initial_cov.aa': 0.0, 'initial_pose_from_odom': False, 'random_seed': 3,
              **{f'velocity.alpha{i}': 0.0 for i in range(1, 7)}}
    values.update(more)
    return MotionPredictor(config_from_parameters(values))


def test_motion_spans_merge_and_skip_stops():
    commands = [(0.0, 0.5, 0.0), (0.2, 0.5, 0.1), (0.4, 0.0, 0.0), (0.6, 0.3, 0.0)]
    assert motion_spans(commands, 0.0, 1.0, timeout=0.5) == [(0.0, 0.4), (0.6, 1.0)]
    assert motion_spans(commands, 0.1, 0.5, timeout=0.5) == [(0.1, 0.4)]
    # the timeout ends the last command's span
    assert motion_spans(commands, 0.0, 2.0, timeout=0.5) == [(0.0, 0.4), (0.6, 1.1)]
    assert motion_spans([(0.0, 0.0, 0.0)], 0.0, 1.0, 0.5) == []


def test_stop_settling_integrates_the_decay_exactly():
    t = DECAY
    # stopped at 0.5 within the interval
    assert stop_settling([(0.0, 0.5)], 0.0, 1.0, None, t) == pytest.approx(
        t * (1.0 - math.exp(-0.5 / t)), rel=1e-15)
    # the same rest split over two intervals adds up to the same weight
    first = stop_settling([(0.0, 0.5)], 0.0, 0.7, None, t)
    second = stop_settling([], 0.7, 1.0, 0.5, t)
    assert first + second == pytest.approx(t * (1.0 - math.exp(-0.5 / t)), rel=1e-14)
    # rest before a new motion, measured from the previous stop; none after it
    assert stop_settling([(0.4, 1.0)], 0.0, 1.0, -0.2, t) == pytest.approx(
        t * (math.exp(-0.2 / t) - math.exp(-0.6 / t)), rel=1e-15)
    # no stop yet, no decay, all motion, or past the horizon: nothing
    assert stop_settling([], 0.0, 1.0, None, t) == 0.0
    assert stop_settling([(0.0, 0.5)], 0.0, 1.0, None, 0.0) == 0.0
    assert stop_settling([(0.0, 1.0)], 0.0, 1.0, None, t) == 0.0
    late = STOP_DIFFUSION_HORIZON * t
    assert stop_settling([], late, late + 1.0, 0.0, t) == 0.0
    assert stop_settling([], late - 0.1, late + 1.0, 0.0, t) > 0.0


def test_the_cloud_spreads_after_a_stop_by_the_integrated_rates():
    count = 200_000
    engine = _engine(count)
    engine.handle_command(0.0, 0.5, 0.0)  # in force until the 0.5 s timeout
    engine.handle_command(1.0, 0.0, 0.0)
    engine.advance(5.0)
    weight = DECAY * (1.0 - math.exp(-4.5 / DECAY))
    covariance = engine.particles.covariance()
    # sample variances of normal noise: relative standard error sqrt(2 / N); 5 of them
    tolerance = 5.0 * math.sqrt(2.0 / count)
    assert covariance[0, 0] == pytest.approx(RATES[0] * weight, rel=tolerance)
    assert covariance[1, 1] == pytest.approx(RATES[0] * weight, rel=tolerance)
    assert covariance[2, 2] == pytest.approx(RATES[1] * weight, rel=tolerance)
    # the motion itself is unchanged: 0.5 m/s for the 0.5 s the command was in force
    mean = engine.particles.mean()
    assert mean[0] == pytest.approx(0.25, abs=5.0 * math.sqrt(RATES[0] * weight / count))
    engine.close()


def test_updates_at_rest_end_at_the_horizon():
    engine = _engine()
    engine.handle_command(0.0, 0.5, 0.0)
    engine.advance(100.0)
    last = engine.last_update_stamp
    horizon_end = 0.5 + STOP_DIFFUSION_HORIZON * DECAY  # 4.7 s
    # grid times every 0.1 s: the last update's interval starts within the horizon (up to
    # rounding at its exact end) and ends at or after it
    assert last - 0.1 <= horizon_end + 1e-9 and last >= horizon_end - 1e-9
    assert engine.update_count == round(last * 10.0)
    engine.close()


def test_without_rates_a_robot_at_rest_makes_no_update():
    engine = _engine(rates=(0.0, 0.0))
    engine.handle_command(0.0, 0.5, 0.0)
    engine.advance(100.0)
    assert engine.update_count == 5  # 0.1 ... 0.5: while the command is in force
    assert np.all(engine.particles.covariance() == 0.0)
    engine.close()


def test_a_set_from_before_the_stop_gets_the_settling_again():
    count = 100_000
    engine = _engine(count)
    engine.handle_command(0.0, 0.5, 0.0)
    engine.advance(10.0)
    weights = [motion.settling for motion in engine.history.since(1.0)]
    assert sum(weights) == pytest.approx(
        DECAY * (math.exp(-0.5 / DECAY) - math.exp(-STOP_DIFFUSION_HORIZON)), rel=1e-12)
    outcome = engine.replace_particles(1.0, np.zeros((count, 3)), now=10.0)
    assert outcome.reapplied == len(weights)
    covariance = engine.particles.covariance()
    tolerance = 5.0 * math.sqrt(2.0 / count)
    assert covariance[0, 0] == pytest.approx(RATES[0] * sum(weights), rel=tolerance)
    assert covariance[2, 2] == pytest.approx(RATES[1] * sum(weights), rel=tolerance)
    engine.close()


def test_the_decay_must_be_positive():
    with pytest.raises(ValueError, match='stop_diffusion_decay'):
        config_from_parameters({'velocity.stop_diffusion_decay': 0.0})
    with pytest.raises(ValueError, match='stop_diffusion_position'):
        config_from_parameters({'velocity.stop_diffusion_position': -1e-3})


def test_rates_switched_on_after_a_stop_settle_from_that_stop():
    """The stop is known with the rates at 0: switched on during the settling, it goes on."""
    def config(rates):
        return config_from_parameters({
            'model': 'velocity', 'num_particles': 1, 'initial_pose_from_odom': False,
            'cmd_vel_timeout': 30.0, 'velocity.stop_diffusion_position': rates[0],
            'velocity.stop_diffusion_theta': rates[1], 'velocity.stop_diffusion_decay': 5.0})

    engine = MotionPredictor(config(RATES))
    engine.handle_command(0.0, 0.5, 0.0)
    engine.handle_command(1.0, 0.0, 0.0)  # a first stop, with the rates on
    engine.advance(2.0)
    engine.reconfigure(config((0.0, 0.0)))
    engine.handle_command(2.0, 0.5, 0.0)
    engine.handle_command(20.0, 0.0, 0.0)  # the last stop, with the rates off
    engine.advance(20.5)
    engine.reconfigure(config(RATES))
    engine.advance(21.0)
    weight = sum(motion.settling for motion in engine.history.since(20.5))
    assert weight == pytest.approx(5.0 * (math.exp(-0.5 / 5.0) - math.exp(-1.0 / 5.0)),
                                   rel=1e-12)
    engine.close()


def test_the_grid_skips_no_interval_the_weight_counts():
    """At the horizon the skip and the weight decide alike, also where rounding splits them."""
    stop = 16379.800000000001  # 16384.0 - stop < 4.2, but stop + 4.2 == 16384.0
    horizon = STOP_DIFFUSION_HORIZON * DECAY
    assert 16384.0 - stop < horizon and stop + horizon == 16384.0
    engine = _engine()
    engine.handle_command(stop - 0.2, 0.5, 0.0)
    engine.handle_command(stop, 0.0, 0.0)
    engine.advance(stop + 10.0)
    last = engine.history.since(engine.history.start)[-1]
    assert last.stamp == 16384.1
    assert last.settling == float(settling_weight(16384.0 - stop, 16384.1 - stop, DECAY)) > 0.0
    engine.close()


@pytest.mark.parametrize('decay', [2.0, 60.0])
def test_a_clock_jump_after_a_stop_folds_the_settling_into_one_draw(decay):
    """Bounded work, the same variance: more than MAX_SETTLING_STEPS grid times at once."""
    from motion_model_ros.engine.time_grid import MAX_SETTLING_STEPS
    count = 100_000
    timely, jumped = _engine(count, decay=decay), _engine(count, decay=decay)
    for engine in (timely, jumped):
        engine.handle_command(0.0, 0.5, 0.0)
    # the timely engine: one grid time per call, as a 10 Hz timer gives
    steps = round(10.0 * (0.5 + STOP_DIFFUSION_HORIZON * decay)) + 2
    for k in range(1, min(steps, 400) + 1):
        timely.advance(k / 10.0)
    jumped.advance(0.5)
    updates = jumped.update_count
    jumped.advance(0.5 + STOP_DIFFUSION_HORIZON * decay + 1.0)  # one jump over the settling
    assert jumped.update_count - updates == 1  # one draw, one cloud
    horizon = 0.5 + STOP_DIFFUSION_HORIZON * decay
    weight = decay * (1.0 - math.exp(-(math.floor(horizon * 10.0 + 1.0) / 10.0 - 0.5) / decay))
    tolerance = 5.0 * math.sqrt(2.0 / count)
    assert jumped.particles.covariance()[0, 0] == pytest.approx(RATES[0] * weight, rel=tolerance)
    if steps <= 400:  # the timely engine stepped through it all: the same variance
        assert timely.particles.covariance()[0, 0] == pytest.approx(RATES[0] * weight,
                                                                    rel=tolerance)
    # fewer grid times than the threshold are stepped through one by one
    short = _engine(decay=decay)
    short.handle_command(0.0, 0.5, 0.0)
    short.advance(0.5)
    before = short.update_count
    short.advance(0.5 + MAX_SETTLING_STEPS / 10.0 - 0.05)  # grid times 0.6 ... 10.4
    settling = [k for k in range(6, 105) if (k - 1) / 10.0 - 0.5 < STOP_DIFFUSION_HORIZON * decay]
    assert short.update_count - before == len(settling)
    for engine in (timely, jumped, short):
        engine.close()
