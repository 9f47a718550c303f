"""Is the moving arm pressing on something? A guard on the wrist force for unloaded moves.

The retreat leaves with open fingers, yet an object can stay caught in them: a hammer's head
hooked behind a finger while the person pulls its handle, or a part that turned in the
person's hand. Backing off then drags the object and the hand holding it, and when the
contact lets go the arm springs after its setpoint. `ContactWatch` says when the force on the
wrist has changed, within a short window, by more than the arm's own motion explains: the
threshold grows by ``shift_per_rad`` per radian of the largest joint change in the window,
because the wrist estimate moves with the configuration (docs/calibration.md). The change over
a window, not a difference from a baseline taken elsewhere: a force already there when the
move starts (an object resting on a finger) is no contact the move made. Forces are in the
world frame (N), joint positions in rad, times in s. A contact is the force moving away from
where it was before the retreat began; the force coming back as a caught object lets go is
none.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from perception.types import FloatArray
from perception.validation import check_float

__all__ = ["Contact", "ContactWatch", "ContactWatchOptions"]


@dataclass(frozen=True)
class ContactWatchOptions:
    """Options of `ContactWatch`.

    Parameters
    ----------
    threshold
        Force change within the window that counts as a contact, N.
    shift_per_rad
        The threshold grows by this per radian of the largest joint change in the window,
        N/rad.
    window
        How far back the reference force is taken, s.
    hold_time
        The change must stay above the threshold this long, s (a one-sample spike does not).
    """

    threshold: float = 30.0
    shift_per_rad: float = 25.0
    window: float = 0.5
    hold_time: float = 0.05

    def __post_init__(self) -> None:
        for name in ("threshold", "window"):
            check_float("ContactWatchOptions", name, getattr(self, name), 0.0, low_open=True)
        for name in ("shift_per_rad", "hold_time"):
            check_float("ContactWatchOptions", name, getattr(self, name), 0.0)


@dataclass(frozen=True)
class Contact:
    """A contact the watch found.

    Attributes
    ----------
    t
        When, s.
    change
        The force change from the window's reference, world frame, N (the push the arm
        feels: moving along it eases the contact, against it presses harder).
    threshold
        The threshold it passed, N.
    """

    t: float
    change: FloatArray
    threshold: float

    @property
    def magnitude(self) -> float:
        return float(np.linalg.norm(self.change))

    @property
    def direction(self) -> FloatArray:
        """Unit vector of the change (world frame)."""
        return self.change / max(self.magnitude, 1e-12)


class ContactWatch:
    """Feeds on the wrist force while the arm moves; `update` returns a `Contact` once the
    force's distance from the free reference has grown by more than the threshold within
    ``options.window``, for ``hold_time``.

    The free reference is the first force the watch is fed (the arm about to move off, with
    whatever rested on it then). Measured as the distance from it, a contact that builds up
    counts and one that lets go (the force coming back) does not, whichever way either
    pushes; `reset` starts a new window for the next move and keeps the reference."""

    def __init__(self, options: ContactWatchOptions | None = None) -> None:
        self.options = options or ContactWatchOptions()
        self._free: FloatArray | None = None
        self._samples: deque[tuple[float, FloatArray, float, FloatArray]] = deque()
        self._above_since: float | None = None

    def reset(self) -> None:
        """A new move: forget the window (not the free reference)."""
        self._samples.clear()
        self._above_since = None

    def update(self, t: float, force: FloatArray, q: FloatArray) -> Contact | None:
        f = np.asarray(force, float).reshape(3)
        q = np.asarray(q, float).ravel()
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(q)) and math.isfinite(t)):
            raise ValueError("ContactWatch.update: the time, force and joints must be finite")
        if self._samples and t < self._samples[-1][0]:
            raise ValueError(f"ContactWatch.update: time went back ({t} after "
                             f"{self._samples[-1][0]})")
        if self._free is None:
            self._free = f.copy()
        away = float(np.linalg.norm(f - self._free))
        self._samples.append((t, f, away, q))
        while len(self._samples) > 1 and t - self._samples[1][0] >= self.options.window:
            self._samples.popleft()
        _, f0, away0, _ = self._samples[0]
        qs = np.stack([s[3] for s in self._samples])
        moved = float(np.max(np.abs(qs - qs[0]))) if len(qs) > 1 else 0.0
        threshold = self.options.threshold + self.options.shift_per_rad * moved
        if away - away0 <= threshold:
            self._above_since = None
            return None
        if self._above_since is None:
            self._above_since = t
        if t - self._above_since < self.options.hold_time:
            return None
        return Contact(t=t, change=f - f0, threshold=threshold)
