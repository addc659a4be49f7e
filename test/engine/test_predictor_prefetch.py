"""The engine's noise prefetch thread never changes a result, only when the work is done."""

import dataclasses
import math
from types import SimpleNamespace
from typing import Callable, List, Optional

import numpy as np
import pytest

from motion_model_ros.ros.handling import clock_reading, MessageHandler
from motion_model_ros.core.prefetch import MIN_INLINE_COUNT, MIN_PREFETCH_COUNT
from motion_model_ros.engine import MotionPredictor, PredictorConfig

BASE = PredictorConfig(num_particles=20000, random_seed=5, update_min_d=0.05)


def _drive(predictor: MotionPredictor, reconfigure_at: int = -1,
           between: Optional[Callable[[int], None]] = None) -> list:
    """
    Feed 60 odometry messages and commands (20 Hz); return the clouds after each event pair.

    ``between(k)`` runs after the events of step ``k`` (e.g. starting a deferred prefetch).
    """
    clouds = []
    for k in range(60):
        if k == reconfigure_at:  # a new count and distribution: the prefetched block is dropped
            predictor.reconfigure(dataclasses.replace(
                predictor.config, num_particles=3000, distribution='triangular'))
        t = 0.05 * k
        outcome = predictor.handle_odometry(t, 0.1 * k, 0.02 * k, 0.03 * k, 2.0, 0.6)
        predictor.handle_command(t, 0.5, 0.3)
        if between is not None:
            between(k)
        if outcome.updated or predictor.config.model == 'velocity':
            clouds.append(predictor.particles.poses.copy())
    predictor.close()
    return clouds


def _assert_same_clouds(expected: list, actual: list) -> None:
    assert len(expected) == len(actual) > 5
    for a, b in zip(expected, actual):
        np.testing.assert_array_equal(a, b)


def _deferred(config: PredictorConfig) -> MotionPredictor:
    engine = MotionPredictor(config)
    engine.defer_prefetch = True
    return engine


@pytest.mark.parametrize('model', ['odometry', 'velocity'])
@pytest.mark.parametrize('reconfigure_at', [-1, 30])
def test_prefetched_noise_gives_the_same_clouds(model, reconfigure_at):
    base = dataclasses.replace(BASE, model=model)
    inline = _drive(MotionPredictor(dataclasses.replace(base, prefetch_noise=False)),
                    reconfigure_at)
    ahead_engine = MotionPredictor(dataclasses.replace(base, prefetch_noise=True))
    ahead = _drive(ahead_engine, reconfigure_at)
    assert len(inline) == len(ahead) > 5
    for a, b in zip(inline, ahead):
        np.testing.assert_array_equal(a, b)
    assert ahead_engine._noise.hits > 5  # the prefetch was really used


def test_fast_trig_changes_steps_by_less_than_a_micrometre_per_metre():
    base = PredictorConfig(num_particles=10000, random_seed=2, update_min_d=0.05)
    exact = _drive(MotionPredictor(base))
    fast = _drive(MotionPredictor(dataclasses.replace(base, fast_trig=True)))
    path = 0.1 * np.hypot(1.0, 0.2) * 60  # metres driven
    # the step error is below 1e-6 of the step length (float32 rounding of heading and
    # product), so after the whole path the positions differ by less than 1e-6 * path
    assert np.max(np.abs(exact[-1][:, :2] - fast[-1][:, :2])) < 1e-6 * path


@pytest.mark.parametrize('model', ['odometry', 'velocity'])
@pytest.mark.parametrize('reconfigure_at', [-1, 30])
def test_deferred_prefetch_gives_the_same_clouds_and_is_used(model, reconfigure_at):
    base = dataclasses.replace(BASE, model=model)
    inline = _drive(MotionPredictor(dataclasses.replace(base, prefetch_noise=False)),
                    reconfigure_at)
    engine = _deferred(base)
    started = []
    deferred = _drive(engine, reconfigure_at, lambda k: started.append(engine.start_prefetch()))
    _assert_same_clouds(inline, deferred)
    assert engine._noise.hits > 5  # the deferred prefetch was really used
    assert sum(started) >= engine._noise.hits  # and only when start_prefetch started it
    assert engine.start_prefetch() is False  # idempotent: nothing waits after close


@pytest.mark.parametrize('model', ['odometry', 'velocity'])
def test_deferred_prefetch_never_started_draws_inline(model):
    base = dataclasses.replace(BASE, model=model)
    inline = _drive(MotionPredictor(dataclasses.replace(base, prefetch_noise=False)))
    engine = _deferred(base)
    never = _drive(engine)
    _assert_same_clouds(inline, never)
    assert engine._noise.hits == engine._noise.misses == 0  # nothing was ever drawn ahead
    assert engine._noise._executor is None  # not even a thread was made


