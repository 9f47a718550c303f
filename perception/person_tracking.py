"""Tracking the receiving person: their 3-D keypoints smoothed with a One-Euro filter, short
dropouts bridged, and a jump to another person confirmed over several frames (`PersonTracker`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.types import FloatArray, HumanKeypoints
from perception.validation import check_finite, check_float, check_int

# --- tracking ----------------------------------------------------------------------------------


def _smoothing_factor(cutoff: float, dt: float) -> float:
    """Exponential smoothing factor of a first-order low-pass of ``cutoff`` Hz over ``dt`` s."""
    return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * cutoff * dt))


class OneEuroFilter:
    """One-Euro filter (Casiez et al., CHI 2012) of a point: a low-pass whose cutoff rises with
    the filtered speed, so it is smooth at rest and lags little in motion.

    Parameters
    ----------
    min_cutoff : cutoff at rest, Hz.
    beta : cutoff increase per unit speed, Hz per (m/s).
    d_cutoff : cutoff of the speed estimate, Hz.

    The speed is the norm of the filtered velocity vector, so all axes share one cutoff (the
    smoothing does not depend on the frame's orientation).
    """

    def __init__(self, min_cutoff: float, beta: float, d_cutoff: float) -> None:
        self.min_cutoff, self.beta, self.d_cutoff = min_cutoff, beta, d_cutoff
        self._x: FloatArray | None = None
        self._dx: FloatArray | None = None
        self._t = 0.0

    @property
    def value(self) -> FloatArray | None:
        """The last filtered point, or None before the first sample."""
        return None if self._x is None else self._x.copy()

    def reset(self) -> None:
        """Forget the state: the next sample passes unfiltered."""
        self._x = self._dx = None

    def __call__(self, x: FloatArray, t: float) -> FloatArray:
        """Filter sample ``x`` taken at ``t`` s (after the previous one)."""
        x = np.asarray(x, dtype=np.float64)
        if self._x is None or self._dx is None:
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), t
            return x.copy()
        dt = t - self._t
        if dt <= 0.0:
            raise ValueError(f"sample time {t} s is not after the previous {self._t} s")
        a_d = _smoothing_factor(self.d_cutoff, dt)
        self._dx = a_d * (x - self._x) / dt + (1.0 - a_d) * self._dx
        cutoff = self.min_cutoff + self.beta * float(np.linalg.norm(self._dx))
        a = _smoothing_factor(cutoff, dt)
        self._x = a * x + (1.0 - a) * self._x
        self._t = t
        return self._x.copy()


@dataclass(frozen=True)
class PersonTrackerOptions:
    """Settings of :class:`PersonTracker`.

    Attributes
    ----------
    min_cutoff : One-Euro cutoff at rest, Hz. 1 Hz at 30 fps keeps about a tenth of the
        per-frame noise variance of a still arm.
    beta : cutoff increase per m/s of keypoint speed, Hz s/m. 4 lifts the cutoff to 3 Hz at a
        reaching hand's 0.5 m/s (about 3 cm of lag at 30 fps) while depth noise of a few mm
        raises it by well under 1 Hz at rest.
    d_cutoff : cutoff of the speed estimate, Hz.
    lost_timeout : with nothing accepted for longer than this, s, the person is lost (None) and
        the filter restarts on the next detection.
    max_jump : a detection whose right-arm joint moved further than this from the estimate, m,
        is taken for a different person or a mis-detection and ignored (a dropout) ...
    jump_confirm_frames : ... unless that many consecutive detections agree with each other
        (each within ``max_jump`` of the previous), when the filter restarts on the new one.
    """

    min_cutoff: float = 1.0
    beta: float = 4.0
    d_cutoff: float = 1.0
    lost_timeout: float = 0.5
    max_jump: float = 0.25
    jump_confirm_frames: int = 3

    def __post_init__(self) -> None:
        owner = "PersonTrackerOptions"
        check_float(owner, "min_cutoff", self.min_cutoff, 0.0, low_open=True)
        check_float(owner, "beta", self.beta, 0.0)
        check_float(owner, "d_cutoff", self.d_cutoff, 0.0, low_open=True)
        check_float(owner, "lost_timeout", self.lost_timeout, 0.0, low_open=True)
        check_float(owner, "max_jump", self.max_jump, 0.0, low_open=True)
        check_int(owner, "jump_confirm_frames", self.jump_confirm_frames, 1)


_TRACKED = ("shoulder", "elbow", "wrist")
_OPTIONAL = ("left_shoulder", "head")


def max_joint_distance(a: HumanKeypoints, b: HumanKeypoints) -> float:
    return max(float(np.linalg.norm(getattr(a, j) - getattr(b, j))) for j in _TRACKED)


class PersonTracker:
    """Smooths one person's 3-D keypoints over time and bridges short dropouts.

    Call :meth:`update` once per frame with the frame's detection (or None). The estimate keeps
    the stamp of the last accepted detection, so a held estimate shows its age.
    """

    def __init__(self, options: PersonTrackerOptions | None = None) -> None:
        self.options = options if options is not None else PersonTrackerOptions()
        opt = self.options
        names = _TRACKED + _OPTIONAL
        self._filters = {n: OneEuroFilter(opt.min_cutoff, opt.beta, opt.d_cutoff) for n in names}
        self._seen: dict[str, float | None] = dict.fromkeys(names)
        self._last_stamp: float | None = None
        self._estimate: HumanKeypoints | None = None
        self._candidates: list[HumanKeypoints] = []

    @property
    def estimate(self) -> HumanKeypoints | None:
        """The current estimate (None when no person is tracked)."""
        return self._estimate

    def reset(self) -> None:
        """Drop the person: the next detection starts the filters afresh."""
        for f in self._filters.values():
            f.reset()
        self._seen = dict.fromkeys(self._seen)
        self._estimate = None
        self._candidates = []

    def update(self, keypoints: HumanKeypoints | None, stamp: float) -> HumanKeypoints | None:
        """Fold in one frame's detection (None: no person seen) taken at ``stamp`` s.

        Returns
        -------
        The smoothed keypoints (world frame, m); the last estimate through a dropout or a
        rejected jump; None once nothing was accepted for more than ``lost_timeout`` s. A call
        with the same stamp as the previous one changes nothing and returns the estimate.

        Raises
        ------
        ValueError
            When ``stamp`` is earlier than the previous call's.
        """
        stamp = check_finite("stamp", stamp)
        if self._last_stamp is not None:
            if stamp < self._last_stamp:
                raise ValueError(
                    f"stamp {stamp} s is earlier than the previous {self._last_stamp} s"
                )
            if stamp == self._last_stamp:
                return self._estimate  # the same frame again (the tree ticks faster)
        self._last_stamp = stamp
        seen = self._seen["shoulder"]
        if seen is not None and stamp - seen > self.options.lost_timeout:
            self.reset()
        if keypoints is None:
            self._candidates = []  # a jump must persist over consecutive frames
            return self._estimate
        if self._estimate is not None and max_joint_distance(keypoints, self._estimate) > \
                self.options.max_jump:
            if self._candidates and max_joint_distance(keypoints, self._candidates[-1]) > \
                    self.options.max_jump:
                self._candidates = []
            self._candidates.append(keypoints)
            if len(self._candidates) < self.options.jump_confirm_frames:
                return self._estimate
            self.reset()
        self._candidates = []
        return self._accept(keypoints, stamp)

    def _accept(self, kp: HumanKeypoints, stamp: float) -> HumanKeypoints:
        arm = [self._filters[name](getattr(kp, name), stamp) for name in _TRACKED]
        for name in _TRACKED:
            self._seen[name] = stamp
        out: dict[str, FloatArray | None] = {}
        for name in _OPTIONAL:
            value, seen = getattr(kp, name), self._seen[name]
            if seen is not None and stamp - seen > self.options.lost_timeout:
                self._filters[name].reset()
                self._seen[name] = seen = None
            if value is not None:
                out[name] = self._filters[name](value, stamp)
                self._seen[name] = stamp
            else:
                out[name] = self._filters[name].value if seen is not None else None
        self._estimate = HumanKeypoints(
            shoulder=arm[0], elbow=arm[1], wrist=arm[2], stamp=stamp,
            left_shoulder=out["left_shoulder"], head=out["head"],
        )
        return self._estimate
