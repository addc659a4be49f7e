"""
The prediction engine shared by the ROS node and the offline bag processor (numpy only).

:class:`MotionPredictor` owns the particle set and turns a stream of timestamped odometry and
velocity commands into motion updates, with the gating, timing and fault handling that a real
robot needs. The node and the offline mode feed it the same events in the same order, so for
the same seed they compute bit-identical clouds. Times are float seconds on one clock (message
stamps, or the node clock for unstamped commands).
"""

from dataclasses import dataclass, field
import math
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np
import numpy.typing as npt

from ..core._kernels import unit_table
from ..core.angles import wrap_angle
from ..core.odometry_model import sample_motion_model_odometry
from ..core.omni_model import sample_motion_model_omni
from ..core.particles import each_block, ParticleSet
from ..core.prefetch import NoisePrefetcher
from .blocks import BlockSampler
from .config import MAX_INPUT_MAGNITUDE, OMNI, PredictorConfig
from .gates import Command, gate_passed, is_odometry_jump
from .history import AppliedMotion, HistoryExceeded, MotionHistory
from .time_grid import TimeGridUpdates

FloatArray = npt.NDArray[np.float64]
#: A particle set stamped more than this (s) after the clock is from the future: rejected.
PARTICLES_FUTURE_TOLERANCE = 0.1


@dataclass
class Outcome:
    """What one event did: motion updates applied (their stamps), and what was rejected."""

    update_stamps: List[float] = field(default_factory=list)
    rejected: Optional[str] = None  # a short kind, e.g. 'non_finite_odometry'
    reset: Optional[str] = None  # why the odometry reference or the cloud was reset
    detail: str = ''
    replaced: int = 0  # particles taken from a received set (replace_particles)
    reapplied: int = 0  # motions re-applied to it

    @property
    def updated(self) -> bool:
        """Whether at least one motion update was applied."""
        return bool(self.update_stamps)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _all_finite(poses: FloatArray) -> bool:
    """Whether every number of ``poses`` is finite."""
    return bool(np.logical_and.reduce(np.isfinite(poses), axis=None))


