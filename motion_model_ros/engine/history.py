"""
The motions the engine applied, kept to re-apply them to sets that come back late (ROS-free).

A measurement node takes the cloud of an update at time ``t``, weighs and resamples it, and
sends the set back stamped ``t``; meanwhile the engine may have applied more updates. Each
update's motion is kept here (the odometry pair of Table 5.6, or the velocity pieces of Table
5.3 with their durations), so the engine can apply the motions stamped after ``t`` to the
returned set, with fresh noise, and lose none of them.

The set is taken as the cloud of the latest update at or before its stamp (which is the stamp
the node gave that cloud): the motions stamped later are re-applied whole. Motion below the
odometry gates, not yet applied to any cloud, stays pending and is applied by the next update.

Bounded: motions older than :data:`HISTORY_SPAN` seconds before the newest, and beyond
:data:`HISTORY_LENGTH` entries, are dropped; a set stamped before the oldest motion still
known (or before the cloud was last re-drawn, which restarts the history) cannot be brought
up to date and is rejected (:class:`HistoryExceeded`), never applied with motion missing.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Deque, List, Optional, Tuple

import numpy as np

#: Seconds of motion kept before the newest applied motion: a measurement step slower than
#: this cannot be brought up to date.
HISTORY_SPAN = 10.0
#: At most this many motions are kept (odometry updates on every 100 Hz message: 10 s).
HISTORY_LENGTH = 1000

Control = Tuple[float, float]  # (v m/s, omega rad/s)


@dataclass(frozen=True)
class AppliedMotion:
    """
    One update's motion, as the engine applied it to the cloud.

    :param stamp: the update's time (s): the stamp of the cloud it produced.
    :param odometry: odometry model: the ``(2, 3)`` odometry poses ``(x_bar_{t-1}, x_bar_t)``
        (m, m, rad) of Table 5.6; None for the velocity model.
    :param pieces: velocity model: ``((v, omega), dt)`` pieces (m/s, rad/s, s) of Table 5.3
        applied in this order.
    :param diffusion: stationary model: the seconds of diffusion applied.
    :param settling: velocity model: the weight (s) of the noise after a stop applied after
        the pieces (:func:`~.gates.stop_settling`).
    """

    stamp: float
    odometry: Optional[np.ndarray] = None
    pieces: Tuple[Tuple[Control, float], ...] = ()
    diffusion: float = 0.0
    settling: float = 0.0


class HistoryExceeded(ValueError):
    """A stamp before the oldest kept motion: the motion since then is no longer known."""


class MotionHistory:
    """
    The applied motions of the last :data:`HISTORY_SPAN` seconds, oldest first.

    :attr:`start` is the time from which the history is complete: ``-inf`` while no motion
    has been dropped since the cloud was drawn, else the stamp of the newest dropped motion
    or of the latest re-draw (:meth:`restart`).
    """

    def __init__(self, span: float = HISTORY_SPAN, length: int = HISTORY_LENGTH) -> None:
        self.span = float(span)
        self._motions: Deque[AppliedMotion] = deque()
        self._length = int(length)
        self.start = -math.inf

    def __len__(self) -> int:
        """Return the number of motions kept."""
        return len(self._motions)

    @property
    def latest(self) -> Optional[float]:
        """Return the stamp (s) of the newest motion kept, or None."""
        return self._motions[-1].stamp if self._motions else None

    def append(self, motion: AppliedMotion) -> None:
        """Keep ``motion`` (stamped at or after every kept one); drop what is too old."""
        motions = self._motions
        motions.append(motion)
        while len(motions) > self._length or motion.stamp - motions[0].stamp > self.span:
            self.start = motions.popleft().stamp

    def restart(self, stamp: Optional[float]) -> None:
        """Forget every motion: the cloud was re-drawn at ``stamp`` (s; None: unknown)."""
        self._motions.clear()
        self.start = -math.inf if stamp is None else float(stamp)

    def since(self, stamp: float) -> List[AppliedMotion]:
        """
        Return the motions stamped after ``stamp`` (s), oldest first.

        :raises HistoryExceeded: ``stamp`` is before :attr:`start`.
        """
        if stamp < self.start:
            raise HistoryExceeded(
                f'stamped {self.start - stamp:.3f} s before the oldest motion still known '
                f'({len(self._motions)} kept, {self.span:g} s at most, or the cloud was '
                're-drawn since)')
        return [motion for motion in self._motions if motion.stamp > stamp]
