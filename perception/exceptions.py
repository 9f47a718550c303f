"""Typed errors raised by perception. Each message names what was wrong."""


class PerceptionError(Exception):
    """Base class of every perception failure."""


class ObjectNotFoundError(PerceptionError):
    """The detector found no pixels (or no valid depth) for the requested object."""


class DetectorUnavailableError(PerceptionError):
    """A learned detector or segmenter cannot be built: its libraries or its weights are missing,
    or the weights are of an unsupported kind."""


class GraspBackendUnavailableError(PerceptionError):
    """A learned grasp back end cannot be built: its libraries or its weights are missing."""


class GroundingError(PerceptionError):
    """A grounder could not name usable regions."""


class EmptyRegionError(GroundingError):
    """The named cells do not intersect the object mask (or hold no valid depth)."""


class NoGraspError(PerceptionError):
    """No grasp candidate survived sampling or selection."""


class NoFeasibleHandoverError(PerceptionError):
    """No posture of the person's arm gives a hand point the robot can serve."""