@pytest.mark.parametrize('model', ['odometry', 'velocity'])
def test_deferred_prefetch_started_now_and_then(model):
    """Starting some requests and not others (a publish that failed) changes nothing."""
    base = dataclasses.replace(BASE, model=model)
    inline = _drive(MotionPredictor(dataclasses.replace(base, prefetch_noise=False)))
    engine = _deferred(base)
    sometimes = _drive(engine, between=lambda k: k % 3 == 0 or engine.start_prefetch())
    _assert_same_clouds(inline, sometimes)
    assert engine._noise.hits > 5


def test_velocity_requests_replaced_within_one_event_keep_the_order():
    """
    Several grid steps in one event: each sampler call replaces the last one's request.

    A jump of the clock processes many grid times at once, each a sampler call; none of
    their requests is started, so each draws inline, and the one left is started afterwards.
    """
    # commands only: the cloud starts at initial_pose at once instead of waiting for odometry
    config = dataclasses.replace(BASE, model='velocity', update_rate=50.0, cmd_vel_timeout=1.0,
                                 initial_pose_from_odom=False)
    engines = {name: MotionPredictor(dataclasses.replace(config, prefetch_noise=prefetch))
               for name, prefetch in (('off', False), ('on', True), ('deferred', True))}
    engines['deferred'].defer_prefetch = True
    clouds = {name: [] for name in engines}
    for name, engine in engines.items():
        for k in range(12):
            t = 0.3 * k  # 15 grid steps per command, all processed by the next event
            engine.handle_command(t, 0.4 + 0.01 * k, -0.2)
            engine.advance(t + 0.29)
            engine.start_prefetch()
            clouds[name].append(engine.particles.poses.copy())
        engine.close()
    assert engines['deferred'].update_count == engines['off'].update_count > 100
    for name in ('on', 'deferred'):
        _assert_same_clouds(clouds['off'], clouds[name])
    assert engines['deferred']._noise.hits >= 10  # one per event, the rest drew inline
    assert engines['on']._noise.hits > engines['deferred']._noise.hits


def test_switching_deferral_off_starts_the_waiting_request():
    engine = _deferred(dataclasses.replace(BASE, update_min_d=0.0))
    engine.handle_odometry(0.0, 0.0, 0.0, 0.0)
    engine.handle_odometry(0.1, 0.1, 0.0, 0.0)
    assert engine._noise._requested is not None and engine._noise._pending is None
    engine.defer_prefetch = False
    assert engine._noise._requested is None and engine._noise._pending is not None
    engine.handle_odometry(0.2, 0.2, 0.0, 0.0)
    assert engine._noise.hits == 1
    engine.close()


def test_direct_callers_prefetch_without_starting_it():
    """Without a handler the engine starts the prefetch right after each sampler call."""
    engine = MotionPredictor(dataclasses.replace(BASE, update_min_d=0.0))
    assert engine.defer_prefetch is False
    for k in range(5):
        engine.handle_odometry(0.1 * k, 0.1 * k, 0.0, 0.0)
    assert engine._noise.hits == 3  # the first update had nothing prefetched
    engine.close()