class MotionPredictor(TimeGridUpdates):
    """
    Particle prediction from odometry, velocity commands, or time alone.

    Models: odometry (Table 5.6) and Nav2's omni model from odometry poses, velocity
    (Table 5.3) from commands, Beluga's stationary model from time alone.

    Odometry and omni models: consecutive odometry poses are integrated until the robot moved
    more than ``update_min_d`` or turned more than ``update_min_a`` since the last update (so
    the cloud's spread does not depend on the odometry rate), then one update is applied with
    ``u_t = (pose at last update, pose now)``.

    Stationary model: the grid below starts at the first event (or timer call) and every grid
    time diffuses the cloud over the time since the previous one, whatever the inputs; grid
    times passed at once (a late timer, a clock jump) are one diffusion over their whole span
    (the same distribution for Gaussian noise with equal x and y rates).

    Velocity model: updates fall on a fixed grid of times ``k / update_rate``; each applies the
    piecewise-constant command history over its interval (a command older than
    ``cmd_vel_timeout`` counts as a stop). A grid time is processed once an event at or after it
    arrives (:meth:`advance`), so the result depends on the events, not on when a timer fired.

    Faults: non-finite input is rejected, and so are positions and velocities beyond
    :data:`MAX_INPUT_MAGNITUDE` or whose noise variance overflows; time going backwards (a
    restarted or looped source) re-initialises the cloud; time order is checked per stream
    (odometry, commands), because the streams interleave: an odometry message stamped at
    measurement time routinely arrives after a command stamped on receipt. An odometry jump
    larger than ``max_odom_jump_distance`` / ``max_odom_jump_angle`` in one message (an
    odometry reset) re-anchors the odometry without moving the particles. A cloud that an
    update left non-finite (an overflow the checks above did not foresee) is re-drawn as by
    :meth:`reset`, so the node never stays silent.

    Noise prefetch (``prefetch_noise``, :mod:`motion_model_ros.core.prefetch`): started after
    each sampler call, or with :attr:`defer_prefetch` at :meth:`start_prefetch`.

    ``sampler_threads > 1`` (:mod:`.blocks`): each sampler call runs on that many threads, on
    contiguous blocks with generators spawned from the noise stream's seed, without the
    prefetch; the clouds then depend on the thread count (and still not on scheduling).
    """

    def __init__(self, config: PredictorConfig) -> None:
        self.config = config.validate()
        seed = None if config.random_seed < 0 else config.random_seed
        # two streams from one seed: initialisation and resampling, and the samplers' noise
        # (drawn ahead on a thread, so it must not share a generator with anything else)
        init_seed, noise_seed = np.random.SeedSequence(seed).spawn(2)
        self.rng = np.random.default_rng(init_seed)
        self._noise_seed = noise_seed
        self._noise = NoisePrefetcher(np.random.default_rng(noise_seed),
                                      enabled=config.prefetch_noise and
                                      config.sampler_threads == 1)
        self._blocks: Optional[BlockSampler] = None
        # since the last _applied: a sampler call's cloud not yet checked for finiteness
        # (one thread), or a block checked on its thread and found not finite
        self._unchecked = self._overflowed = False
        self._use_threads(config)
        self._defer_prefetch = False
        # the heading table (35 ms, once per process) now, not in the first update, and
        # before sampler threads could build it side by side
        unit_table()
        self.particles = self._initial_cloud(config.initial_pose)
        self.update_count = 0
        self.last_update_stamp: Optional[float] = None
        self._cloud_anchored = not config.initial_pose_from_odom
        self._odom_reference: Optional[FloatArray] = None  # pose at the last odometry update
        self._odom_last: Optional[FloatArray] = None
        self._odom_last_stamp: Optional[float] = None
        self._odom_deferred = False  # odometry taken with update=False awaits its update
        self._last_stamp: Optional[float] = None  # newest event time seen (all streams)
        self._stream_stamps: Dict[str, float] = {}  # newest event time per stream
        self._commands: List[Command] = []
        self._motion_end: Optional[float] = None  # when the last nonzero command ended (s)
        self._next_tick: Optional[int] = None  # index k of the next grid time k / rate
        self._interval_start = 0.0
        # after a reconfiguration: the time up to which motion was already applied, so that
        # the kept command is not applied a second time over the past
        self._grid_from: Optional[float] = None
        self.history = MotionHistory()  # applied motions, for sets that come back late

    # --- configuration ---------------------------------------------------------------------

    def _initial_cloud(self, mean: npt.ArrayLike) -> ParticleSet:
        covariance = np.diag(np.asarray(self.config.initial_cov, dtype=np.float64))
        return ParticleSet.from_gaussian(mean, covariance, self.config.num_particles,
                                         self.rng)

    def reconfigure(self, config: PredictorConfig) -> None:
        """
        Switch to a validated new configuration; takes effect at the next update.

        A new ``num_particles`` resamples the current cloud uniformly (keeping the belief); a
        model, source or rate switch restarts the bookkeeping (odometry reference; velocity grid
        from the time up to which motion was applied, so no command is applied twice).
        """
        config.validate()
        old = self.config
        self.config = config
        self._noise.enabled = config.prefetch_noise and config.sampler_threads == 1
        if config.sampler_threads != old.sampler_threads:
            self._use_threads(config)
        # a received set brings its own count: only a changed parameter resamples
        if config.num_particles != old.num_particles:
            picks = self.rng.integers(0, len(self.particles), config.num_particles)
            self.particles = ParticleSet(self.particles.poses[picks])
        if (config.model != old.model or config.update_rate != old.update_rate
                or config.velocity_source != old.velocity_source):
            self._odom_reference = self._odom_last
            running = old.motion.on_time_grid and self._next_tick is not None
            self._grid_from = self._interval_start if running else self._last_stamp
            self._next_tick = None
            self._commands = self._commands[-1:]
            self.history.restart(self._last_stamp)  # motions of the other model or grid

    def _use_threads(self, config: PredictorConfig) -> None:
        """Run the samplers on ``config.sampler_threads`` threads (new generators if > 1)."""
        if self._blocks is not None:
            self._blocks.close()
            self._blocks = None
        if config.sampler_threads > 1:
            self._noise.close()
            self._blocks = BlockSampler(self._noise_seed, config.sampler_threads)

    def close(self) -> None:
        """Stop the noise prefetch and sampler threads (the predictor stays usable)."""
        self._noise.close()
        if self._blocks is not None:
            self._blocks.close()

    def estimate(self) -> Tuple[FloatArray, FloatArray]:
        """
        Return the cloud's mean pose and 3x3 covariance (:class:`ParticleSet`), on its threads.

        With ``sampler_threads > 1`` the blocks are summed on the sampler threads; the result
        is bit-identical for every thread count (the sums are reduced in block order).
        """
        visit = each_block if self._blocks is None else self._blocks.each_block
        return self.particles.estimate(visit)

    def _sample(self, sampler: Callable[..., Any], control: Any, *arguments: Any,
                **options: Any) -> None:
        """
        Move the cloud in place: ``sampler(control, poses, *arguments, rng, distribution)``.

        On one thread with the noise stream (prefetched if on), else on :attr:`_blocks`.
        """
        config = self.config
        poses = self.particles.poses
        options.update(check_finite=False, fast_trig=config.fast_trig)
        if self._blocks is not None:
            def sample_block(block: FloatArray, rng: np.random.Generator) -> bool:
                sampler(control, block, *arguments, rng, config.distribution, out=block,
                        **options)
                return _all_finite(block)  # on the block's thread, not serially after
            try:
                finite = self._blocks.run(sample_block, poses)
            except BaseException:  # noqa: B902 - the blocks that ran were not all checked
                self._unchecked = True
                raise
            self._overflowed = self._overflowed or not all(finite)
            return
        self._unchecked = True
        count = len(self.particles)
        sampler(control, poses, *arguments, self._noise.rng, config.distribution, out=poses,
                prepared_noise=self._noise.take(count, config.distribution), **options)
        self._prefetch_after_sampler(count, config.distribution)

    def _cloud_overflowed(self) -> bool:
        """
        Whether the sampler calls since the last call left a non-finite number in the cloud.

        Blocks sampled on threads were checked there (:meth:`_sample`); a call on one thread
        is checked here, once for all calls since the last check.
        """
        overflowed = self._overflowed or (self._unchecked
                                          and not _all_finite(self.particles.poses))
        self._overflowed = self._unchecked = False
        return overflowed

    # --- noise prefetch --------------------------------------------------------------------

    @property
    def defer_prefetch(self) -> bool:
        """
        Whether the next sampler call's noise waits for :meth:`start_prefetch` (default False).

        False: the prefetch starts right after each sampler call (for callers that drive the
        engine directly). True: it is only requested then, and a call that follows without
        :meth:`start_prefetch` draws inline. Switching back to False starts a waiting request.
        """
        return self._defer_prefetch

    @defer_prefetch.setter
    def defer_prefetch(self, defer: bool) -> None:
        self._defer_prefetch = bool(defer)
        if not self._defer_prefetch:
            self._noise.start_requested()  # whoever was to start it no longer will

    def start_prefetch(self, inline: bool = False) -> bool:
        """
        Start drawing the next sampler call's noise on the worker thread, if it was deferred.

        Call it once the work that must not compete with the worker is done (publishing the
        cloud). Idempotent: a no-op when nothing waits (no update since, prefetch off, or not
        deferred). Return whether a draw was started. A small cloud's (below
        :data:`~motion_model_ros.core.prefetch.MIN_PREFETCH_COUNT`) is drawn only with
        ``inline``, then on this thread: call it so once the update's output is all out.
        """
        return self._noise.start_requested(inline)

    def _prefetch_after_sampler(self, count: int, distribution: str) -> None:
        # the next call is assumed like this one (same count and distribution)
        if self._defer_prefetch:
            self._noise.request(count, distribution)
        else:
            self._noise.start(count, distribution)

    @property
    def anchored(self) -> bool:
        """
        Whether the cloud has its start: False while it waits for the first odometry pose.

        With ``initial_pose_from_odom`` the cloud waits for the first odometry message (or an
        initial pose); until then no model moves it, so velocity commands before the anchor
        are ignored (:meth:`handle_command` reports ``waiting_for_anchor``). Without it the
        cloud starts at ``initial_pose`` at once.
        """
        return self._cloud_anchored

    def initialize(self, mean: npt.ArrayLike, covariance: npt.ArrayLike) -> None:
        """Re-draw the cloud from a Gaussian (``mean`` (3,), ``covariance`` 3x3, validated)."""
        self.particles = ParticleSet.from_gaussian(mean, covariance, self.config.num_particles,
                                                   self.rng)
        self._overflowed = self._unchecked = False  # a new cloud: nothing left to check
        self._cloud_anchored = True
        self._odom_reference = self._odom_last
        self.history.restart(self._last_stamp)  # a set from before the re-draw is stale

    def reset(self) -> None:
        """Re-draw the cloud around the initial pose (or the latest odometry pose)."""
        if self.config.initial_pose_from_odom:
            if self._odom_last is None:
                self._cloud_anchored = False  # wait for the first odometry pose
                self.particles = self._initial_cloud(self.config.initial_pose)
                self._overflowed = self._unchecked = False
                self._commands = []  # nothing moves a cloud that waits
                self._motion_end = None
                self._next_tick = None
                self.history.restart(self._last_stamp)
                return
            mean: npt.ArrayLike = self._odom_last
        else:
            mean = self.config.initial_pose
        self.initialize(mean, np.diag(self.config.initial_cov))

    # --- events ----------------------------------------------------------------------------

    def _time_ok(self, stamp: float, outcome: Outcome, stream: str) -> bool:
        if not math.isfinite(stamp):
            outcome.rejected = 'non_finite_stamp'
            return False
        previous = self._stream_stamps.get(stream)
        if previous is not None and stamp < previous:
            outcome.reset = 'time_went_backwards'
            outcome.detail = f'{stream} stamp {stamp:.6f} s < previous {previous:.6f} s'
            self._restart_after_time_jump()
            self.history.restart(stamp)
        self._stream_stamps[stream] = stamp
        if self._last_stamp is None or stamp > self._last_stamp:
            self._last_stamp = stamp
        return True

    def _restart_after_time_jump(self) -> None:
        # every stream starts afresh: a looped bag rewinds them all, and a second reset when
        # the other stream's first rewound message arrives would throw away its motion
        self._stream_stamps = {}
        self._last_stamp = None
        self._odom_reference = None
        self._odom_last = None
        self._odom_last_stamp = None
        self._odom_deferred = False
        self._commands = []
        self._motion_end = None
        self._next_tick = None
        self._grid_from = None
        self.reset()

    def handle_odometry(self, stamp: float, x: float, y: float, yaw: float,
                        v: float = 0.0, omega: float = 0.0, update: bool = True) -> Outcome:
        """
        Take one odometry message: pose ``(x, y, yaw)`` (m, rad), twist ``(v, omega)``.

        ``update=False`` (coalescing a backlog of queued messages): the pose and twist are
        taken and checked as usual, but the update they may trigger waits for the next message
        taken with ``update=True`` or for :meth:`flush_odometry`. Odometry is cumulative, so
        the one update from the reference pose to the newest pose carries all their motion
        (the rigid motions compose exactly); the velocity grid keeps every twist recorded. An
        odometry jump first applies the motion waiting before it, as one-by-one updates would.
        """
        outcome = Outcome()
        if not _finite(x, y, yaw):
            outcome.rejected = 'non_finite_odometry_pose'
            return outcome
        if abs(x) > MAX_INPUT_MAGNITUDE or abs(y) > MAX_INPUT_MAGNITUDE:
            outcome.rejected = 'odometry_pose_out_of_range'
            outcome.detail = f'x={x:g} m, y={y:g} m'
            return outcome
        if not self._time_ok(stamp, outcome, 'odometry'):
            return outcome
        pose = np.array([x, y, wrap_angle(yaw)])
        if not self._cloud_anchored:
            self.initialize(pose, np.diag(self.config.initial_cov))
            outcome.reset = outcome.reset or 'initialized_from_odometry'
        if self._odom_last is not None:
            step = pose - self._odom_last
            if is_odometry_jump(math.hypot(step[0], step[1]), abs(wrap_angle(step[2])),
                                self.config.max_odom_jump_distance,
                                self.config.max_odom_jump_angle):
                outcome.reset = 'odometry_jump'
                outcome.detail = (f'moved {math.hypot(step[0], step[1]):.3f} m, '
                                  f'{abs(wrap_angle(step[2])):.3f} rad in one message')
                if self._odom_deferred and not self.config.motion.on_time_grid:
                    self._odom_deferred = False  # the motion up to the jump is not lost
                    assert self._odom_last_stamp is not None  # set with _odom_last
                    self._odometry_update(self._odom_last_stamp, outcome)
                self._odom_reference = pose
        self._odom_last = pose
        self._odom_last_stamp = stamp
        if self._odom_reference is None:
            self._odom_reference = pose
        if self.config.uses_odometry_twist:
            if not _finite(v, omega):
                outcome.rejected = 'non_finite_odometry_twist'
            elif not self._control_ok(v, omega):
                outcome.rejected = 'control_too_large'
                outcome.detail = f'odometry twist v={v:g} m/s, omega={omega:g} rad/s'
            else:
                self._record_command(stamp, v, omega)
        self._odom_deferred = not update
        if update:
            self._update_from_odometry(stamp, outcome)
        return outcome

    def flush_odometry(self) -> Outcome:
        """Apply the update that odometry taken with ``update=False`` left waiting (if any)."""
        outcome = Outcome()
        if self._odom_deferred and self._odom_last_stamp is not None:
            self._odom_deferred = False
            self._update_from_odometry(self._odom_last_stamp, outcome)
        return outcome

    def _update_from_odometry(self, stamp: float, outcome: Outcome) -> None:
        if self.config.motion.on_time_grid:
            self._advance_velocity(stamp, outcome)
        else:
            self._odometry_update(stamp, outcome)

    def handle_command(self, stamp: float, v: float, omega: float) -> Outcome:
        """Take one velocity command ``(v, omega)`` (m/s, rad/s) valid from ``stamp`` on."""
        outcome = Outcome()
        if not _finite(v, omega):
            outcome.rejected = 'non_finite_command'
            return outcome
        if not self._time_ok(stamp, outcome, 'command'):
            return outcome
        if self.config.uses_commands:
            if not self._cloud_anchored:
                outcome.rejected = 'waiting_for_anchor'  # the cloud starts at the anchor
                return outcome
            if self._control_ok(v, omega):
                self._record_command(stamp, v, omega)
            else:
                outcome.rejected = 'control_too_large'
                outcome.detail = f'command v={v:g} m/s, omega={omega:g} rad/s'
            self._advance_velocity(stamp, outcome)
        return outcome

    def advance(self, now: float) -> Outcome:
        """Process the velocity model's grid times up to ``now`` (call it from a timer)."""
        outcome = Outcome()
        if not self.config.motion.on_time_grid or not math.isfinite(now):
            return outcome
        if self._last_stamp is not None and now < self._last_stamp:
            return outcome  # a timer behind the newest message: nothing to do yet
        self._advance_velocity(now, outcome)
        return outcome

    # --- odometry model --------------------------------------------------------------------

    def _odometry_update(self, stamp: float, outcome: Outcome) -> None:
        reference, pose = self._odom_reference, self._odom_last
        assert reference is not None and pose is not None  # set by handle_odometry
        moved = math.hypot(pose[0] - reference[0], pose[1] - reference[1])
        turned = abs(wrap_angle(pose[2] - reference[2]))
        if not gate_passed(moved, turned, self.config.update_min_d, self.config.update_min_a):
            return
        # the gate saw the raw odometry; the sampler gets it corrected (identity by default),
        # and so does a set that comes back late (the history keeps the corrected pair)
        corrected = self.config.input_corrections.odometry_pose(reference, pose)
        odometry = np.array((reference, corrected))  # (2, 3), as np.stack but cheaper
        self._sample_odometry(odometry)
        self._odom_reference = pose
        self._applied(stamp, outcome, AppliedMotion(stamp, odometry=odometry))

    def _sample_odometry(self, odometry: FloatArray) -> None:
        """Move the cloud by the odometry pair ``(x_bar_{t-1}, x_bar_t)`` (Tables 5.6, omni)."""
        config = self.config
        if config.motion is OMNI:
            self._sample(sample_motion_model_omni, odometry, config.omni_alphas,
                         min_translation=config.omni_min_translation)
        else:
            self._sample(sample_motion_model_odometry, odometry, config.odometry_alphas,
                         min_translation=config.min_translation,
                         fold_reverse=config.fold_reverse,
                         rotation_center_offset=config.rotation_center_offset)

    def _applied(self, stamp: float, outcome: Outcome, motion: AppliedMotion) -> None:
        self.history.append(motion)
        if self._cloud_overflowed():
            outcome.reset = 'non_finite_cloud'
            outcome.detail = 'the update overflowed: cloud re-drawn'
            self.reset()
        self.update_count += 1
        self.last_update_stamp = stamp
        outcome.update_stamps.append(stamp)

    # --- particle sets from a measurement step ----------------------------------------------

    def replace_particles(self, stamp: float, poses: npt.ArrayLike,
                          now: Optional[float] = None) -> Outcome:
        """
        Take ``poses`` ((N, 3): x, y, theta in m, rad) as the particle set, at ``stamp`` (s).

        The set is taken as the cloud of the latest update at or before ``stamp``: every
        motion the engine applied after ``stamp`` is applied to it again, with fresh noise
        (:mod:`.history`), and the prediction goes on from it; its count becomes the cloud's
        (``num_particles`` still sizes re-drawn clouds). Motion below the odometry gates stays
        pending for the next update. Nothing is published for it: the next update publishes a
        cloud that continues from the set.

        Rejected (``outcome.rejected``, the particles unchanged): a non-finite stamp or
        poses (``non_finite_stamp``, ``particles_in_invalid``), a stamp more than
        :data:`PARTICLES_FUTURE_TOLERANCE` after ``now`` and after the newest event
        (``particles_in_future``), or one before the oldest motion still kept or before the
        cloud was last re-drawn (``particles_in_too_old``).

        :param now: the clock (s): the node clock, or offline the message's record time.
        """
        outcome = Outcome()
        if not math.isfinite(stamp):
            outcome.rejected = 'non_finite_stamp'
            return outcome
        clock = [t for t in (now, self._last_stamp) if t is not None and math.isfinite(t)]
        if clock and stamp > max(clock) + PARTICLES_FUTURE_TOLERANCE:
            outcome.rejected = 'particles_in_future'
            outcome.detail = (f'stamped {stamp - max(clock):.3f} s after the clock (more than '
                              f'{PARTICLES_FUTURE_TOLERANCE:g} s)')
            return outcome
        try:
            motions = self.history.since(stamp)
        except HistoryExceeded as error:
            outcome.rejected = 'particles_in_too_old'
            outcome.detail = str(error)
            return outcome
        try:
            particles = ParticleSet(poses)
        except ValueError as error:
            outcome.rejected = 'particles_in_invalid'
            outcome.detail = str(error)
            return outcome
        self.particles = particles
        self._cloud_anchored = True  # the first odometry pose must not re-draw it
        for motion in motions:  # the samplers of the model that applied them
            if motion.odometry is not None:
                self._sample_odometry(motion.odometry)
            for control, dt in motion.pieces:
                if self._control_ok(*control):  # as when applied (alphas may have changed)
                    self._sample_velocity(control, dt)
            if motion.settling > 0.0:
                self._sample_settling(motion.settling)
            if motion.diffusion > 0.0:
                self._sample_stationary(motion.diffusion)
        outcome.replaced = len(particles)
        outcome.reapplied = len(motions)
        if self._cloud_overflowed():
            outcome.reset = 'non_finite_cloud'
            outcome.detail = 're-applying the motion overflowed: cloud re-drawn'
            self.reset()
        return outcome
