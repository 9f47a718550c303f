"""What a session gives every leaf: one typed object instead of a bag of keyword arguments.

A tree is built and drawn without any of it; `Session` hands it to every leaf through py_trees'
``tree.setup(context=...)`` before the first tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from behaviours.workers import LeafWorkers
from executive.backends import Backends
from executive.config import SessionConfig
from executive.platform import Platform
from motion.collision import CollisionScene
from motion.robot import RobotModel
from motion.speed_zone import SpeedZone

__all__ = ["NAMESPACE", "LeafContext"]

# The blackboard's root for handover keys; each session keeps its keys under its own namespace
# below it (`LeafContext.namespace`), so sessions in one process never see each other's keys.
NAMESPACE = "/handover"


@dataclass(frozen=True)
class LeafContext:
    """The platform, configuration and shared planning state of one session.

    Parameters
    ----------
    platform
        The robot (simulated or the Gen3) the leaves command and read.
    config
        The session's configuration.
    robot
        The arm's kinematic model (IK, FK, limits); None for leaves that plan nothing.
    scene
        The obstacles every planned path is checked against (shared by the leaves).
    zone
        The reduced-speed zone around the person, for every planned move.
    table_top
        Height of the table top in the world frame, m.
    backends
        The detector, grasp proposer and VLM transport the leaves call.
    namespace
        The blackboard namespace the leaves read and write (one per session).
    workers
        The threads the leaves' jobs run on (one set per session, closed when it ends).
    """

    platform: Platform
    config: SessionConfig
    robot: RobotModel | None = None
    scene: CollisionScene | None = None
    zone: SpeedZone | None = None
    table_top: float = 0.0
    backends: Backends = field(default_factory=Backends)
    namespace: str = NAMESPACE
    workers: LeafWorkers = field(default_factory=LeafWorkers)
