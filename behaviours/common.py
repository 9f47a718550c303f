"""What every handover leaf shares: the blackboard keys, platform access, failure reasons and
non-blocking work.

Leaves get the platform, the configuration and the shared planning state as one
`behaviours.context.LeafContext` in ``setup(context=...)``, so a tree can be built and drawn
without a robot. An exception inside a leaf never escapes: it becomes FAILURE
with its message as the reason on the blackboard.
"""

from __future__ import annotations

import concurrent.futures as cf
import traceback
from collections.abc import Callable, Coroutine
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Access, Status

from behaviours.context import LeafContext
from behaviours.records import LeafError
from behaviours.workers import LeafWorkers
from executive.backends import Backends
from executive.config import SessionConfig
from executive.platform import Platform, PlatformError
from motion.collision import CollisionScene
from motion.exceptions import MotionError
from motion.grasp_plan import GraspPlan
from motion.robot import RobotModel
from motion.speed_zone import SpeedZone
from perception.exceptions import PerceptionError
from perception.pointcloud import filled_object_cloud
from perception.types import FloatArray, ObjectObservation
from perception.vlm_client import VLMError

# Blackboard keys (under the session's namespace, below NAMESPACE) and what each holds.
KEYS: dict[str, str] = {
    "object_name": "str: the requested object's class name",
    "frame": "RGBDFrame: the frame perceive used",
    "observation": "ObjectObservation: mask, box and world-frame cloud of the object",
    "prompt": "VisualPrompt: the numbered grid image shown to the grounder",
    "regions": "Regions: cells, masks and world-frame clouds of both regions",
    "grounding_attempts": "tuple[GroundingAttempt, ...]: every grounder asked, in order, with "
                          "why it failed",
    "grasp_candidates": "list[Grasp]: the candidates ranked (the ranking's indices refer to it)",
    "ranking": "GraspRanking: robot-region grasps, best first",
    "grasp_source": "GraspSource: the grasp back end asked for, the one used, why, and its wall s",
    "grasp_cursor": "int: next index into the ranking for plan-grasp",
    "grasp_plan": "GraspPlan: the chosen grasp and its three trajectories",
    "grasp_attempts": "tuple[GraspAttempt, ...]: every grasp tried, with why it failed",
    "missed_grasps": "tuple[MissedGrasp, ...]: grasps that closed on nothing or whose approach "
                     "was blocked, skipped (with their near twins) by every later look",
    "person": "HumanKeypoints: the latest tracked person",
    "target": "HandoverTarget: the handover pose (moved with the hand during deliver)",
    "carry": "JointTrajectory: the delivery's latest plan (the carry, then each re-target)",
    "carry_drops": "tuple[CarryDrop, ...]: carries the object slipped out of the fingers in, "
                   "no person holding it (each lets one more fetch start)",
    "refused_targets": "tuple[RefusedTarget, ...]: handover poses no collision-free carry "
                       "reached (the next pose search keeps clear of them)",
    "delivery": "Delivery: re-targets, goals skipped and why, largest shift, a hold on the way",
    "release": "Release: baseline, peak pull, when the gripper opened or why it did not",
    "retreat": "RetreatOutcome: whether the arm got home, or why it stayed where it was",
    "failure": "str: the reason of the last failing step",
    "leaf_errors": "tuple[LeafError, ...]: exceptions of unexpected types leaves caught (bugs "
                   "survived)",
}

# What a leaf may meet in normal operation; any other exception it catches is a bug.
EXPECTED_ERRORS: tuple[type[BaseException], ...] = (
    PerceptionError, MotionError, PlatformError, VLMError)

def held_points_tool(observation: ObjectObservation, plan: GraspPlan) -> FloatArray:
    """The object's cloud in the tool frame of the grasp that holds it, m, with the unseen
    underside filled in: each point is also dropped onto the surface it rested on."""
    T_grasp_world = np.linalg.inv(plan.T_world_grasp)
    return filled_object_cloud(observation) @ T_grasp_world[:3, :3].T + T_grasp_world[:3, 3]


