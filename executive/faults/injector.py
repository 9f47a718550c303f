"""Fault injection: the platform seam and the perception back ends, wrapped.

`FaultInjector` takes the declared faults (``executive/faults/spec.py``) and a platform, and
gives the session a `FaultyPlatform` (the same interface, with the faults applied: dropped
frames, depth holes, wrench bias, a stalled arm, ...) and `Backends` whose detector, grasp
proposer and VLM transport misbehave as declared. The behaviours hold no fault-specific code:
they see a platform and back ends that go wrong the way real ones do.

Faults that are the simulated world's (a slippery object, one knocked over, the person's
behaviour) act through the simulation's own hooks or the session's configuration
(``catalogue.FaultKind.configure``); e-stops and aborts go through the session, as an operator's
would.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import httpx
import numpy as np
from numpy.typing import NDArray

from executive.backends import Backends
from executive.faults.catalogue import CATALOGUE, FaultKind
from executive.faults.spec import FaultSpec, FiredFault
from executive.platform import (
    CameraError,
    GripperState,
    Platform,
    PlatformError,
    WorldFacts,
    Wrench,
)
from motion.retarget import JointRetargeter
from motion.trajectory import JointTrajectory
from perception.exceptions import ObjectNotFoundError
from perception.grasp_proposals import GraspProposal
from perception.sim_detection import detect_by_segmentation
from perception.types import FloatArray, Grasp, HumanKeypoints, ObjectObservation, RGBDFrame

VLM_KINDS = ("vlm_timeout", "vlm_garbage", "vlm_out_of_range", "vlm_rate_limit")
# kinds that act on the simulated world, and the simulation hook each needs
SIM_HOOKS = {"grasp_slip": "set_object_friction", "knocked_over": "push_object"}
GARBAGE_REPLY = "I am sorry, I cannot tell which parts of this object a person would hold."


class SimulationHooks(Protocol):
    """What the simulated platform (`PyBulletPlatform`) offers beyond the seam, for the faults
    that act on the simulated world and the monitors that watch each step."""

    def set_object_friction(self, lateral: float) -> None: ...

    def object_friction(self) -> float: ...

    def push_object(self, force: FloatArray, duration: float) -> None: ...

    def object_mass(self) -> float: ...

    def add_step_hook(self, hook: Callable[[], None]) -> None: ...


@dataclass
class ActiveFault:
    """One declared fault and its state during a session."""

    spec: FaultSpec
    kind: FaultKind
    params: dict[str, Any]
    rng: np.random.Generator
    fired_at: float | None = None  # platform time, s
    occurrences: int = 0  # how many times it acted (a dropped frame, a 429, ...)
    step_since: float | None = None  # when its trigger's step started running
    state: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.kind.name

    def use(self) -> bool:
        """Take one of the fault's ``count`` occurrences; False once they are used up
        (``count`` 0: unlimited)."""
        count = int(self.params.get("count", 0))
        if count and self.occurrences >= count:
            return False
        self.occurrences += 1
        return True

    def record(self) -> FiredFault:
        return FiredFault(self.name, self.spec.when.describe(), self.fired_at, self.occurrences,
                          dict(self.params))


class FaultInjector:
    """Applies ``faults`` to ``platform`` and the perception back ends of one session.

    Use `platform` and `backends` to build the session, then `attach` it (triggers on tree
    steps, e-stops and aborts need it).
    """

    def __init__(self, faults: Sequence[FaultSpec], platform: Platform,
                 backends: Backends | None = None) -> None:
        base = backends or Backends()
        self.active = [
            ActiveFault(f, CATALOGUE[f.kind], CATALOGUE[f.kind].resolve(f.params, f.seed),
                        np.random.default_rng(f.seed)) for f in faults]
        for a in self.active:  # refuse before anything runs, not when the fault fires
            hook = SIM_HOOKS.get(a.name)
            if hook is not None and not hasattr(platform, hook):
                raise PlatformError(f"fault {a.name!r} acts on the simulated world; the "
                                    f"platform is {type(platform).__name__}")
        self.platform = FaultyPlatform(platform, self)
        self._base = base
        vlm = any(a.name in VLM_KINDS for a in self.active)
        self.backends = Backends(
            detect=self._detect, propose=self._propose,
            vlm_transport=httpx.MockTransport(self._vlm_handler) if vlm else base.vlm_transport)
        self._session: Any = None

    # ------------------------------------------------------------------ triggers
    def attach(self, session: Any) -> None:
        """Watch ``session``'s tree for step triggers; e-stops and aborts go through it."""
        names = {n.name for n in session.root.iterate()}
        for a in self.active:
            step = a.spec.when.step
            if step is not None and step not in names:
                raise ValueError(f"fault {a.name!r} fires on step {step!r}, which the tree does "
                                 f"not have (steps: {', '.join(sorted(names))})")
        self._session = session
        self.tick(self.platform.now())  # faults due at the start act from the first tick

    def _on(self, kind: str) -> list[ActiveFault]:
        return [a for a in self.active if a.name == kind and a.fired_at is not None]

    def tick(self, now: float) -> None:
        """Fire the faults whose trigger came; act on the timed ones. Called every tick."""
        running: set[str] = set()
        finished: set[str] = set()
        if self._session is not None:
            from py_trees.common import Status

            nodes = list(self._session.root.iterate())
            running = {n.name for n in nodes if n.status == Status.RUNNING}
            finished = {n.name for n in nodes if n.status in (Status.SUCCESS, Status.FAILURE)}
        for a in self.active:
            if a.fired_at is None:
                when = a.spec.when
                if when.step is None:
                    due = now >= (when.at or 0.0)
                else:
                    # the step must still be running when its time comes
                    if when.step not in running:
                        a.step_since = None
                    elif a.step_since is None:
                        a.step_since = now
                    due = a.step_since is not None and now - a.step_since >= when.after
                if due:
                    a.fired_at = now
                    self._fire(a, now)
            elif a.name == "arm_stall" and a.state.get("until") is not None \
                    and now >= a.state["until"]:
                a.state["until"] = None
                self.platform.end_stall()
            elif a.name == "grasp_slip" and a.state.get("restore") is not None \
                    and "Verify held" in finished:
                # the slippery grasp is the fault, not the object forever after
                self._sim("set_object_friction")(float(a.state["restore"]))
                a.state["restore"] = None

    def _sim(self, what: str) -> Any:
        inner = self.platform.inner
        if not hasattr(inner, what):
            raise PlatformError(f"this fault needs the simulation ({what}); the platform is "
                                f"{type(inner).__name__}")
        return getattr(inner, what)

    def _fire(self, a: ActiveFault, now: float) -> None:
        p = a.params
        if a.name == "arm_stall":
            a.state["until"] = now + float(p["duration"])
            a.occurrences += 1
            self.platform.begin_stall()
        elif a.name == "grasp_slip":
            a.state["restore"] = self._sim("object_friction")()
            self._sim("set_object_friction")(float(p["friction"]))
            a.occurrences += 1
        elif a.name == "knocked_over":
            d = np.asarray(p["direction"], float)
            d = d / max(float(np.linalg.norm(d)), 1e-9)
            force = float(p["force"]) or float(p["accel"]) * self._sim("object_mass")()
            a.state["force"] = force
            self._sim("push_object")(force * d, float(p["duration"]))
            a.occurrences += 1
        elif a.name in ("estop", "operator_abort"):
            if self._session is None:
                raise RuntimeError(f"fault {a.name!r} needs the session: call attach()")
            a.occurrences += 1
            if a.name == "estop":
                self._session.request_estop()
            else:
                self._session.request_abort()
        elif a.kind.configure is not None and a.name not in VLM_KINDS:
            a.occurrences += 1  # the session was configured with it (a person's behaviour)

    # ------------------------------------------------------------------ perception back ends
    def _detect(self, frame: RGBDFrame, name: str) -> NDArray[np.bool_]:
        for a in self._on("detector_miss"):
            if a.use():
                raise ObjectNotFoundError(f"the detector sees no {name!r} (missed)")
        return self._base.detect(frame, name)

    def _propose(self, observation: ObjectObservation, backend: str, seed: int,
                 lean_towards: FloatArray | None = None,
                 thin_parts: bool = False, cover_parts: bool = False) -> GraspProposal:
        for a in self._on("no_grasp_candidates"):
            if a.use():
                return GraspProposal(grasps=[], backend=backend, note="no candidates")
        proposal = self._base.propose(observation, backend, seed, lean_towards, thin_parts,
                                      cover_parts)
        for a in self._on("grasps_unreachable"):
            a.occurrences += 1
            proposal = dataclasses.replace(
                proposal, grasps=[_from_below(g) for g in proposal.grasps])
        return proposal

    # ------------------------------------------------------------------ the VLM stand-in
    async def _vlm_handler(self, request: httpx.Request) -> httpx.Response:
        """An OpenAI-style chat-completions server: faulty as declared, otherwise a perfect
        VLM that names the simulation's true cells."""
        for a in self.active:
            if a.name not in VLM_KINDS or a.fired_at is None or not a.use():
                continue
            if a.name == "vlm_timeout":
                await asyncio.sleep(float(a.params["hang_s"]))  # cancelled by the deadline
            elif a.name == "vlm_rate_limit":
                return httpx.Response(
                    429, headers={"Retry-After": str(int(a.params["retry_after_s"]))},
                    json={"error": {"message": "Rate limit reached", "type": "requests"}})
            elif a.name == "vlm_garbage":
                return _completion(GARBAGE_REPLY)
            else:
                return _completion(self._truthful(out_of_range=True))
            break
        return _completion(self._truthful())

    def _truthful(self, out_of_range: bool = False) -> str:
        from perception.grounding import OracleGrounder

        if self._session is None:
            raise RuntimeError("the VLM stand-in answers only inside a session (attach it)")
        prompt = self._session.value("prompt")
        observation = self._session.value("observation")
        cells = OracleGrounder().ground(prompt, observation)
        robot = list(cells.robot)
        if out_of_range:
            robot = [*robot, prompt.n_cells + 3, 0]
        return f"human: {list(cells.human)}, robot: {robot}"

    def report(self) -> list[FiredFault]:
        """Each fault: when it was declared to fire, whether and when it did, how often it
        acted, its parameters."""
        return [a.record() for a in self.active]


