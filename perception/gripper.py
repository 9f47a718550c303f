"""Geometry of the two-finger parallel gripper, in the tool frame.

Tool frame: origin between the finger tips' pads, z along the approach (out of the flange), x the
closing axis. These numbers are the single source for the grasp sampler's collision model; the
robot description in ``motion/assets`` is written to match them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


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


def lowest_finger_z(T_world_tool: NDArray[np.float64], opening: float,
                    geometry: GripperGeometry = GEN3_GRIPPER) -> float:
    """World z of the lowest corner of the two finger boxes, m.

    Parameters
    ----------
    T_world_tool
        The tool pose (world frame), (4, 4).
    opening
        Distance between the finger pads, m.
    geometry
        The gripper.
    """
    g = geometry
    xs = 0.5 * opening + np.array([0.0, g.finger_thickness])
    corners = np.array([[sx * x, sy * 0.5 * g.finger_width, z]
                        for sx in (-1.0, 1.0) for x in xs for sy in (-1.0, 1.0)
                        for z in (g.palm_z, g.finger_tip)])
    T = np.asarray(T_world_tool, dtype=float)
    return float(np.min(corners @ T[2, :3] + T[2, 3]))


def preshape_opening(T_world_tool: NDArray[np.float64], width: float, support_z: float,
                     clearance: float, table_clearance: float,
                     geometry: GripperGeometry = GEN3_GRIPPER) -> float | None:
    """How far to open the fingers before approaching a grasp: None (fully) unless the fully
    open fingers would reach below ``support_z + table_clearance`` at the grasp pose, as they
    do on a grasp whose closing axis leans towards a thin part lying on the table; then
    ``width + 2 clearance``, the opening the grasp sampler checked the grasp at, m.

    Parameters
    ----------
    T_world_tool
        The grasp's tool pose (world frame), (4, 4).
    width
        The object's extent between the fingers, m.
    support_z
        World z of the table top, m.
    clearance
        Free space per side between the object and each open finger, m.
    table_clearance
        Lowest allowed height of a finger above the table, m.
    geometry
        The gripper.
    """
    floor = support_z + table_clearance
    if lowest_finger_z(T_world_tool, geometry.stroke, geometry) >= floor:
        return None
    return float(min(geometry.stroke, width + 2.0 * clearance))
