"""Table clearance of the arm: a cheap check on joint origins until full collision checking.

The arm's links are tubes of about 0.05 m radius, so every joint origin past the shoulder (and
the gripper) must stay that far above the table, plus a margin.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motion.robot import RobotModel
from perception.types import FloatArray

# Joints whose origins must clear the table: the shoulder pitch and everything after it.
_CHECKED_JOINTS = ("joint_3", "joint_4", "joint_5", "joint_6", "joint_7")
_CHECKED_FRAMES = ("gripper_base_link",)
LINK_RADIUS = 0.06  # m, with a margin


def link_points(model: RobotModel, q: FloatArray) -> FloatArray:
    """World positions (m) of the checked joint origins and frames at ``q``."""
    pm, pd = model.pin_model, model.pin_data
    pin.forwardKinematics(pm, pd, model.to_pin(q))
    pin.updateFramePlacements(pm, pd)
    pts = [pd.oMi[pm.getJointId(j)].translation for j in _CHECKED_JOINTS]
    pts += [pd.oMf[pm.getFrameId(f)].translation for f in _CHECKED_FRAMES]
    return np.array(pts)


def min_link_height(model: RobotModel, q: FloatArray) -> float:
    """Lowest checked point of the arm above z = 0 (world), m."""
    return float(link_points(model, q)[:, 2].min())


def clears_table(model: RobotModel, q: FloatArray, table_top: float,
                 radius: float = LINK_RADIUS) -> bool:
    return min_link_height(model, q) >= table_top + radius
