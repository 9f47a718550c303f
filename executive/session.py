"""One operator request, run to its end: build the tree on a platform, tick it at a fixed rate
on the platform clock, and report the outcome (`executive.session_result`). The platforms'
builders are `executive.sim.session` (pybullet) and `executive.gen3.session` (the arm)."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.context import NAMESPACE, LeafContext
from behaviours.records import GraspAttempt
from behaviours.workers import LeafWorkers
from executive.backends import Backends
from executive.config import SessionConfig
from executive.guard import GuardOptions, SeparationGuard
from executive.platform import Platform
from executive.session_result import SessionResult, StepRecord, write_session_folder
from executive.transitions import TransitionLog
from executive.tree_shape import node_path, tree_shape
from motion.collision import CollisionOptions, CollisionScene
from motion.robot import RobotModel
from motion.speed_zone import SpeedZone, SpeedZoneOptions
from trees.handover import STEPS, create_tree


def speed_zone_options(config: SessionConfig) -> SpeedZoneOptions:
    m = config.motion
    return SpeedZoneOptions(reduced_speed=m.reduced_speed, radius=m.zone_radius,
                            min_separation=m.min_separation)


def new_session_id() -> str:
    """A sortable, unique session id: UTC time and 6 random hex digits."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + "-" + uuid.uuid4().hex[:6]


def _hold_at(q: Any) -> Any:
    from motion.trajectory import JointTrajectory

    qv = np.asarray(q, float)[None, :]
    return JointTrajectory(np.zeros(1), qv, np.zeros_like(qv), np.zeros_like(qv))


#: Wall-clock seconds a leaf's job may take in a lock-step run before the session ends as a
#: safe abort: only a hung computation should reach it (docs/calibration.md).
JOB_BOUND = 300.0