def _odometry(seconds: float, x: float, yaw: float) -> SimpleNamespace:
    sec, nanosec = clock_reading(int(round(seconds * 1e9)))[1]
    header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec),
                             frame_id='odom')
    orientation = SimpleNamespace(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    pose = SimpleNamespace(position=SimpleNamespace(x=x, y=0.0, z=0.0),
                           orientation=orientation)
    twist = SimpleNamespace(linear=SimpleNamespace(x=1.0, y=0.0, z=0.0),
                            angular=SimpleNamespace(x=0.0, y=0.0, z=0.5))
    return SimpleNamespace(header=header, pose=SimpleNamespace(pose=pose),
                           twist=SimpleNamespace(twist=twist))


def _handled(config: PredictorConfig, defer: bool) -> tuple:
    """Run a handler over odometry; return the clouds at each publish and the engine."""
    engine = MotionPredictor(config)
    published: List[np.ndarray] = []
    clock = [0]
    order = []

    def publish(stamp) -> None:
        # the prefetch must not be running while the cloud goes out
        order.append(engine._noise._pending is None)
        published.append(engine.particles.poses.copy())
    handler = MessageHandler(engine, 'odom', lambda: clock_reading(clock[0]), publish,
                             defer_prefetch=defer)
    handler.start()
    for k in range(40):
        clock[0] = int(k * 0.05e9) + 1_000_000
        handler.odometry(_odometry(0.05 * k, 0.1 * k, 0.03 * k))
        if config.model == 'velocity':
            handler.timer(0.05)
    engine.close()
    return published, engine, order


@pytest.mark.parametrize('model', ['odometry', 'velocity'])
def test_handler_starts_the_deferred_prefetch_after_publishing(model):
    config = dataclasses.replace(BASE, model=model, velocity_source='odom',
                                 initial_pose_from_odom=False)
    off, _, _ = _handled(dataclasses.replace(config, prefetch_noise=False), True)
    at_once, at_once_engine, at_once_order = _handled(config, False)
    deferred, engine, order = _handled(config, True)
    _assert_same_clouds(off, at_once)
    _assert_same_clouds(off, deferred)
    assert engine.defer_prefetch is True and at_once_engine.defer_prefetch is False
    assert engine._noise.hits > 5  # started by the handler, used by the next update
    assert all(order)  # never drawing while a cloud was published
    assert not any(at_once_order[1:])  # at once: drawn meanwhile (after the initial cloud)


class _PublishFailed(Exception):
    pass


def test_a_failed_publish_still_starts_the_prefetch_and_its_error_propagates():
    engine = MotionPredictor(dataclasses.replace(BASE, update_min_d=0.0))
    clock = [1_000_000]

    def publish(stamp) -> None:
        raise _PublishFailed('the cloud could not be published')

    handler = MessageHandler(engine, 'odom', lambda: clock_reading(clock[0]), publish)
    try:
        with pytest.raises(_PublishFailed):  # the first pose initialises and publishes
            handler.odometry(_odometry(0.0, 0.0, 0.0))
        for k in range(1, 3):
            clock[0] += 50_000_000
            with pytest.raises(_PublishFailed):
                handler.odometry(_odometry(0.05 * k, 0.1 * k, 0.0))
            assert engine._noise._pending is not None  # the deferred draw began regardless
    finally:
        engine.close()


def test_a_failing_prefetch_start_does_not_hide_the_publish_error(monkeypatch):
    engine = MotionPredictor(dataclasses.replace(BASE, update_min_d=0.0))

    def publish(stamp) -> None:
        raise _PublishFailed('the cloud could not be published')

    def broken_start() -> bool:
        raise RuntimeError('cannot schedule new futures after interpreter shutdown')

    handler = MessageHandler(engine, 'odom', lambda: clock_reading(1_000_000), publish)
    monkeypatch.setattr(engine, 'start_prefetch', broken_start)
    try:
        with pytest.raises(_PublishFailed):  # not the RuntimeError of start_prefetch
            handler.odometry(_odometry(0.0, 0.0, 0.0))
    finally:
        engine.close()


@pytest.mark.parametrize('count, drawn_ahead', [(MIN_PREFETCH_COUNT - 1, False),
                                                (MIN_PREFETCH_COUNT, True)])
def test_small_clouds_draw_their_noise_inline(count, drawn_ahead):
    """Below MIN_PREFETCH_COUNT no thread is started: the same clouds, nothing drawn ahead."""
    config = dataclasses.replace(BASE, num_particles=count, update_min_d=0.0)
    inline = MotionPredictor(dataclasses.replace(config, prefetch_noise=False))
    engine = MotionPredictor(config)
    for k in range(5):
        for predictor in (inline, engine):
            predictor.handle_odometry(0.1 * k, 0.1 * k, 0.0, 0.02 * k)
    np.testing.assert_array_equal(engine.particles.poses, inline.particles.poses)
    assert engine._noise.hits == (3 if drawn_ahead else 0)
    assert (engine._noise._executor is not None) == drawn_ahead  # the thread only if used
    engine.close()
    inline.close()


def test_a_small_cloud_draws_ahead_on_the_handlers_thread_after_publishing():
    """From MIN_INLINE_COUNT to MIN_PREFETCH_COUNT the handler draws ahead: the same clouds."""
    config = dataclasses.replace(BASE, num_particles=MIN_INLINE_COUNT,
                                 initial_pose_from_odom=False)
    off, _, _ = _handled(dataclasses.replace(config, prefetch_noise=False), True)
    deferred, engine, order = _handled(config, True)
    _assert_same_clouds(off, deferred)
    assert engine._noise.hits > 5  # drawn ahead, taken by the next update
    assert engine._noise._executor is None  # on the handler's thread: no worker
    assert all(order)  # nothing drawn ahead while a cloud goes out
    _, tiny, _ = _handled(dataclasses.replace(config, num_particles=MIN_INLINE_COUNT - 1), True)
    assert tiny._noise.hits == 0  # below MIN_INLINE_COUNT the sampler draws it
