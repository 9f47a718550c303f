"""Geometry of the two-finger parallel gripper, in the tool frame.

Tool frame: origin between the finger tips' pads, z along the approach (out of the flange), x the
closing axis. These numbers are the single source for the grasp sampler's collision model; the
robot description in ``motion/assets`` is written to match them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GripperGeometry:
    stroke: float = 0.085  # max opening between the finger pads, m
    finger_thickness: float = 0.010  # along x, m
    finger_width: float = 0.020  # along y, m
    finger_tip: float = 0.005  # how far the finger extends beyond the tool point along z, m
    finger_length: float = 0.050  # palm face to finger tip along z, m
    palm_width: float = 0.110  # along x, m
    palm_depth: float = 0.040  # along y, m
    tool_offset: float = 0.120  # end_effector_link to tool point along z, m

    @property
    def palm_z(self) -> float:
        """z of the palm face in the tool frame (negative: behind the tool point), m."""
        return self.finger_tip - self.finger_length


GEN3_GRIPPER = GripperGeometry()