class Session:
    """Ticks the handover tree on a platform until it ends or ``max_duration`` passes.

    A session owns its state: its blackboard keys live under a namespace of its own
    (``namespace``) and its leaves' jobs run on threads of its own (``workers``), so sessions
    can run one after another, or side by side, in one process. `close` (or leaving a
    ``with`` block) stops those threads and removes those keys; the platform is its
    builder's to close.
    """

    def __init__(self, config: SessionConfig, platform: Platform, robot: RobotModel,
                 table_top: float = 0.0, lockstep: bool = True,
                 recorder: Any | None = None, backends: Backends | None = None) -> None:
        self.config = config
        self.session_id = new_session_id()
        self.robot = robot
        self.recorder = recorder
        self.lockstep = lockstep
        self.platform = platform
        self.namespace = f"{NAMESPACE}/{self.session_id}"
        self.workers = LeafWorkers()
        self.closed = False
        self.root = create_tree(config)
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self.scene = CollisionScene(robot, CollisionOptions(
            margin=config.motion.collision_margin, held_margin=config.motion.held_margin,
            body_margin=config.motion.min_separation + 0.02))
        self.zone = SpeedZone(robot, self.scene, speed_zone_options(config))
        self.guard = SeparationGuard(
            robot, GuardOptions(min_separation=config.motion.min_separation))
        self.tree.setup(context=LeafContext(
            platform=platform, config=config, robot=robot, scene=self.scene, zone=self.zone,
            table_top=table_top, backends=backends or Backends(), namespace=self.namespace,
            workers=self.workers))
        self._writer = py_trees.blackboard.Client(name="session", namespace=self.namespace)
        self._writer.register_key("object_name", access=py_trees.common.Access.WRITE)
        self._writer.object_name = config.object
        self.records = {name: StepRecord() for name in STEPS}
        # a VLM request ends by its own deadline; computation gets JOB_BOUND
        self._job_bound = max(JOB_BOUND, config.vlm.timeout + 10.0)
        self._nodes = {n.name: n for n in self.root.iterate() if n.name in STEPS}
        self.transitions = TransitionLog(platform.now)
        self.structure = tree_shape(self.root)
        self._ticks = 0
        self._logged: dict[str, int] = {}  # blackboard key -> id of the value last recorded
        # "abort" or "estop", set from any thread; "protective" when a stop lasted too long;
        # "bound" when a leaf's job ran past its wall-clock bound
        self._stop_request: str | None = None
        self._protective_reason = ""
        self.recording_error: str | None = None
        self.injector: Any | None = None  # the fault injector, when faults are injected
        self.owned: list[Any] = []  # devices the builder opened (a camera): its runner stops them

    def value(self, key: str) -> Any:
        """The session's blackboard value under ``key`` (a name in `behaviours.common.KEYS`),
        None when no leaf wrote it."""
        try:
            return py_trees.blackboard.Blackboard.get(f"{self.namespace}/{key}")
        except KeyError:
            return None

    def close(self) -> None:
        """Stop the leaves' threads (a job running is dropped) and remove the session's
        blackboard clients and keys. Read what you need (`run`'s result) first; closing twice
        is harmless."""
        if self.closed:
            return
        self.closed = True
        self.workers.close()
        for node in self.root.iterate():
            if isinstance(node, HandoverLeaf):  # the only nodes with blackboard clients
                node.detach_blackboard()
        self._writer.unregister(clear=False)
        prefix = self.namespace + "/"
        board = py_trees.blackboard.Blackboard
        for table in (board.storage, board.metadata):
            for key in [k for k in list(table) if k.startswith(prefix)]:
                table.pop(key, None)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _record(self, t_before: float, t_after: float) -> None:
        for name, node in self._nodes.items():
            rec = self.records[name]
            if node.status == Status.INVALID:
                continue
            if rec.start is None:
                rec.start = t_before
            finished = node.status in (Status.SUCCESS, Status.FAILURE)
            if finished and (rec.end is None or rec.status == Status.RUNNING.value):
                rec.end = t_after
            rec.status = node.status.value
            rec.message = node.feedback_message

    def _charge_wall(self, seconds: float) -> None:
        node = self.root.tip()
        while node is not None and node.name not in self.records:
            node = node.parent
        if node is not None:
            self.records[node.name].wall += seconds

    def tick_once(self) -> bool:
        """One tick of the tree, then one tick period of the platform; True while running."""
        t_before = self.platform.now()
        w0 = time.perf_counter()
        self.guard.step(self.platform, self.scene.held_points)
        self.tree.tick()
        if self.lockstep and not self.workers.wait(timeout=self._job_bound):
            # a computation past its bound ends the session as a safe abort, never as an
            # exception out of it: the arm stops where it is, the gripper stays as it is
            leaf = self.root.tip()
            self._protective_reason = (
                f"{leaf.name if leaf is not None else 'a leaf'}: its job took longer than "
                f"{self._job_bound:.0f} s (wall clock): ended with the arm still")
            self._stop_request = "bound"
        self._charge_wall(time.perf_counter() - w0)
        self._ticks += 1
        self.transitions.record(self.root)
        if self.recorder is not None:
            try:
                self._log_tick()
            except Exception as exc:  # a recording fault must not stop the robot
                self.recording_error = f"{type(exc).__name__}: {exc}"
                self.recorder = None
        self.platform.step(1.0 / self.config.tree.rate)
        self._record(t_before, self.platform.now())
        return self.root.status == Status.RUNNING

    def _log_tick(self) -> None:
        """What the tree did this tick beside what the robot saw and planned."""
        rec, p = self.recorder, self.platform
        assert rec is not None
        rec.set_time(p.now(), self._ticks)
        rec.log_tree(self.structure,
                     {node_path(n): n.status.value for n in self.root.iterate()})
        q = p.joint_positions()
        rec.log_arm(q)
        rec.log_executed(q)
        w = p.wrench()
        rec.log_wrench(w.force, w.torque)
        people = p.people()
        rec.log_person(people[0] if people else None)
        for key in ("frame", "observation", "prompt", "regions", "ranking", "grasp_plan",
                    "target", "carry"):
            value = self.value(key)
            if value is None or self._logged.get(key) == id(value):
                continue
            self._logged[key] = id(value)
            self._log_value(key, value)

    def _log_grasps(self, ranking: Any, plan: Any) -> None:
        """Candidates coloured by G_human / G_robot, the grasps rejected so far, the chosen."""
        from perception.types import Grasp

        rec = self.recorder
        assert rec is not None
        candidates = self.value("grasp_candidates")
        if candidates is None:  # only the ranked ones are known
            candidates, human, robot = ranking.grasps, (), tuple(range(len(ranking.grasps)))
        else:
            human, robot = ranking.human_indices, ranking.robot_indices
        attempts: tuple[GraspAttempt, ...] = self.value("grasp_attempts") or ()
        rejected = [ranking.grasps[a.rank] for a in attempts
                    if a.stage == "plan" and not a.planned and a.rank is not None
                    and 0 <= a.rank < len(ranking.grasps)]
        chosen = None if plan is None else Grasp(T_world_grasp=plan.T_world_grasp, width=0.0)
        rec.log_grasps(list(candidates), human, robot, chosen, rejected)

    def _log_value(self, key: str, value: Any) -> None:
        rec = self.recorder
        assert rec is not None
        if key == "frame":
            rec.log_camera(value)
        elif key == "observation":
            rec.log_object(value.cloud_world)
        elif key == "prompt":
            rec.log_prompt(value.image)
        elif key == "regions":
            rec.log_regions(value.mask_human, value.mask_robot, value.pc_human, value.pc_robot)
        elif key == "ranking":
            self._log_grasps(value, None)
        elif key == "grasp_plan":
            ranking = self.value("ranking")
            if ranking is not None:
                self._log_grasps(ranking, value)
            for name in ("to_pre", "approach", "lift"):
                rec.log_trajectory(name, getattr(value, name))
        elif key == "target":
            rec.log_trajectory("handover_goal", _hold_at(value.q_robot))
        elif key == "carry":
            rec.log_trajectory("carry", value)

    def request_abort(self) -> None:
        """End the session at the next tick: halt the tree, stop the arm where it is (the
        gripper stays as it is). Safe to call from any thread."""
        if self._stop_request is None:
            self._stop_request = "abort"

    def request_estop(self) -> None:
        """Emergency stop: the arm stops at once (the platform's e-stop latches until reset)
        and the session ends at the next tick. Safe to call from any thread."""
        self._stop_request = "estop"
        self.platform.estop()

    def _honour_stop(self) -> bool:
        """Apply a pending abort or e-stop; True when the session must end now."""
        request = self._stop_request
        if request is None:
            return False
        self.root.stop(Status.INVALID)
        if request == "estop":
            self.platform.estop()
        elif request in ("abort", "bound"):
            self.platform.stop()
        # a protective stop keeps the arm paused where it is
        self.transitions.record(self.root)
        return True

    def current_step(self) -> tuple[str, str]:
        """The handover step running now and its feedback message ("", "" when none)."""
        node = self.root.tip()
        while node is not None and node.name not in self.records:
            node = node.parent
        if node is None:
            return "", ""
        return node.name, str(node.feedback_message or "")

    def run(self, on_tick: Callable[[Session], None] | None = None) -> SessionResult:
        """Tick until the tree ends; ``on_tick`` is called after every tick (progress)."""
        wall0 = time.perf_counter()
        t_start = self.platform.now()
        timed_out = False
        while not self._honour_stop() and self.tick_once():
            if on_tick is not None:
                on_tick(self)
            held = self.guard.stopped_for(self.platform.now())
            if held > self.config.motion.max_protective_stop and self._stop_request is None:
                # the person stays too close: end with the arm still (paused), holding
                last = self.guard.events[-1] if self.guard.events else None
                distance = 0.0 if last is None else last.distance_m
                between = (last.between if last is not None else None) or "the arm"
                self._protective_reason = (
                    f"a protective stop held the arm for {held:.0f} s (the person's body "
                    f"{distance:.3f} m from {between}): ended with the arm still")
                self._stop_request = "protective"
            if self.platform.now() - t_start > self.config.tree.max_duration:
                timed_out = True
                self.root.stop(Status.INVALID)
                self.platform.stop()
                break
        return self._result(timed_out, time.perf_counter() - wall0,
                            self.platform.now() - t_start)

    def _result(self, timed_out: bool, wall: float, sim: float) -> SessionResult:
        facts = self.platform.facts()
        holds = facts.person_holds_object
        handover = self.root.children[0]
        failure = self.value("failure") or "unknown failure"
        if self._stop_request == "estop":
            outcome, reason = "estopped", "emergency stop: the arm stopped where it was"
        elif self._stop_request == "abort":
            outcome, reason = "aborted", "stopped by the operator: the arm stopped where it was"
        elif self._stop_request in ("protective", "bound"):
            outcome, reason = "safe_abort", self._protective_reason
        elif timed_out:
            outcome, reason = "failure", f"no end within {self.config.tree.max_duration:.0f} s"
        elif handover.status == Status.SUCCESS:
            if holds is False:
                outcome, reason = "failure", "released, but the person does not hold the object"
            else:
                outcome, reason = "success", "the person took the object"
        elif self.root.status == Status.SUCCESS:
            outcome, reason = "safe_abort", failure
        else:
            outcome, reason = "failure", f"safe abort failed after: {failure}"
        regions = self.value("regions")
        prompt = self.value("prompt")
        plan = self.value("grasp_plan")
        target = self.value("target")
        return SessionResult(
            outcome=outcome,
            reason=reason,
            steps=self.records,
            sim_time=sim,
            wall_time=wall,
            T_world_grasp=None if plan is None else np.asarray(plan.T_world_grasp).tolist(),
            handover_pose=target,
            person_holds_object=holds if isinstance(holds, bool) else None,
            facts=facts,
            grasp_attempts=list(self.value("grasp_attempts") or []),
            missed_grasps=list(self.value("missed_grasps") or []),
            carry_drops=list(self.value("carry_drops") or []),
            refused_targets=list(self.value("refused_targets") or []),
            leaf_errors=list(self.value("leaf_errors") or []),
            grounder=None if regions is None else regions.cells.grounder,
            grasp_source=self.value("grasp_source"),
            grounding_attempts=list(self.value("grounding_attempts") or []),
            prompt_image=None if prompt is None else prompt.image,
            delivery=self.value("delivery"),
            protective_stops=list(self.guard.events),
            retreat=self.value("retreat"),
            release=self.value("release"),
            recording_error=self.recording_error,
            session_id=self.session_id,
            transitions=list(self.transitions.transitions),
            tree=self.structure,
            safety=None if self.platform.monitor is None else self.platform.monitor.summary(),
            motion_states=None if self.platform.monitor is None
            else self.platform.monitor.states(),
        )


def run_recorded(config: SessionConfig, build: Callable[[Any | None], Session],
                 record: Path | None = None, on_tick: Callable[[Session], None] | None = None,
                 viewer: bool = False) -> SessionResult:
    """Build a session with ``build(recorder)``, run it, close its platform and stop the
    devices it opened; with ``record``, keep its files (and a Rerun recording, also streamed
    to a viewer with ``viewer``) in that folder."""
    recorder = None
    if record is not None:
        from executive.recording import SessionRecorder

        record.mkdir(parents=True, exist_ok=True)
        recorder = SessionRecorder(record / "recording.rrd", RobotModel(), spawn=viewer)
    try:
        session = build(recorder)
        try:
            result = session.run(on_tick)
            if session.injector is not None:
                result.faults = session.injector.report()
        finally:
            session.close()
            session.platform.close()
            for device in session.owned:
                device.stop()
    finally:
        if recorder is not None:
            recorder.close()
    if record is not None:
        write_session_folder(record, config, result)
    return result
