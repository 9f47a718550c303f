"""Is a person pulling the held object? Evidence from the wrist wrench and the person's pose.

One detector serves both places the executive asks: Release on pull (the arm still at the
handover pose, the reference a still baseline) and Deliver (a person taking hold on the way, the
reference the force a moment ago). A pull counts only when every piece of evidence agrees:

- **magnitude**: the force change from the reference exceeds the threshold, raised by
  ``shift_per_rad`` per radian the arm moved since the reference was taken (a wrist estimate
  shifts with the configuration and the load's inertia);
- **direction**: the change points the way a pull from the person would. A hand pulling the
  object towards their body pulls the gripper towards them, so the change must lie within
  ``acos(min_alignment)`` of the horizontal direction from the handle to the person's shoulder.
  A push from a hand (towards the robot), a surface taking the weight (upwards) or a bias along
  anything else does not count;
- **a hand at the object**: the person's wrist is within ``hand_distance`` of the handle, or
  within ``object_distance`` of the held object's nearest point (a person takes the part they
  see, which need not be where the handover pose put the handle: a grounder's error, a slip);
- **nothing else explains it**: where ``require_still``, the arm is still (its own motion
  changes the estimate), and the held object is clear of the table (a contact pushes back);
- **sustained**: all of the above for ``hold_time`` without a break, so a spike does not count.

Where the evidence is not clear the detector says which part is missing (`PullEvidence.reason`),
so the caller keeps holding and can say why. Frames: forces and points are in the world frame
(N, m); times in s; joint positions in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.types import FloatArray

__all__ = ["PullDetector", "PullDetectorOptions", "PullEvidence", "PullSample",
           "pull_direction", "still_baseline"]


@dataclass(frozen=True)
class PullDetectorOptions:
    """Options of `PullDetector`.

    Parameters
    ----------
    threshold
        Force change from the reference that may be a pull, N.
    hold_time
        The evidence must hold this long without a break, s.
    hand_distance
        The person's wrist within this of the handle, m.
    object_distance
        Or the wrist within this of the held object's nearest point, m (where the sample says
        how far that is).
    min_alignment
        Cosine of the largest angle between the force change and the pull direction (0.5:
        within 60 degrees).
    shift_per_rad
        The threshold grows by this per radian of the largest joint change since the
        reference, N/rad.
    require_still
        The arm must be still (the release); False while it carries the object (Deliver).
    surface_clearance
        The held object's lowest point must be this far above the table top, m.
    """

    threshold: float = 6.0
    hold_time: float = 0.05
    hand_distance: float = 0.15
    object_distance: float = 0.15
    min_alignment: float = 0.5
    shift_per_rad: float = 15.0
    require_still: bool = True
    surface_clearance: float = 0.01

    def __post_init__(self) -> None:
        for name in ("threshold", "hand_distance", "object_distance", "surface_clearance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"PullDetectorOptions.{name} must be finite and > 0, "
                                 f"got {value!r}")
        for name in ("hold_time", "shift_per_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"PullDetectorOptions.{name} must be finite and >= 0, "
                                 f"got {value!r}")
        if not (math.isfinite(self.min_alignment) and -1.0 <= self.min_alignment <= 1.0):
            raise ValueError("PullDetectorOptions.min_alignment must be in [-1, 1], got "
                             f"{self.min_alignment!r}")


@dataclass(frozen=True)
class PullSample:
    """One reading: what the wrist measured and where things are.

    Parameters
    ----------
    t
        Platform time, s.
    force
        Wrist force estimate, world frame, N (3,).
    q
        Arm joint positions, rad.
    handle
        Where the person's part of the object is now, world frame, m (3,).
    wrist
        The person's wrist, world frame, m (3,); None when nobody is seen.
    shoulder
        The person's (pulling arm's) shoulder, world frame, m; None when not seen.
    arm_still
        Every joint slower than the platform's stillness tolerance.
    object_bottom
        Height of the held object's lowest point above the table top, m; None when unknown.
    wrist_to_object
        The wrist's distance to the nearest point of the held object's cloud, m; None when
        unknown (then only the handle counts).
    """

    t: float
    force: FloatArray
    q: FloatArray
    handle: FloatArray
    wrist: FloatArray | None = None
    shoulder: FloatArray | None = None
    arm_still: bool = True
    object_bottom: float | None = None
    wrist_to_object: float | None = None


@dataclass(frozen=True)
class PullEvidence:
    """What one reading says.

    ``pull`` is True once the evidence has held for the hold time; ``candidate`` while it holds
    at all. ``change`` is the force change's size (N), ``along`` its component along the pull
    direction (N), ``alignment`` the cosine between them, ``threshold`` the size it must pass
    (N), ``reason`` why it is not (yet) a pull ("" when it is).
    """

    pull: bool
    candidate: bool
    change: float
    along: float
    alignment: float
    threshold: float
    at_object: bool
    reason: str


def pull_direction(handle: FloatArray, shoulder: FloatArray | None) -> FloatArray:
    """Unit horizontal direction a person's pull takes the object, world frame.

    Towards the person's shoulder from the handle; without a shoulder, away from the robot's
    base (the world origin) through the handle.
    """
    h = np.asarray(handle, float)
    d = (np.asarray(shoulder, float) - h) if shoulder is not None else h.copy()
    d[2] = 0.0
    n = float(np.linalg.norm(d))
    if not math.isfinite(n) or n < 1e-6:
        return np.array([1.0, 0.0, 0.0])
    return d / n


def still_baseline(forces: list[FloatArray] | FloatArray) -> FloatArray:
    """The reference force of a still arm: the median of its readings (one spike of the
    estimate does not move it), world frame, N."""
    arr = np.asarray(forces, float)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise ValueError(f"still_baseline needs (n >= 1, 3) forces, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("still_baseline: the forces hold NaN or infinity")
    return np.median(arr, axis=0)


class PullDetector:
    """Decides, reading by reading, whether the person pulls the held object.

    Parameters
    ----------
    options
        See `PullDetectorOptions`.
    reference_force
        The force the changes are measured from, world frame, N; `set_reference` changes it.
    reference_q
        The arm's joint positions when the reference was taken, rad.
    """

    def __init__(self, options: PullDetectorOptions, reference_force: FloatArray,
                 reference_q: FloatArray) -> None:
        self.options = options
        self._since: float | None = None
        self.peak_change = 0.0  # largest force change seen, N
        self.peak_along = 0.0  # largest component along the pull direction seen, N
        self.set_reference(reference_force, reference_q)

    def set_reference(self, force: FloatArray, q: FloatArray) -> None:
        f = np.asarray(force, float).reshape(-1)
        qv = np.asarray(q, float).reshape(-1)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"the reference force must be 3 finite numbers, got {force!r}")
        if not np.all(np.isfinite(qv)):
            raise ValueError("the reference joint positions hold NaN or infinity")
        self.reference_force, self.reference_q = f, qv

    def reset(self) -> None:
        """Forget a pull in progress (the hold timer)."""
        self._since = None

    def update(self, sample: PullSample) -> PullEvidence:
        """Take one reading; see the module's docstring for what counts."""
        o = self.options
        force = np.asarray(sample.force, float)
        if force.shape != (3,) or not np.all(np.isfinite(force)):
            self._since = None
            return PullEvidence(False, False, 0.0, 0.0, 0.0, o.threshold, False,
                                "the wrist force reading is not 3 finite numbers")
        q = np.asarray(sample.q, float)
        moved = (float(np.abs(q - self.reference_q).max())
                 if q.shape == self.reference_q.shape else math.inf)
        threshold = o.threshold + o.shift_per_rad * moved
        delta = force - self.reference_force
        if not np.all(np.isfinite(delta)):  # a finite reading so far off it overflows
            self._since = None
            return PullEvidence(False, False, math.inf, 0.0, 0.0, threshold, False,
                                "the wrist force reading is out of range")
        change = float(np.linalg.norm(delta))
        u = pull_direction(sample.handle, sample.shoulder)
        along = float(delta @ u)
        alignment = along / change if change > 1e-9 else 0.0
        self.peak_change = max(self.peak_change, change)
        self.peak_along = max(self.peak_along, along)
        at_object = sample.wrist is not None and (
            float(np.linalg.norm(np.asarray(sample.wrist, float)
                                 - np.asarray(sample.handle, float))) < o.hand_distance
            or (sample.wrist_to_object is not None
                and sample.wrist_to_object < o.object_distance))
        reason = ""
        if change <= threshold:
            reason = f"force change {change:.1f} N, not above {threshold:.1f} N"
        elif not at_object:
            reason = (f"force change {change:.1f} N with nobody's hand at the object"
                      if sample.wrist is not None else
                      f"force change {change:.1f} N with nobody seen")
        elif not alignment >= o.min_alignment:  # NaN never counts as aligned
            angle = math.degrees(math.acos(max(-1.0, min(1.0, alignment))))
            what = "a push towards the arm" if along < 0.0 else "not along a pull"
            reason = (f"force change {change:.1f} N points {angle:.0f} deg from the person's "
                      f"pull ({what})")
        elif o.require_still and not sample.arm_still:
            reason = f"force change {change:.1f} N while the arm moves"
        elif sample.object_bottom is not None and sample.object_bottom < o.surface_clearance:
            reason = (f"force change {change:.1f} N while the object is "
                      f"{sample.object_bottom * 100:.1f} cm from the table (a contact)")
        candidate = reason == ""
        if not candidate:
            self._since = None
            return PullEvidence(False, False, change, along, alignment, threshold, at_object,
                                reason)
        self._since = sample.t if self._since is None else self._since
        held = sample.t - self._since
        if held + 1e-9 < o.hold_time:
            return PullEvidence(False, True, change, along, alignment, threshold, at_object,
                                f"pull {change:.1f} N for {held:.2f} s of {o.hold_time:.2f} s")
        return PullEvidence(True, True, change, along, alignment, threshold, at_object, "")
