"""
The node's handling of its inputs, without rclpy: one copy for the node and the offline mode.

:class:`MessageHandler` turns messages (rclpy's or rosbags' objects: fields are read by
attribute) into :class:`~motion_model_ros.engine.predictor.MotionPredictor` calls and cloud
requests;
:func:`encode_cloud` and :func:`encode_estimate` are what gets published. ``node`` wires
them to subscriptions, timers and publishers; ``bags.offline`` to a bag reader and writer. The
online and offline clouds are the same bytes because this is the only copy.
"""

import contextlib
from typing import Any, Callable, Optional, Sequence, Tuple

from . import messages
from ..engine.predictor import MotionPredictor, Outcome
from .cdr import encode_pose_array, encode_pose_with_covariance_stamped
from .messages import NS, Stamp
from .particles_in import InvalidParticles, particles_event


def clock_reading(nanoseconds: int) -> Tuple[float, Stamp]:
    """Return a clock time in ns as the node's ``_now`` does: ``(seconds, (sec, nanosec))``."""
    sec, nanosec = divmod(int(nanoseconds), NS)
    return nanoseconds / 1e9, (sec, nanosec)


class MessageHandler:
    """
    The node's handling of its inputs, ROS-free: messages in, engine calls, cloud requests out.

    This is what ``MotionModelNode`` does in ``_on_odometry``, ``_on_twist``,
    ``_on_twist_stamped``, ``_stamp_of``, ``_on_timer``, ``_on_initial_pose``, ``_on_reset`` and
    ``_handle``, written against callbacks so that the node and the offline mode run one copy:

    :param engine: the prediction engine.
    :param frame_id: ``global_frame_id``: the frame of the cloud and of accepted initial poses.
    :param now: the clock, returning ``(seconds, (sec, nanosec))``: the node clock online, the
        bag's record time offline.
    :param publish: called with the stamp of a cloud to publish (the particles as they are at
        the call).
    :param warn: called with ``(kind, detail)`` of a rejected or unusual input (the node's
        :class:`~motion_model_ros.ros.diagnostics.WarningLog`).
    :param info: called with an informational log line.
    :param defer_prefetch: set the engine's ``defer_prefetch``: the next update's noise is
        drawn only after :meth:`handle` has requested the cloud
        (:mod:`motion_model_ros.core.prefetch` says why).
    :param coalesce_backlog: the ``coalesce_backlog`` parameter: queued messages at which
        :meth:`odometries`, :meth:`twists` and :meth:`twists_stamped` handle them as one update
        (0 = never, one by one: the offline mode's clouds).

    Messages are read by attribute (rclpy and rosbags messages alike).
    """

    def __init__(self, engine: MotionPredictor, frame_id: str,
                 now: Callable[[], Tuple[float, Stamp]], publish: Callable[[Stamp], None],
                 warn: Callable[[str, str], None] = lambda kind, detail: None,
                 info: Callable[[str], None] = lambda text: None,
                 defer_prefetch: bool = True, coalesce_backlog: int = 0) -> None:
        self.engine = engine
        self.coalesce_backlog = coalesce_backlog
        engine.defer_prefetch = defer_prefetch
        self.frame_id = frame_id
        self.now = now
        self.publish = publish
        self.warn = warn
        self.info = info
        self.updates = 0  # motion updates applied
        self.particle_sets = 0  # particles_in sets taken
        self.motions_reapplied = 0  # motions re-applied to them
        # messages taken with others into one update ('odometry') or one cloud ('commands')
        self.coalesced = {'odometry': 0, 'commands': 0}

    def start(self) -> None:
        """Publish the initial cloud unless it waits for its anchor (the first odometry pose)."""
        if self.engine.anchored:
            self.publish(self.now()[1])  # transient local: late joiners get the estimate

    def odometry(self, msg: Any) -> None:
        """Handle a ``nav_msgs/Odometry``."""
        self._odometries((msg,))

    def odometries(self, msgs: Sequence[Any]) -> None:
        """
        Handle ``nav_msgs/Odometry`` messages that queued up together (oldest first).

        Fewer than :attr:`coalesce_backlog` (or any number if it is 0) are handled one by one,
        as :meth:`odometry`, so a node that keeps up makes the offline mode's clouds. A backlog
        of at least that many becomes one update: each message is checked and taken, but only
        the newest one triggers the update (the engine's ``update=False``), so it costs one
        sampler call and one cloud, with all of the motion (odometry is cumulative). Counted in
        :attr:`coalesced`.
        """
        self._coalesce(self._odometries, msgs)

    def _odometries(self, msgs: Sequence[Any]) -> None:
        outcomes = []
        seconds: Optional[float] = None
        stamp: Optional[Stamp] = None
        for index, msg in enumerate(msgs):
            try:
                event = messages.odometry_event(msg)
            except messages.InvalidOrientation as error:
                self.warn('invalid_quaternion', str(error))
                continue
            seconds, stamp = self.stamp_of(msg)
            outcomes.append((self.engine.handle_odometry(
                seconds, *event[1:], update=index == len(msgs) - 1), seconds, stamp))
        # the last one was rejected: the update the others left waiting, with their stamp
        outcomes.append((self.engine.flush_odometry(), seconds, stamp))
        self.coalesced['odometry'] += len(msgs) - 1
        self._handle_all(outcomes)

    def twist(self, msg: Any) -> None:
        """Handle a ``geometry_msgs/Twist``: it has no stamp and holds from its receipt on."""
        self._twists((msg,))

    def twists(self, msgs: Sequence[Any]) -> None:
        """Handle queued ``geometry_msgs/Twist`` messages, each from its receipt on (now)."""
        self._coalesce(self._twists, msgs)

    def _coalesce(self, handle: Callable[[Sequence[Any]], None], msgs: Sequence[Any]) -> None:
        """Pass ``msgs`` to ``handle`` at once if they are a backlog, else one by one."""
        if not self.coalesce_backlog or len(msgs) < self.coalesce_backlog:
            for msg in msgs:
                handle((msg,))
        else:
            handle(msgs)

    def _twists(self, msgs: Sequence[Any]) -> None:
        outcomes = []
        for msg in msgs:
            seconds, stamp = self.now()
            outcomes.append((self.engine.handle_command(
                seconds, *messages.twist_command(msg)), seconds, stamp))
        self.coalesced['commands'] += len(msgs) - 1
        self._handle_all(outcomes)

    def twist_stamped(self, msg: Any) -> None:
        """Handle a ``geometry_msgs/TwistStamped``."""
        self._twists_stamped((msg,))

    def twists_stamped(self, msgs: Sequence[Any]) -> None:
        """
        Handle queued ``geometry_msgs/TwistStamped`` messages: a backlog is one cloud.

        Every command is recorded and the grid times they pass are processed as they come
        (commands are piecewise-constant controls: none is dropped); of a backlog of at least
        :attr:`coalesce_backlog` only the last cloud is requested (fewer, or 0: one by one).
        """
        self._coalesce(self._twists_stamped, msgs)

    def _twists_stamped(self, msgs: Sequence[Any]) -> None:
        outcomes = []
        for msg in msgs:
            _, v, omega = messages.twist_stamped_command(msg)
            seconds, stamp = self.stamp_of(msg)
            outcomes.append((self.engine.handle_command(seconds, v, omega), seconds, stamp))
        self.coalesced['commands'] += len(msgs) - 1
        self._handle_all(outcomes)

    def stamp_of(self, msg: Any) -> Tuple[float, Stamp]:
        """Return the header stamp of ``msg`` (s, and exact), or the receipt time if unset."""
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if stamp == (0, 0):  # many drivers leave the header empty: 0 is no time
            self.warn('zero_stamp', '')
            return self.now()
        if stamp[1] >= NS:  # not canonical: echo the same instant canonically
            stamp = divmod(stamp[0] * NS + stamp[1], NS)
        return messages.stamp_to_seconds(msg.header.stamp), stamp

    def timer(self, period: float) -> None:
        """
        Advance the velocity grid to one ``period`` (s) behind the clock (the node's timer).

        A grid time is processed by the messages around it while they flow (they may arrive a
        little late); the timer takes over when they stop.
        """
        seconds, _ = self.now()
        self.handle(self.engine.advance(seconds - period), None, None)

    def initial_pose(self, msg: Any) -> None:
        """Handle a ``geometry_msgs/PoseWithCovarianceStamped`` on ``initialpose``."""
        try:
            frame_id, mean, cov = messages.initial_pose_event(msg)
        except ValueError as error:
            self.warn('initialpose_invalid', str(error))
            return
        if frame_id and frame_id != self.frame_id:
            self.warn('initialpose_frame', f"frame '{frame_id}', expected '{self.frame_id}'")
            return
        try:
            self.engine.initialize(mean, cov)
        except ValueError as error:
            self.warn('initialpose_invalid', str(error))
            return
        self.info(f'initial pose ({mean[0]:.3f} m, {mean[1]:.3f} m, {mean[2]:.3f} rad): '
                  'cloud re-drawn')
        self.publish(self.now()[1])

    def particles(self, data: bytes) -> None:
        """
        Handle a serialised ``geometry_msgs/PoseArray`` on ``particles_in``: a new particle set.

        Rejected with a warning, whole: malformed or invalid poses, another frame than
        ``frame_id`` (an empty frame is taken as ``frame_id``, as for initial poses), and what
        :meth:`~motion_model_ros.engine.predictor.MotionPredictor.replace_particles` rejects.
        A zero stamp means now. A new count is logged (once per change). Nothing is published:
        the next update's cloud continues from the set.
        """
        try:
            stamp, frame_id, poses = particles_event(data)
        except InvalidParticles as error:
            self.warn(error.kind, error.detail)
            return
        if frame_id and frame_id != self.frame_id:
            self.warn('particles_in_frame', f"frame '{frame_id}', expected '{self.frame_id}'")
            return
        now = self.now()[0]
        if stamp == (0, 0):
            self.warn('zero_stamp', '')
            seconds = now
        else:
            seconds = (stamp[0] * NS + stamp[1]) / 1e9  # as conversions.stamp_to_seconds
        count = len(self.engine.particles)
        try:
            outcome = self.engine.replace_particles(seconds, poses, now)
            self.particle_sets += outcome.replaced > 0
            self.motions_reapplied += outcome.reapplied
            if outcome.rejected:
                self.warn(outcome.rejected, outcome.detail)
            elif outcome.reset:
                self.warn(outcome.reset, outcome.detail)
            elif outcome.replaced != count:
                self.info(f'particles_in: the cloud has {outcome.replaced} particles now '
                          f'(was {count}; num_particles sizes re-drawn clouds)')
        finally:
            self.engine.start_prefetch()

    def reset(self) -> str:
        """Re-draw the cloud (the ``~/reset`` service); return the service's message."""
        self.engine.reset()
        self.publish(self.now()[1])
        return f'cloud of {len(self.engine.particles)} particles re-drawn'

    def handle(self, outcome: Outcome, event_seconds: Optional[float],
               event_stamp: Optional[Stamp]) -> None:
        """
        Report what the engine rejected or reset, and request a changed cloud.

        Then start the noise prefetch of the next update (with ``max_publish_rate`` a cloud held
        back goes out later, from the node's timer, and may then overlap the draw).
        """
        self._handle_all(((outcome, event_seconds, event_stamp),))

    def _handle_all(self, outcomes: Sequence[Tuple[Outcome, Optional[float],
                                                   Optional[Stamp]]]) -> None:
        """:meth:`handle` of several events taken together: one cloud, the newest."""
        try:
            stamp = None
            for outcome, event_seconds, event_stamp in outcomes:
                stamp = self._report(outcome, event_seconds, event_stamp) or stamp
            if stamp is not None:
                self.publish(stamp)
        except BaseException:
            # even when publishing failed (else the next update draws inline), but the
            # publishing error is the one to report
            with contextlib.suppress(Exception):
                self.engine.start_prefetch()
            raise
        # all of this event's output is out: a small cloud's next noise is drawn here, off
        # the odometry-to-cloud path (core.prefetch)
        self.engine.start_prefetch(inline=True)

    def _report(self, outcome: Outcome, event_seconds: Optional[float],
                event_stamp: Optional[Stamp]) -> Optional[Stamp]:
        """Report ``outcome``; return the stamp of the cloud it changed (None: unchanged)."""
        if outcome.rejected:
            self.warn(outcome.rejected, outcome.detail)
        if outcome.reset == 'initialized_from_odometry':
            self.info('cloud initialised at the first odometry pose')
        elif outcome.reset:
            self.warn(outcome.reset, outcome.detail)
        if outcome.updated:
            self.updates += len(outcome.update_stamps)
            seconds = outcome.update_stamps[-1]
            # echo the message's own stamp exactly when it triggered the update
            return (event_stamp if seconds == event_seconds and event_stamp is not None
                    else messages.seconds_to_stamp(seconds))
        if outcome.reset in REDRAWS and event_stamp is not None:
            return event_stamp
        return None


