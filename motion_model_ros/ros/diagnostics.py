"""
The node's warnings and health figures, ROS-free: what ``/diagnostics`` reports, and its rules.

:class:`WarningLog` logs a kind of warning once when it starts and once when it stops (no
occurrence for :data:`QUIET_PERIOD` s) and counts every occurrence; :class:`Rates` turns
counters into rates between two reports; :func:`status` applies the OK / WARN / ERROR rules
(documented in the README, section Diagnostics) to a :class:`Snapshot`. The node publishes
the result as one ``diagnostic_msgs/DiagnosticStatus`` at 1 Hz.
"""

from dataclasses import dataclass, field
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

#: Seconds without an occurrence after which a repeating warning counts as stopped.
QUIET_PERIOD = 10.0

#: Levels of diagnostic_msgs/DiagnosticStatus (its byte constants).
OK, WARN, ERROR = 0, 1, 2

WARNING_TEXTS = {
    'non_finite_odometry_pose': 'ignored an odometry message with a non-finite pose',
    'non_finite_odometry_twist': 'odometry twist is not finite: pose used, twist ignored',
    'invalid_quaternion': 'ignored an odometry message with a zero or non-finite quaternion',
    'non_finite_command': 'ignored a velocity command that is not finite',
    'control_too_large': 'ignored a velocity beyond 1e9 or so large that its noise overflows',
    'odometry_pose_out_of_range': 'ignored an odometry message with a position beyond 1e9 m',
    'non_finite_cloud': 'an update overflowed to a non-finite cloud: cloud re-drawn',
    'malformed_message': 'ignored a message that could not be deserialised',
    'invalid_parameter_request': 'rejected a malformed parameter request',
    'non_finite_stamp': 'ignored a message with a non-finite stamp',
    'zero_stamp': 'a message has no stamp (0): using the time of receipt instead',
    'time_went_backwards': 'time went backwards: cloud re-initialised',
    'odometry_jump': 'odometry jumped: re-anchored without moving the particles',
    'initialpose_frame': 'ignored an initialpose in another frame',
    'initialpose_invalid': 'ignored an invalid initialpose',
    'cloud_not_published': 'could not encode the cloud',
    'waiting_for_anchor': 'ignored a velocity command: the cloud waits for the first odometry '
                          'pose (initial_pose_from_odom)',
    'particles_in_invalid': 'ignored a particles_in set with invalid poses',
    'particles_in_frame': 'ignored a particles_in set in another frame',
    'particles_in_future': 'ignored a particles_in set stamped in the future',
    'particles_in_too_old': 'ignored a particles_in set older than the motion history',
}


@dataclass
class _Episode:
    """One run of a warning kind: since when, the last occurrence, how many."""

    started: float
    last: float
    count: int = 1


