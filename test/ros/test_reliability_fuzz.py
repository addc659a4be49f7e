"""
Fast in-process fuzzing of the node's input path: conversions and the engine, no DDS.

A :class:`Pipeline` runs the node's own input handling without rclpy (its raw-bytes
deserialisation step, then :class:`~motion_model_ros.ros.handling.MessageHandler`: conversions,
:class:`MotionPredictor`, the node's :class:`WarningLog`), fed by the seeded
:class:`fuzz_messages.MessageFuzzer`: good and spoiled odometry, commands and initial poses,
timer ticks, resets, clock jumps and malformed CDR bytes. After every event the particles
must be finite and as many as configured, every cloud the node would publish must encode, no
event may take long (a hang is a failure), and the warnings must be exactly one line when a
kind starts and one when a repeating kind stops. A good trajectory after the abuse must still
move the cloud. Parameter sets are fuzzed the same way: an invalid set is refused whole, a
valid one is taken exactly and works at the next update.
"""

import math
import signal
import time
from typing import Any, Dict, List, Tuple

from fuzz_messages import MessageFuzzer, mutate_cdr, random_parameter_value
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from motion_model_ros import params
from motion_model_ros.engine import MotionPredictor, PredictorConfig
from motion_model_ros.engine.blocks import MIN_THREAD_PARTICLES
from motion_model_ros.ros import messages
from motion_model_ros.ros.diagnostics import QUIET_PERIOD, WARNING_TEXTS, WarningLog
from motion_model_ros.ros.handling import encode_cloud, encode_estimate, MessageHandler

EVENTS_PER_CONFIG = 2000
MAX_EVENT_SECONDS = 0.5
TIMER_PERIOD = 0.1

CONFIGS = {
    'odometry': dict(model='odometry', update_min_d=0.05, update_min_a=0.05),
    'odometry_triangular_fast': dict(
        model='odometry', distribution='triangular', fast_trig=True, fold_reverse=False,
        update_min_d=0.0, update_min_a=0.0, max_odom_jump_distance=1.0e6,
        max_odom_jump_angle=2 * math.pi),
    'velocity_twist': dict(model='velocity', update_rate=10.0),
    'velocity_stamped_fast': dict(model='velocity', update_rate=50.0, fast_trig=True,
                                  cmd_vel_timeout=1.0, distribution='normal_12'),
    'velocity_odom_twist': dict(model='velocity', velocity_source='odom', update_rate=20.0,
                                initial_pose_from_odom=False),
}
STAMPED = {'velocity_stamped_fast'}


class ListLogger:
    """A logger that keeps its warnings (``(kind, text)``)."""

    def __init__(self) -> None:
        self.lines: List[str] = []

    def warning(self, text: str) -> None:
        self.lines.append(text)

    def info(self, text: str) -> None:
        self.lines.append(text)


class Pipeline:
    """
    The node's input path without rclpy: its raw-bytes step, then its own MessageHandler.

    ``now`` is the node clock (s; it may jump back like a looped /clock); ``wall`` is the
    monotonic clock of the warning log, checked once a second of it (as the node's diagnostics
    timer does). Every cloud the node would publish is encoded as the node encodes it.
    """

    def __init__(self, config: PredictorConfig, now: float) -> None:
        self.engine = MotionPredictor(config)
        self.now = now
        self.wall = 0.0
        self.logger = ListLogger()
        self.warnings = WarningLog(self.logger, clock=lambda: self.wall)
        self.checks: List[float] = []  # wall times of the warning log's checks
        self.occurrences: Dict[str, List[float]] = {}  # kind -> wall times
        self.published = 0
        self.estimates_failed = 0
        self.handler = MessageHandler(
            self.engine, 'odom', lambda: (self.now, messages.seconds_to_stamp(self.now)),
            self.publish, warn=self.warn)
        self.handler.start()

    @property
    def updates(self) -> int:
        return self.handler.updates

    def warn(self, kind: str, detail: str = '') -> None:
        assert kind in WARNING_TEXTS, f'the node has no message for kind {kind!r}'
        self.occurrences.setdefault(kind, []).append(self.wall)
        self.warnings.warn(kind, detail)

    def check(self) -> None:
        self.checks.append(self.wall)
        self.warnings.check()

    def odometry(self, msg: Odometry) -> None:
        self.handler.odometry(msg)

    def twist(self, msg: Twist) -> None:
        self.handler.twist(msg)

    def twist_stamped(self, msg: TwistStamped) -> None:
        self.handler.twist_stamped(msg)

    def initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        self.handler.initial_pose(msg)

    def timer(self) -> None:
        self.handler.timer(TIMER_PERIOD)

    def reset(self) -> None:
        self.handler.reset()

    def raw(self, msg_type: Any, data: bytes) -> None:
        try:
            msg = deserialize_message(data, msg_type)
        except Exception as error:  # as the node: RMWError for truncated or garbage CDR
            self.warn('malformed_message', str(error))
            return
        {Odometry: self.odometry, Twist: self.twist, TwistStamped: self.twist_stamped,
         PoseWithCovarianceStamped: self.initial_pose}[msg_type](msg)

    def publish(self, stamp: Tuple[int, int]) -> None:
        """Encode the cloud and the estimate as the node does; the cloud must always encode."""
        encode_cloud(self.engine, 'odom', 0, stamp)  # raises on a non-finite particle
        self.published += 1
        try:
            encode_estimate(self.engine, 'odom', stamp)
        except ValueError:
            self.estimates_failed += 1  # the node warns 'cloud_not_published' and skips it