#: Engine resets after which the cloud differs from the last one published.
REDRAWS = ('initialized_from_odometry', 'time_went_backwards')


def encode_cloud(engine: MotionPredictor, frame_id: str, max_poses: int, stamp: Stamp) -> bytes:
    """
    Return the engine's particles as the node publishes them: a serialised PoseArray.

    Thinned evenly to at most ``max_poses`` (``max_published_poses``; 0 = all), with the
    engine's ``fast_trig`` setting for the quaternions.

    :raises ValueError: the cloud cannot be encoded (e.g. not finite).
    """
    poses = engine.particles.poses
    picks = messages.decimation_indices(len(poses), max_poses)
    return encode_pose_array(poses if picks is None else poses[picks], frame_id, *stamp,
                             fast_trig=engine.config.fast_trig)


def encode_estimate(engine: MotionPredictor, frame_id: str, stamp: Stamp) -> bytes:
    """
    Return the cloud's mean and covariance as the node publishes them.

    A serialised PoseWithCovarianceStamped of every particle: circular mean of the yaw,
    covariance in the x, y and yaw entries of the 6x6 matrix (m^2, m rad, rad^2).

    :raises ValueError: the estimate cannot be encoded (e.g. an overflowed covariance).
    """
    mean, covariance_3x3 = engine.estimate()  # on the engine's sampler threads, if any
    covariance = messages.pose_covariance_6x6(covariance_3x3)
    return encode_pose_with_covariance_stamped(mean, covariance, frame_id, *stamp)
