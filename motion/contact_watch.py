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

A drag that builds slowly never passes the windowed test: the hammer at seed 0, with its
head hooked behind a finger, raised the wrist force from 22 N to 105 N over 1.8 s, under 30 N
in any half second, and the arm sprang at 4 m/s when it came free. So a move's force is also
judged from where it was when that move began (``build_up``), and the allowance for the
arm's motion counts the commanded joints, not the measured ones: an arm dragged by what it
caught must not raise its own threshold.

A position-controlled arm held back by what it pressed on lags its setpoint, whatever the
wrist reads: the frying pan at seed 7, hooked on a finger while the person took it home,
held joint 6 0.75 rad behind its setpoint with the wrist force under the build-up, and the
arm sprang at 4 m/s when the pan came free. A lag of more than ``max_lag`` (the simulated
arm tracks within 0.002 rad, 0.015 rad with a held load) is a contact too.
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
    build_up
        How much further the force may get from the free reference than it was when the
        move began, however slowly, N; it grows by ``shift_per_rad`` per radian the joints
        are from where they were then.
    max_lag
        The largest joint tracking error (measured behind commanded) that is no contact,
        rad.
    """

    threshold: float = 30.0
    shift_per_rad: float = 25.0
    window: float = 0.5
    hold_time: float = 0.05
    build_up: float = 40.0
    max_lag: float = 0.05

    def __post_init__(self) -> None:
        for name in ("threshold", "window", "build_up", "max_lag"):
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
        The threshold it passed, N (the force threshold of the move when it was the lag).
    lag
        The joint tracking error when it was the arm lagging its setpoint that tripped the
        watch, rad; 0 for a force contact.
    """

    t: float
    change: FloatArray
    threshold: float
    lag: float = 0.0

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
    pushes; `reset` starts a new window for the next move and keeps the reference.

    Each move also has its own start, the first force and joints fed after `reset`: a force
    whose distance from the free reference grows by more than ``build_up`` (plus the
    motion's allowance) from the move's start is a contact however slowly it got there. A
    move that starts pressed on something (the move off a contact) is judged from that
    press, so easing it is no new contact."""

    def __init__(self, options: ContactWatchOptions | None = None) -> None:
        self.options = options or ContactWatchOptions()
        self._free: FloatArray | None = None
        # the move's first force, its distance from the free reference and its joints
        self._start: tuple[FloatArray, float, FloatArray] | None = None
        self._samples: deque[tuple[float, FloatArray, float, FloatArray]] = deque()
        self._above_since: float | None = None

    def reset(self) -> None:
        """A new move: forget the window and the move's start (not the free reference)."""
        self._samples.clear()
        self._start = None
        self._above_since = None

    def update(self, t: float, force: FloatArray, q: FloatArray,
               lag: float = 0.0) -> Contact | None:
        """Feed one reading: the wrist force (world frame, N), the commanded joint
        positions (rad; the setpoint, so a push that moves the arm does not widen the
        threshold) and the largest joint tracking error ``lag`` (rad) at time ``t`` (s).
        Returns the contact once one has held for ``hold_time``, else None."""
        f = np.asarray(force, float).reshape(3)
        q = np.asarray(q, float).ravel()
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(q)) and math.isfinite(t)
                and math.isfinite(lag)):
            raise ValueError("ContactWatch.update: the time, force, joints and lag must be "
                             "finite")
        if self._samples and t < self._samples[-1][0]:
            raise ValueError(f"ContactWatch.update: time went back ({t} after "
                             f"{self._samples[-1][0]})")
        if self._free is None:
            self._free = f.copy()
        away = float(np.linalg.norm(f - self._free))
        if self._start is None:
            self._start = (f.copy(), away, q.copy())
        self._samples.append((t, f, away, q))
        while len(self._samples) > 1 and t - self._samples[1][0] >= self.options.window:
            self._samples.popleft()
        _, f0, away0, _ = self._samples[0]
        qs = np.stack([s[3] for s in self._samples])
        moved = float(np.max(np.abs(qs - qs[0]))) if len(qs) > 1 else 0.0
        threshold = self.options.threshold + self.options.shift_per_rad * moved
        f_start, away_start, q_start = self._start
        built_threshold = (self.options.build_up
                           + self.options.shift_per_rad * float(np.max(np.abs(q - q_start))))
        quick = away - away0 > threshold
        # away from the free reference, as the window's test: a contact letting go is none
        built = away - away_start > built_threshold
        lagging = abs(lag) > self.options.max_lag
        if not (quick or built or lagging):
            self._above_since = None
            return None
        if self._above_since is None:
            self._above_since = t
        if t - self._above_since < self.options.hold_time:
            return None
        if quick:
            return Contact(t=t, change=f - f0, threshold=threshold)
        return Contact(t=t, change=f - f_start, threshold=built_threshold,
                       lag=0.0 if built else abs(lag))