def _completion(text: str) -> httpx.Response:
    body = {"id": "chatcmpl-stand-in", "object": "chat.completion", "model": "stand-in",
            "choices": [{"index": 0, "finish_reason": "stop",
                         "message": {"role": "assistant", "content": text}}]}
    return httpx.Response(200, content=json.dumps(body).encode(),
                          headers={"Content-Type": "application/json"})


def _from_below(grasp: Grasp) -> Grasp:
    """The same grasp point, approached straight up from under the table."""
    T = np.array(grasp.T_world_grasp, float)
    z = np.array([0.0, 0.0, 1.0])
    x = T[:3, 0] - z * float(T[:3, 0] @ z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    return dataclasses.replace(grasp, T_world_grasp=T)


def _depth_holes(frame: RGBDFrame, fraction: float, rng: np.random.Generator,
                 object_name: str) -> RGBDFrame:
    """``frame`` with blobs of no depth covering ``fraction`` of the object's pixels."""
    import cv2

    try:
        mask = detect_by_segmentation(frame, object_name)
    except ObjectNotFoundError:
        return frame  # nothing of the object in view to punch holes in
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return frame
    holes = np.zeros(mask.shape, np.uint8)
    radius = max(2, int(np.sqrt(len(rows)) / 6))
    for _ in range(200):
        if np.count_nonzero(holes[mask]) >= fraction * len(rows):
            break
        i = int(rng.integers(len(rows)))
        cv2.circle(holes, (int(cols[i]), int(rows[i])), radius, 1, -1)
    depth = frame.depth.copy()
    depth[(holes > 0) & mask] = 0.0
    return dataclasses.replace(frame, depth=depth)


class FaultyPlatform(Platform):
    """``inner`` with the injector's faults applied; the rest of the seam, `close` and the
    simulation's hooks pass through."""

    def __init__(self, inner: Platform, injector: FaultInjector) -> None:
        self.inner = inner
        self.injector = injector
        self.monitor = inner.monitor
        self._guard_paused = False  # the executive's own protective stop
        self._stalled = False
        self._stall_time = 0.0  # s the arm was held by a stall (not a protective stop)

    # --- clock -------------------------------------------------------------------------------
    def now(self) -> float:
        return self.inner.now()

    def step(self, dt: float) -> None:
        self.injector.tick(self.inner.now())
        if self._stalled and not self._guard_paused:
            self._stall_time += dt
        self.inner.step(dt)

    # --- arm ---------------------------------------------------------------------------------
    def joint_positions(self) -> FloatArray:
        return self.inner.joint_positions()

    def joint_velocities(self) -> FloatArray:
        return self.inner.joint_velocities()

    def execute(self, trajectory: JointTrajectory) -> None:
        lag = self.injector._on("arm_lag")
        if lag:
            f = float(lag[0].params["factor"])
            lag[0].occurrences += 1
            if f <= 0:
                raise PlatformError("arm_lag factor must be > 0")
            trajectory = JointTrajectory(trajectory.times / f, trajectory.positions,
                                         trajectory.velocities * f,
                                         trajectory.accelerations * f * f)
        self.inner.execute(trajectory)

    def servo(self, retargeter: JointRetargeter) -> None:
        self.inner.servo(retargeter)

    @property
    def control_period(self) -> float:
        return self.inner.control_period

    def setpoint(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self.inner.setpoint()

    def estop(self) -> None:
        self.inner.estop()

    def reset_estop(self) -> None:
        self.inner.reset_estop()

    @property
    def estopped(self) -> bool:
        return self.inner.estopped

    def begin_stall(self) -> None:
        self._stalled = True
        self.inner.pause()

    def end_stall(self) -> None:
        self._stalled = False
        if not self._guard_paused:
            self.inner.resume()

    def pause(self) -> None:
        self._guard_paused = True
        self.inner.pause()

    def resume(self) -> None:
        self._guard_paused = False
        if not self._stalled:
            self.inner.resume()

    @property
    def paused(self) -> bool:
        return self._guard_paused

    def motion_time(self) -> float:
        # a stall is the arm failing, not a stop the executive asked for: its time counts
        return self.inner.motion_time() + self._stall_time

    def trajectory_done(self) -> bool:
        return self.inner.trajectory_done()

    def stop(self) -> None:
        self.inner.stop()

    # --- gripper -----------------------------------------------------------------------------
    def gripper_open(self, width: float | None = None) -> None:
        self.inner.gripper_open(width)

    def gripper_close(self, force: float | None = None) -> None:
        self.inner.gripper_close(force)

    def gripper_state(self) -> GripperState:
        return self.inner.gripper_state()

    # --- sensors -----------------------------------------------------------------------------
    def capture(self) -> RGBDFrame:
        for a in self.injector._on("frames_dropped"):
            if a.use():
                raise CameraError("no frame from the camera within its timeout (dropped)")
        frame = self.inner.capture()
        for a in self.injector._on("depth_holes"):
            if a.use():
                name = str(getattr(self.inner, "object_name", ""))
                frame = _depth_holes(frame, float(a.params["fraction"]), a.rng, name)
        return frame

    def wrench(self) -> Wrench:
        w = self.inner.wrench()
        force = np.array(w.force, float)
        now = self.inner.now()
        for a in self.injector._on("wrench_bias"):
            force += float(a.params["magnitude"]) * _direction(a.params["direction"])
            a.occurrences = 1
        for a in self.injector._on("wrench_drift"):
            assert a.fired_at is not None
            size = min(float(a.params["rate"]) * (now - a.fired_at), float(a.params["limit"]))
            force += size * _direction(a.params["direction"])
            a.occurrences = 1
        for a in self.injector._on("wrench_spikes"):
            # one draw per reading stamp: a second reader (a recorder) sees the same spike
            # and does not move the fault's random stream
            if a.state.get("stamp") != w.stamp:
                spike = None
                if a.rng.random() < float(a.params["probability"]):
                    a.occurrences += 1
                    spike = float(a.params["magnitude"]) * _direction(a.rng.normal(size=3))
                a.state["stamp"], a.state["spike"] = w.stamp, spike
            if a.state["spike"] is not None:
                force += a.state["spike"]
        return Wrench(force=force, torque=w.torque, stamp=w.stamp)

    def people(self) -> list[HumanKeypoints]:
        return self.inner.people()

    # --- helpers and life cycle --------------------------------------------------------------
    def arm_still(self, tol: float = 0.01) -> bool:
        return self.inner.arm_still(tol)

    def facts(self) -> WorldFacts:
        return self.inner.facts()

    def close(self) -> None:
        self.inner.close()

    # --- the simulation's hooks: ``inner``'s own, AttributeError on a platform without them --
    @property
    def _hooks(self) -> SimulationHooks:
        return cast(SimulationHooks, self.inner)

    @property
    def set_object_friction(self) -> Callable[[float], None]:
        return self._hooks.set_object_friction

    @property
    def object_friction(self) -> Callable[[], float]:
        return self._hooks.object_friction

    @property
    def push_object(self) -> Callable[[FloatArray, float], None]:
        return self._hooks.push_object

    @property
    def add_step_hook(self) -> Callable[[Callable[[], None]], None]:
        return self._hooks.add_step_hook


def _direction(v: Any) -> FloatArray:
    d = np.asarray(v, float)
    return d / max(float(np.linalg.norm(d)), 1e-9)
