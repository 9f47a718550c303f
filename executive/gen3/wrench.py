"""The arm's tool wrench estimate, returned raw in world axes.

``BaseCyclic`` feedback ``base.tool_external_wrench_force_*`` [N] and ``_torque_*``
[N m], estimated by the arm from joint torques: it drifts by 10-20 N with time and
configuration and is only meaningful while the arm is still. It is returned raw, never
zeroed here: callers take a baseline once the arm is still and use the change from it
(`behaviours.release_on_pull`). Kortex does not document its axes; ``wrench_frame``
("base", the default, or "tool") says which, and tool axes are rotated to world axes with
the model's ``tool_frame``.
"""

from __future__ import annotations

import threading

from executive.gen3.conversion import tool_wrench_to_world
from executive.gen3.feedback import Measured
from executive.platform import Wrench
from motion.robot import RobotModel


def measured_wrench(m: Measured, wrench_frame: str, kin: RobotModel,
                    kin_lock: threading.Lock) -> Wrench:
    """The wrench of reading ``m`` in world axes, stamped with the reading.

    Parameters
    ----------
    m
        The feedback reading.
    wrench_frame
        The axes the arm reports it in: "base" (world) or "tool".
    kin, kin_lock
        The kinematics workspace that rotates tool axes, and the lock it is used under.
    """
    force, torque = m.force.copy(), m.torque.copy()
    if wrench_frame == "tool":
        with kin_lock:
            force, torque = tool_wrench_to_world(force, torque, m.q, kin)
    return Wrench(force=force, torque=torque, stamp=m.t)


def wrench_settled(m: Measured, still_since: float | None, settle_time: float) -> bool:
    """True once the arm, still since ``still_since`` (None: moving), has been still for
    ``settle_time`` [s] at reading ``m``."""
    return still_since is not None and m.t - still_since >= settle_time


__all__ = ["measured_wrench", "wrench_settled"]
