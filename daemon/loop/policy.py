"""The deadline policy: hold the last force on a miss, abort on too many.

:class:`MissPolicy` (the supervisor's) is fed one outcome per step (or per skipped slot) and
answers with an abort reason once ``abort_consecutive`` misses came in a row, or once the share
of misses over the last ``window`` outcomes exceeds ``abort_ratio`` (checked when the window is
full). The force hold itself is :class:`ForceHold` (the numerical node's): the force its next
step gets.
"""

from __future__ import annotations

from messages.codes import Reason

__all__ = ["ForceHold", "MissPolicy"]


class MissPolicy:
    """Counts deadline misses and decides when the run must abort.

    Parameters
    ----------
    abort_consecutive
        Misses in a row that abort the run (≥ 1).
    abort_ratio
        Largest share of misses in the window (0 < ratio ≤ 1).
    window
        Outcomes in the ratio window (≥ 1).
    """

    __slots__ = (
        "_i",
        "_in_window",
        "_ring",
        "abort_consecutive",
        "abort_ratio",
        "consecutive",
        "max_consecutive",
        "misses",
        "outcomes",
        "tripped",
        "window",
    )

    def __init__(self, abort_consecutive: int, abort_ratio: float, window: int) -> None:
        if abort_consecutive < 1:
            raise ValueError("abort_consecutive must be at least 1")
        if not 0.0 < abort_ratio <= 1.0:
            raise ValueError("abort_ratio must be in (0, 1]")
        if window < 1:
            raise ValueError("window must be at least 1")
        self.abort_consecutive = abort_consecutive
        self.abort_ratio = abort_ratio
        self.window = window
        self._ring = bytearray(window)
        self._i = 0
        self._in_window = 0
        self.consecutive = 0
        self.max_consecutive = 0
        self.misses = 0
        self.outcomes = 0
        self.tripped: tuple[Reason, float] | None = None
        """The first abort reason given and its figure then (misses in a row, or the ratio)."""

    @property
    def window_ratio(self) -> float:
        """Share of misses among the last ``window`` outcomes (or fewer, at the start)."""
        n = min(self.outcomes, self.window)
        return self._in_window / n if n else 0.0

    def record(self, missed: bool) -> Reason | None:
        """Count one outcome; return the abort reason if the policy now says abort, else None."""
        self.outcomes += 1
        old = self._ring[self._i]
        new = 1 if missed else 0
        self._ring[self._i] = new
        self._i = self._i + 1 if self._i + 1 < self.window else 0
        self._in_window += new - old
        if missed:
            self.misses += 1
            self.consecutive += 1
            if self.consecutive > self.max_consecutive:
                self.max_consecutive = self.consecutive
            if self.consecutive >= self.abort_consecutive:
                return self._trip(Reason.DEADLINE_CONSECUTIVE, self.consecutive)
        else:
            self.consecutive = 0
        if self.outcomes >= self.window and self._in_window > self.abort_ratio * self.window:
            return self._trip(Reason.DEADLINE_RATIO, self._in_window / self.window)
        return None

    def _trip(self, reason: Reason, figure: float) -> Reason:
        if self.tripped is None:
            self.tripped = (reason, figure)
        return reason


class ForceHold:
    """The force handed to the next numerical step: the rig's, or the last good one held.

    ``F_ss(−1) = 0`` (DESIGN.md, "Step semantics").
    """

    __slots__ = ("held", "value")

    def __init__(self) -> None:
        self.value = 0.0
        self.held = 0

    def update(self, f_ss: float | None) -> float:
        """Take the force of the step just closed (None: it missed) and return the one to use."""
        if f_ss is None:
            self.held += 1
        else:
            self.value = f_ss
        return self.value