def _config(name: str, seed: int, **overrides: Any) -> PredictorConfig:
    return PredictorConfig(num_particles=64, random_seed=seed,
                           **{**CONFIGS[name], **overrides}).validate()


class _Deadline:
    """Fail (instead of hanging) if the block runs longer than ``seconds``."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def _expired(self, *_: Any) -> None:
        raise TimeoutError(f'fuzzing took more than {self.seconds} s: an event hangs')

    def __enter__(self) -> '_Deadline':
        self._previous = signal.signal(signal.SIGALRM, self._expired)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)
        return self

    def __exit__(self, *exc: Any) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, self._previous)


def _episodes(times: List[float], checks: List[float]) -> List[int]:
    """Occurrences per episode: one ends at the first check QUIET_PERIOD after its last one."""
    counts: List[int] = []
    last = None
    for t in times:
        ended = last is not None and any(last + QUIET_PERIOD <= c <= t for c in checks)
        if last is None or ended:
            counts.append(0)
        counts[-1] += 1
        last = t
    return counts


def _check_warning_log(pipeline: Pipeline) -> None:
    """Exactly the lines the log promises: one per start, one per stop of a repeating kind."""
    for kind, times in pipeline.occurrences.items():
        starts = [line for line in pipeline.logger.lines if f'[{kind};' in line]
        stops = [line for line in pipeline.logger.lines if f'[{kind}] stopped' in line]
        episodes = _episodes(times, pipeline.checks)
        assert len(starts) == len(episodes), (kind, starts)
        assert all('further ones counted in /diagnostics' in line for line in starts)
        # every episode ended by a check is over; the last one may still run
        ended = episodes if any(c >= times[-1] + QUIET_PERIOD for c in pipeline.checks) \
            else episodes[:-1]
        assert [int(line.split('stopped: ')[1].split()[0]) for line in stops] == \
            [count for count in ended if count > 1], (kind, stops)
        assert pipeline.warnings.counts[kind] == len(times)


def _run(name: str, seed: int) -> Tuple[Pipeline, MessageFuzzer]:
    rng = np.random.default_rng(seed)
    fuzzer = MessageFuzzer(rng, bad=0.5, step=0.02)
    pipeline = Pipeline(_config(name, seed), fuzzer.now)
    stamped = name in STAMPED
    for index in range(EVENTS_PER_CONFIG):
        fuzzer.advance()
        pipeline.now = fuzzer.now
        pipeline.wall += 0.02
        if index % 50 == 0:
            pipeline.check()
        roll = rng.random()
        started = time.perf_counter()
        try:
            if roll < 0.4:
                pipeline.odometry(fuzzer.odometry())
            elif roll < 0.65:
                if stamped:
                    pipeline.twist_stamped(fuzzer.twist_stamped())
                else:
                    pipeline.twist(fuzzer.twist())
            elif roll < 0.72:
                pipeline.initial_pose(fuzzer.initial_pose())
            elif roll < 0.85:
                pipeline.timer()
            elif roll < 0.86:
                pipeline.reset()
            elif roll < 0.87:
                fuzzer.now -= float(rng.uniform(1.0, 30.0))  # a looped /clock
            else:
                msg_type, make = [(Odometry, fuzzer.odometry), (Twist, fuzzer.twist),
                                  (TwistStamped, fuzzer.twist_stamped),
                                  (PoseWithCovarianceStamped, fuzzer.initial_pose)][
                                      int(rng.integers(4))]
                mutation, data = mutate_cdr(rng, serialize_message(make()))
                fuzzer.kinds[f'cdr:{mutation}'] = fuzzer.kinds.get(f'cdr:{mutation}', 0) + 1
                pipeline.raw(msg_type, data)
        except Exception as error:
            raise AssertionError(f'{name}, seed {seed}, event {index}: {error!r}') from error
        elapsed = time.perf_counter() - started
        assert elapsed < MAX_EVENT_SECONDS, f'{name}, event {index} took {elapsed:.3f} s'
        poses = pipeline.engine.particles.poses
        assert poses.shape == (64, 3)
        assert np.isfinite(poses).all(), f'{name}, seed {seed}, event {index}: non-finite'
    return pipeline, fuzzer


@pytest.mark.parametrize('name', sorted(CONFIGS))
def test_fuzzed_input_never_breaks_the_engine(name):
    with _Deadline(60.0):
        pipeline, fuzzer = _run(name, seed=sum(map(ord, name)))
    _check_warning_log(pipeline)
    assert pipeline.published > 10, 'the fuzz never moved the cloud: it tests nothing'
    assert pipeline.estimates_failed == 0  # no input makes a cloud whose estimate overflows
    assert 'non_finite_cloud' not in pipeline.warnings.counts  # the last resort stayed unused
    assert sum(v for k, v in fuzzer.kinds.items() if k.startswith('cdr:')) > 100
    # the kinds of bad input each config must have met and reported
    expected = {'invalid_quaternion', 'malformed_message', 'zero_stamp', 'initialpose_invalid',
                'initialpose_frame', 'odometry_pose_out_of_range', 'non_finite_odometry_pose',
                'time_went_backwards'}
    if name == 'odometry':
        expected |= {'odometry_jump'}
    if name == 'velocity_twist':
        expected |= {'non_finite_command', 'control_too_large'}
    if name == 'velocity_odom_twist':
        expected |= {'non_finite_odometry_twist', 'control_too_large'}
    assert expected <= set(pipeline.warnings.counts), sorted(pipeline.warnings.counts)
    # still working: a good trajectory moves the cloud again
    good = MessageFuzzer(np.random.default_rng(1), bad=0.0, now=fuzzer.now + 100.0)
    good.pose = fuzzer.pose.copy()
    before = pipeline.updates
    for _ in range(60):
        good.advance()
        pipeline.now = good.now
        pipeline.odometry(good.odometry())
        if name in STAMPED:
            pipeline.twist_stamped(good.twist_stamped())
        else:
            pipeline.twist(good.twist())
    assert pipeline.updates > before + 5
    assert np.isfinite(pipeline.engine.particles.poses).all()


def test_far_future_stamp_does_not_hang_the_velocity_grid():
    """A command stamped decades ahead used to cost one loop pass per grid time (a hang)."""
    # commands only: the cloud starts at initial_pose (it would wait for odometry otherwise)
    engine = MotionPredictor(_config('velocity_stamped_fast', 3, initial_pose_from_odom=False))
    engine.handle_command(1.7e9, 0.5, 0.1)
    with _Deadline(5.0):
        started = time.perf_counter()
        outcome = engine.handle_command(2.0 ** 31 - 1, 0.5, 0.1)
        assert time.perf_counter() - started < 0.5
    assert outcome.updated and np.isfinite(engine.particles.poses).all()


def test_skipping_idle_grid_times_changes_nothing():
    """Idle gaps skipped at once give the bit-identical cloud of stepping through them."""
    def run(gap_steps):
        engine = MotionPredictor(_config('velocity_twist', 8, initial_pose_from_odom=False))
        t = 100.0
        for k in range(40):
            t += 0.05 if k % 10 else 3.0  # a pause of 3 s every 10 commands
            engine.handle_command(t, 0.4, 0.3)
            for _ in range(gap_steps):  # timer ticks in between (the old path)
                engine.advance(t - 0.01)
        engine.advance(t + 5.0)
        return engine.particles.poses.copy(), engine.update_count
    skipped, stepped = run(0), run(3)
    assert skipped[1] == stepped[1] > 0
    assert np.array_equal(skipped[0], stepped[0])


@pytest.mark.parametrize('fast_trig', [False, True])
def test_overflowing_velocity_is_rejected_and_the_engine_keeps_going(fast_trig):
    """These used to raise out of the engine (killing the node) or leave a NaN cloud."""
    config = PredictorConfig(model='velocity', num_particles=50, random_seed=4,
                             fast_trig=fast_trig, initial_pose_from_odom=False)
    engine = MotionPredictor(config)
    t = 10.0
    for v, omega in [(1e200, 0.0), (0.0, 1e160), (1.7e308, 1.7e308), (1e100, 1e100),
                     (0.5, 1e45), (1e153, 0.0), (1.1e9, 0.0)]:
        for _ in range(3):
            t += 0.1
            outcome = engine.handle_command(t, v, omega)
            assert np.isfinite(engine.particles.poses).all(), (v, omega)
            assert outcome.rejected == 'control_too_large'
            assert not outcome.updated
    t += 1.0
    engine.handle_command(t, 1e9, 1e9)  # the largest accepted
    assert engine.handle_command(t + 0.5, 0.5, 0.0).updated
    assert np.isfinite(engine.particles.poses).all()


@pytest.mark.parametrize('threads, count, row', [
    (1, 50, 3), (2, 50, 3),  # two threads, one block: the call on this thread
    (2, 2 * MIN_THREAD_PARTICLES + 9, 3),  # checked on this thread's block
    (2, 2 * MIN_THREAD_PARTICLES + 9, -1),  # checked on the pool's block
])
def test_a_non_finite_cloud_is_redrawn(threads, count, row):
    """The last resort: whatever overflowed, the next update re-draws instead of going on."""
    engine = MotionPredictor(PredictorConfig(num_particles=count, random_seed=2,
                                             update_min_d=0.0, sampler_threads=threads))
    try:
        engine.handle_odometry(1.0, 0.0, 0.0, 0.0)
        engine.particles.poses[row, 0] = math.nan  # as if an update had overflowed
        outcome = engine.handle_odometry(1.1, 0.1, 0.0, 0.0)
        assert outcome.updated and outcome.reset == 'non_finite_cloud'
        assert np.isfinite(engine.particles.poses).all()
        assert outcome.reset in WARNING_TEXTS
        following = engine.handle_odometry(1.2, 0.2, 0.0, 0.0)
        assert following.updated and following.reset is None  # nothing left over
    finally:
        engine.close()


def test_fuzzed_parameter_sets_are_refused_whole_or_taken_exactly():
    rng = np.random.default_rng(2024)
    engine = MotionPredictor(PredictorConfig(num_particles=100, random_seed=1))
    values = {spec.name: spec.default for spec in params.PARAMETERS}
    fuzzer = MessageFuzzer(np.random.default_rng(5), bad=0.0)
    accepted = refused = 0
    with _Deadline(60.0):
        for _ in range(2000):
            names = rng.choice(len(params.PARAMETERS), int(rng.integers(1, 6)),
                               replace=False)
            change, surely_valid = {}, True
            for index in names:
                spec = params.PARAMETERS[index]
                value, valid = random_parameter_value(rng, spec, {'num_particles': (1, 3000)})
                change[spec.name] = value
                surely_valid &= valid
            try:
                config = params.config_from_parameters({**values, **change})
            except (ValueError, TypeError) as error:
                assert not surely_valid, f'{change} refused: {error}'
                refused += 1
                continue
            accepted += 1
            values.update({k: params.check_parameter(params.PARAMETER_SPECS[k], v)
                           for k, v in change.items()})
            assert config == params.config_from_parameters(values)
            assert config.num_particles == values['num_particles']
            assert config.model == values['model']
            engine.reconfigure(config)
            assert len(engine.particles) == config.num_particles  # at once, never half
            for _ in range(2):
                fuzzer.advance(0.05)
                engine.handle_odometry(fuzzer.now, *fuzzer.pose, *fuzzer.velocity)
                engine.handle_command(fuzzer.now, *fuzzer.velocity)
                engine.advance(fuzzer.now)
            assert len(engine.particles) == config.num_particles
            assert np.isfinite(engine.particles.poses).all()
    assert accepted > 300 and refused > 300