class HandoverLeaf(py_trees.behaviour.Behaviour):
    """Base leaf: blackboard client, platform handle and exception-safe update."""

    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._bb: py_trees.blackboard.Client | None = None
        self._platform: Platform | None = None
        self._config: SessionConfig | None = None
        self._context: LeafContext | None = None
        self._scene: CollisionScene | None = None
        self._zone: SpeedZone | None = None
        self._backends = Backends()

    def setup(self, **kwargs: Any) -> None:
        # py_trees hands every node the same keyword arguments: ours is one typed object
        context = kwargs.get("context")
        if not isinstance(context, LeafContext):
            raise TypeError(f"{self.name}: setup needs context=LeafContext(...), got "
                            f"{type(context).__name__}")
        self._context = context
        self._attach_blackboard(context.namespace)
        self._platform = context.platform
        self._config = context.config
        self._scene = context.scene
        self._zone = context.zone
        self._backends = context.backends

    def _attach_blackboard(self, namespace: str) -> None:
        # the client is made at setup, under the session's namespace, never at construction:
        # a tree drawn or checked without a session leaves nothing on the blackboard
        self.detach_blackboard()
        self._bb = self.attach_blackboard_client(name=self.name, namespace=namespace)
        writes = {*self.writes, "failure", "leaf_errors"}
        # write access reads too; a key held both ways would trip py_trees' unregister
        for key in self.reads:
            if key not in writes:
                self._bb.register_key(key=key, access=Access.READ)
        for key in sorted(writes):
            self._bb.register_key(key=key, access=Access.WRITE)

    def detach_blackboard(self) -> None:
        """Unregister this leaf's blackboard client (its keys' values stay, for the session
        to read and then remove)."""
        if self._bb is None:
            return
        self._bb.unregister(clear=False)
        self.blackboards.remove(self._bb)
        self._bb = None

    @property
    def bb(self) -> py_trees.blackboard.Client:
        """This leaf's blackboard client, under the session's namespace."""
        if self._bb is None:
            raise RuntimeError(f"{self.name} was ticked before setup()")
        return self._bb

    @property
    def workers(self) -> LeafWorkers:
        """The session's job threads."""
        if self._context is None:
            raise RuntimeError(f"{self.name} was ticked before setup()")
        return self._context.workers

    @property
    def robot(self) -> RobotModel:
        """The arm's kinematic model."""
        if self._context is None or self._context.robot is None:
            raise RuntimeError(f"{self.name}: setup needs a context with a robot")
        return self._context.robot

    @property
    def table_top(self) -> float:
        """Height of the table top, world frame, m."""
        return 0.0 if self._context is None else self._context.table_top

    @property
    def platform(self) -> Platform:
        if self._platform is None:
            raise RuntimeError(f"{self.name} was ticked before setup()")
        return self._platform

    @property
    def config(self) -> SessionConfig:
        if self._config is None:
            raise RuntimeError(f"{self.name} was ticked before setup()")
        return self._config

    @property
    def backends(self) -> Backends:
        """The detector, grasp proposer and VLM transport this leaf calls."""
        return self._backends

    @property
    def scene(self) -> CollisionScene:
        """The obstacles every planned path is checked against (shared by the leaves)."""
        if self._scene is None:
            raise RuntimeError(f"{self.name}: setup needs scene= to plan motion")
        return self._scene

    @property
    def zone(self) -> SpeedZone:
        """The reduced-speed zone around the person, for every planned move."""
        if self._zone is None:
            raise RuntimeError(f"{self.name}: setup needs zone= to plan motion")
        return self._zone

    def fail(self, reason: str) -> Status:
        self.feedback_message = reason
        if self._bb is not None:  # a leaf ticked without setup still fails with its reason
            self._bb.failure = f"{self.name}: {reason}"
        self.logger.debug(f"{self.name} failed: {reason}")
        return Status.FAILURE

    def recorded(self, key: str) -> tuple[Any, ...]:
        """The records kept under the blackboard ``key`` so far; empty before the first."""
        return tuple(getattr(self.bb, key)) if self.bb.exists(key) else ()

    def add_record(self, key: str, record: Any) -> None:
        """Keep ``record`` after the others under ``key``, as a new tuple (a reader keeps the
        one it has)."""
        setattr(self.bb, key, (*self.recorded(key), record))

    def note_exception(self, exc: BaseException) -> None:
        """Keep a caught exception of an unexpected type (not in EXPECTED_ERRORS) on the
        blackboard (``leaf_errors``): it is a bug the tree survived, and fault campaigns
        report it."""
        if isinstance(exc, EXPECTED_ERRORS) or self._bb is None:
            return
        self.add_record("leaf_errors", LeafError(
            self.name, type(exc).__name__, str(exc)[:300],
            "".join(traceback.format_exception(exc)[-4:])[-1500:]))

    def update(self) -> Status:
        try:
            return self.step()
        except Exception as exc:  # a leaf never lets an exception out
            self.note_exception(exc)
            return self.fail(f"{type(exc).__name__}: {exc}")

    def step(self) -> Status:
        raise NotImplementedError


class AsyncLeaf(HandoverLeaf):
    """A leaf whose work runs off the tick thread: started on its first tick (which always
    returns RUNNING, however fast the job), polled on the next ones, cancelled in terminate()
    when a timeout or an abort halts it (the result of a halted job is discarded).

    ``job()`` returns either a plain callable (run on a worker thread) or a coroutine (run on
    the I/O event loop, where cancelling really stops it).
    """

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._future: cf.Future[Any] | None = None

    def job(self) -> Callable[[], Any] | Coroutine[Any, Any, Any]:
        """Return the work to run; it reads inputs now (on the tick thread)."""
        raise NotImplementedError

    def done(self, result: Any) -> Status:
        """Consume the job's result on the tick thread."""
        raise NotImplementedError

    def failed(self, exc: BaseException) -> Status:
        """The job raised ``exc``; runs on the tick thread."""
        return self.fail(f"{type(exc).__name__}: {exc}")

    def halted(self) -> None:
        """The job was cancelled before it finished; runs on the tick thread."""

    def initialise(self) -> None:
        self._future = None

    def step(self) -> Status:
        if self._future is None:
            self._future = self.workers.submit(self.job())
            self.feedback_message = "working"
            # never read the result on the tick that started the job: a fast job (a stand-in
            # VLM, a small plan) would otherwise end on this tick or the next depending on
            # which thread ran first, and the same seed would give two episodes
            return Status.RUNNING
        if not self._future.done():
            return Status.RUNNING
        future, self._future = self._future, None
        if future.cancelled():  # CancelledError is no Exception: keep it out of the tick
            return self.fail("the job was cancelled")
        exc = future.exception()
        if exc is not None:
            self.note_exception(exc)
            return self.failed(exc)
        return self.done(future.result())

    def terminate(self, new_status: Status) -> None:
        if self._future is not None:
            self._future.cancel()
            self.workers.forget(self._future)
            self._future = None
            self.halted()
