"""One operator request, run to its end: build the platform and tree, tick at a fixed rate on
the platform clock, and report the outcome."""

from __future__ import annotations

import hashlib
import json
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.context import NAMESPACE, LeafContext
from behaviours.records import (
    Delivery,
    GraspAttempt,
    GraspSource,
    GroundingAttempt,
    LeafError,
    MissedGrasp,
    Release,
    RetreatOutcome,
)
from behaviours.workers import LeafWorkers
from executive.backends import Backends
from executive.config import SessionConfig
from executive.faults.spec import FiredFault
from executive.guard import GuardEvent, GuardOptions, SeparationGuard
from executive.monitor import SafetySummary
from executive.platform import Platform, WorldFacts
from executive.transitions import Transition, TransitionLog, node_path, tree_structure
from motion.collision import CollisionOptions, CollisionScene
from motion.robot import RobotModel
from motion.speed_zone import SpeedZone, SpeedZoneOptions
from perception.types import HandoverTarget
from trees.handover import STEPS, create_tree


@dataclass
class StepRecord:
    status: str = "not run"
    start: float | None = None  # platform time, s
    end: float | None = None
    message: str = ""
    wall: float = 0.0  # wall-clock time spent ticking and waiting on this step, s

    @property
    def duration(self) -> float | None:
        if self.start is None or self.end is None:
            return None
        return self.end - self.start


@dataclass
class SessionResult:
    outcome: str  # "success" | "safe_abort" | "failure" | "aborted" | "estopped"
    reason: str
    steps: dict[str, StepRecord]
    sim_time: float
    wall_time: float
    T_world_grasp: list[list[float]] | None = None
    handover_pose: HandoverTarget | None = None  # the pose served (world frame)
    person_holds_object: bool | None = None
    facts: WorldFacts = field(default_factory=WorldFacts)
    grasp_attempts: list[GraspAttempt] = field(default_factory=list)  # the last look's
    # grasps whose fingers closed on nothing, over every look (skipped by the later ones)
    missed_grasps: list[MissedGrasp] = field(default_factory=list)
    grounder: str | None = None  # the grounder whose regions were used
    grasp_source: GraspSource | None = None  # the grasp back end used, and why
    grounding_attempts: list[GroundingAttempt] = field(default_factory=list)
    delivery: Delivery | None = None  # re-targets during deliver, a hold on the way
    # the separation guard's stops and resumptions
    protective_stops: list[GuardEvent] = field(default_factory=list)
    retreat: RetreatOutcome | None = None  # whether the arm got home, or why it stayed
    release: Release | None = None  # what the release did, or why it kept the object
    recording_error: str | None = None  # why the Rerun recording stopped early, if it did
    # exceptions of unexpected types that leaves caught (bugs the tree survived)
    leaf_errors: list[LeafError] = field(default_factory=list)
    faults: list[FiredFault] = field(default_factory=list)  # injected: when each fired
    # speed and separation near the person, measured every control step
    safety: SafetySummary | None = None
    # the visual prompt shown to the grounder, RGB (H, W, 3); kept out of the JSON
    prompt_image: np.ndarray | None = field(default=None, repr=False)
    # per-control-step states of the monitor (t, q, tool speed, distances); kept out of JSON
    motion_states: dict[str, np.ndarray] | None = field(default=None, repr=False)
    session_id: str = ""
    # every node's status transitions and the tree's shape (written as their own files)
    transitions: list[Transition] = field(default_factory=list, repr=False)
    tree: list[dict[str, Any]] = field(default_factory=list, repr=False)

    @property
    def digest(self) -> str:
        """What identifies the episode, as a hex digest: the outcome and reason, every
        transition at its simulated time and the grasp executed. The same request and seed
        give the same digest on every entry point (wall-clock figures are left out)."""
        grasp = (None if self.T_world_grasp is None
                 else np.round(np.asarray(self.T_world_grasp, float), 6).tolist())
        data = {"outcome": self.outcome, "reason": self.reason, "grasp": grasp,
                "transitions": [(round(t.t, 6), t.path, t.old, t.new) for t in self.transitions]}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["digest"] = self.digest
        # records keep their own JSON shape
        out["grasp_attempts"] = [a.to_json() for a in self.grasp_attempts]
        out["missed_grasps"] = [m.to_json() for m in self.missed_grasps]
        out["grounding_attempts"] = [a.to_json() for a in self.grounding_attempts]
        out["leaf_errors"] = [e.to_json() for e in self.leaf_errors]
        out["protective_stops"] = [e.to_json() for e in self.protective_stops]
        out["safety"] = None if self.safety is None else self.safety.to_json()
        out["facts"] = self.facts.to_json()
        out["faults"] = [f.to_json() for f in self.faults]
        target = self.handover_pose
        out["handover_pose"] = None if target is None else {
            "hand_point": np.asarray(target.hand_point).tolist(),
            "T_world_tool": np.asarray(target.T_world_tool).tolist(),
            "posture_deg": np.degrees(target.posture).tolist(),
            "cost": target.cost,
        }
        for name in ("delivery", "retreat", "release", "grasp_source"):
            record = getattr(self, name)
            out[name] = None if record is None else record.to_json()
        out.pop("prompt_image")
        out.pop("motion_states")
        out.pop("transitions")
        out.pop("tree")
        out["steps"] = {
            name: {"status": r.status, "duration_s": r.duration, "start_s": r.start,
                   "wall_s": r.wall, "message": r.message}
            for name, r in self.steps.items()
        }
        return out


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
        # a VLM request ends by its own deadline; computation gets a minute
        self._job_bound = max(60.0, config.vlm.timeout + 10.0)
        self._nodes = {n.name: n for n in self.root.iterate() if n.name in STEPS}
        self.transitions = TransitionLog(platform.now)
        self.structure = tree_structure(self.root)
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