class WarningLog:
    """
    Warnings by kind: one log line when a kind starts, one when it stops, counts always.

    A kind *starts* at its first occurrence (or the first after it stopped) and *stops* once
    :meth:`check` finds no occurrence for ``quiet`` seconds; the stop line (only for a kind
    that repeated) gives the count and duration. So a stream of zero-stamped odometry costs
    two log lines, however long it lasts; :attr:`counts` holds the totals for diagnostics.

    :param logger: has ``warning(text)`` and ``info(text)`` (an rclpy logger).
    :param quiet: seconds without occurrence that end an episode.
    :param clock: monotonic seconds.
    """

    def __init__(self, logger: Any, quiet: float = QUIET_PERIOD,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._logger = logger
        self._quiet = quiet
        self._clock = clock
        self._episodes: Dict[str, _Episode] = {}
        self.counts: Dict[str, int] = {}

    def warn(self, kind: str, detail: str = '') -> None:
        """Count one occurrence of ``kind``; log it if the kind was not already repeating."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        now = self._clock()
        episode = self._episodes.get(kind)
        if episode is not None:
            episode.last = now
            episode.count += 1
            return
        self._episodes[kind] = _Episode(started=now, last=now)
        text = WARNING_TEXTS.get(kind, kind) + (f' ({detail})' if detail else '')
        self._logger.warning(f'{text} [{kind}; further ones counted in /diagnostics until '
                             f'they stop for {self._quiet:g} s]')

    def check(self) -> List[str]:
        """End the episodes quiet for ``quiet`` s (logging those that repeated); return them."""
        now = self._clock()
        ended = [kind for kind, episode in self._episodes.items()
                 if now - episode.last >= self._quiet]
        for kind in ended:
            episode = self._episodes.pop(kind)
            if episode.count > 1:
                self._logger.info(f'[{kind}] stopped: {episode.count} in '
                                  f'{episode.last - episode.started:.1f} s')
        return ended

    @property
    def active(self) -> Tuple[str, ...]:
        """Kinds that occurred within the last ``quiet`` seconds (as of the last check)."""
        return tuple(sorted(self._episodes))


class Rates:
    """Rates (1/s) of monotonically growing counters between two calls of :meth:`update`."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._last: Optional[Tuple[float, Dict[str, int]]] = None
        self.rates: Dict[str, float] = {}

    def update(self, counters: Dict[str, int]) -> Dict[str, float]:
        """Return each counter's rate since the previous call (0 on the first call)."""
        now = self._clock()
        if self._last is None:
            self.rates = dict.fromkeys(counters, 0.0)
        else:
            then, previous = self._last
            elapsed = max(now - then, 1e-9)
            self.rates = {name: (value - previous.get(name, 0)) / elapsed
                          for name, value in counters.items()}
        self._last = (now, dict(counters))
        return self.rates


@dataclass
class Snapshot:
    """What the node reports once a second (counters are totals since start)."""

    state: str  # lifecycle state label: unconfigured, inactive, active, finalized
    configure_error: Optional[str] = None  # reason of the last failed configure, if any
    model: str = ''
    particles: int = 0
    anchored: bool = True  # False: the cloud waits for its first odometry pose
    update_rate: float = 0.0  # updates/s over the last period
    input_rates: Dict[str, float] = field(default_factory=dict)  # topic -> messages/s
    inputs_received: Dict[str, int] = field(default_factory=dict)  # topic -> total
    # topic -> (the name it resolved to, matched publishers): while active
    input_publishers: Dict[str, Tuple[str, int]] = field(default_factory=dict)
    # topic -> (the name it resolved to, matched subscriptions): while active
    output_subscribers: Dict[str, Tuple[str, int]] = field(default_factory=dict)
    inputs_lost: int = 0  # reported lost by the middleware (a gap in a best-effort stream)
    inputs_rejected: int = 0  # messages ignored as invalid (the warnings' input kinds)
    clouds_coalesced: int = 0  # updates merged into a later cloud by max_publish_rate
    # queued input messages taken together with another one (one update, one cloud)
    inputs_coalesced: int = 0
    updates: int = 0
    clouds_published: int = 0
    estimates_published: int = 0
    last_update_latency: Optional[float] = None  # s from receipt to published, last update
    warnings: Dict[str, int] = field(default_factory=dict)  # kind -> total count
    active_warnings: Tuple[str, ...] = ()


#: Warning kinds that mean an input message was ignored (counted as rejected inputs).
REJECTED_INPUT_KINDS = frozenset((
    'non_finite_odometry_pose', 'invalid_quaternion', 'non_finite_command', 'control_too_large',
    'odometry_pose_out_of_range', 'malformed_message', 'non_finite_stamp',
    'initialpose_frame', 'initialpose_invalid', 'waiting_for_anchor', 'particles_in_invalid',
    'particles_in_frame', 'particles_in_future', 'particles_in_too_old'))
#: Warning kinds that make the status ERROR while they repeat (the output is wrong or missing).
ERROR_KINDS = frozenset(('non_finite_cloud', 'cloud_not_published'))


def status(snapshot: Snapshot) -> Tuple[int, str, List[Tuple[str, str]]]:
    """
    Return ``(level, message, key-values)`` of ``snapshot`` by the README's rules.

    ERROR: the last configure failed (the node stays unconfigured), or a warning of
    :data:`ERROR_KINDS` is active (clouds re-drawn or not published). WARN: not active (no
    output), active but waiting for the first odometry pose, or any other warning kind active
    (occurred within :data:`QUIET_PERIOD` s). OK otherwise. The message names the reason.
    """
    errors = [kind for kind in snapshot.active_warnings if kind in ERROR_KINDS]
    others = [kind for kind in snapshot.active_warnings if kind not in ERROR_KINDS]
    if snapshot.configure_error and snapshot.state == 'unconfigured':
        level, message = ERROR, f'configure failed: {snapshot.configure_error}'
    elif errors:
        level, message = ERROR, 'repeating: ' + ', '.join(errors + others)
    elif snapshot.state != 'active':
        level, message = WARN, f'{snapshot.state}: nothing published'
    elif not snapshot.anchored:
        level, message = WARN, 'waiting for the first odometry pose'
    elif others:
        level, message = WARN, 'repeating: ' + ', '.join(others)
    else:
        level, message = OK, f'active, {snapshot.update_rate:.1f} updates/s'
    values = [('lifecycle state', snapshot.state)]
    if snapshot.configure_error:
        values.append(('configure error', snapshot.configure_error))
    values += [
        ('model', snapshot.model),
        ('particles', str(snapshot.particles)),
        ('cloud anchored', str(snapshot.anchored).lower()),
        ('update rate (Hz)', f'{snapshot.update_rate:.2f}'),
    ]
    values += [(f'{topic} rate (Hz)', f'{rate:.2f}')
               for topic, rate in sorted(snapshot.input_rates.items())]
    values += [(f'{topic} received', str(count))
               for topic, count in sorted(snapshot.inputs_received.items())]
    for topic, (resolved, publishers) in sorted(snapshot.input_publishers.items()):
        values += [(f'{topic} topic', resolved), (f'{topic} publishers', str(publishers))]
    for topic, (resolved, subscribers) in sorted(snapshot.output_subscribers.items()):
        values += [(f'{topic} topic', resolved), (f'{topic} subscribers', str(subscribers))]
    latency = snapshot.last_update_latency
    values += [
        ('input messages lost', str(snapshot.inputs_lost)),
        ('input messages rejected', str(snapshot.inputs_rejected)),
        ('updates coalesced', str(snapshot.clouds_coalesced)),
        ('input messages coalesced', str(snapshot.inputs_coalesced)),
        ('updates', str(snapshot.updates)),
        ('clouds published', str(snapshot.clouds_published)),
        ('estimates published', str(snapshot.estimates_published)),
        ('last update latency (ms)', 'none' if latency is None else f'{latency * 1e3:.3f}'),
        ('active warnings', ', '.join(snapshot.active_warnings) or 'none'),
    ]
    values += [(f'warning {kind}', str(count))
               for kind, count in sorted(snapshot.warnings.items())]
    return level, message, values
