"""Typed errors raised by motion. Each message names what was wrong."""


class MotionError(Exception):
    """Base class of every motion failure."""


class IKError(MotionError):
    """Inverse kinematics found no configuration within tolerance."""


class PlanningError(MotionError):
    """A path or trajectory could not be planned (discontinuity, limits, toppra failure)."""


class TrackingError(MotionError):
    """The arm does not follow its trajectory (blocked, stalled or far behind)."""