def write_session_folder(folder: Path, config: SessionConfig, result: SessionResult) -> None:
    """Keep a session's files: ``session.json`` (request and result), ``transitions.jsonl``
    (every status change of every node), ``tree.json`` (the tree's shape, for replays) and
    ``prompt.png``; the Rerun recording (``recording.rrd``) is written while the session runs.
    """
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    payload = {"request": config.shown(), **result.to_json()}
    (folder / "session.json").write_text(json.dumps(payload, indent=2))
    with (folder / "transitions.jsonl").open("w") as f:
        for tr in result.transitions:
            f.write(json.dumps(asdict(tr)) + "\n")
    (folder / "tree.json").write_text(json.dumps(result.tree, indent=1))
    if result.prompt_image is not None:
        bgr = cv2.cvtColor(result.prompt_image, cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(folder / "prompt.png"), bgr):
            raise OSError(f"could not write {folder / 'prompt.png'}")


def simulated_session(config: SessionConfig, recorder: Any | None = None,
                      faults: Sequence[Any] = ()) -> Session:
    """A session on a fresh pybullet world (the caller closes ``session.platform``), with
    ``faults`` (`executive.faults.spec.FaultSpec`) injected through ``session.injector``;
    ``config`` must already carry what they need (`executive.faults.episode.configure`)."""
    from executive.sim.platform import TABLE_TOP, PyBulletPlatform

    robot = RobotModel()
    sim = PyBulletPlatform(config.sim, config.object, config.instance, config.seed,
                           q_start=robot.observe, monitor_limits=speed_zone_options(config))
    try:
        if not faults:
            return Session(config, sim, robot, TABLE_TOP, recorder=recorder)
        from executive.faults.injector import FaultInjector

        injector = FaultInjector(faults, sim)
        session = Session(config, injector.platform, robot, TABLE_TOP, recorder=recorder,
                          backends=injector.backends)
        injector.attach(session)
        session.injector = injector
        return session
    except BaseException:
        sim.close()
        raise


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


def run_simulated(config: SessionConfig, record: Path | None = None,
                  on_tick: Callable[[Session], None] | None = None,
                  viewer: bool = False, faults: Sequence[Any] = ()) -> SessionResult:
    """Run one session on a fresh pybullet world; with ``record``, keep its files (and a
    Rerun recording) in that folder, also streamed to a Rerun viewer with ``viewer``; with
    ``faults``, inject them (`SessionResult.faults` says what fired)."""
    if faults:
        from executive.faults.episode import configure

        config = configure(config, faults)
    return run_recorded(config, lambda recorder: simulated_session(config, recorder, faults),
                        record, on_tick, viewer)
