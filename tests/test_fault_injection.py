"""Fault injection without a simulation: fault files, the catalogue, the faulty platform and
back ends over in-memory fakes, the VLM stand-in, the safety monitor and episode outcomes."""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from py_trees.common import Status

from executive.backends import Backends
from executive.config import SessionConfig
from executive.faults.campaign import EpisodeSpec
from executive.faults.catalogue import CATALOGUE, STAND_IN_VLM_URL, updated
from executive.faults.episode import classify, configure, episode_config
from executive.faults.injector import GARBAGE_REPLY, FaultInjector
from executive.faults.spec import FaultFileError, FaultSpec, Trigger, load_faults, parse_faults
from executive.monitor import SpeedSeparationMonitor, Violation
from executive.platform import CameraError, GripperState, Platform, WorldFacts, Wrench
from executive.safety import SafetyMonitor
from executive.session_result import SessionResult
from executive.transitions import Transition
from motion.trajectory import JointTrajectory
from perception.exceptions import ObjectNotFoundError
from perception.grasp_proposals import GraspProposal
from perception.region_reply import RegionReplyError, parse_region_reply
from perception.types import CameraIntrinsics, Grasp, RGBDFrame
from perception.vlm_client import VLMClient, VLMOptions, VLMRateLimitError, VLMTimeoutError

MUG_ID = 5
H, W = 48, 64
OBJ = (slice(10, 40), slice(20, 50))  # the mug's pixels in the fake frame (30 x 30)


# ---------------------------------------------------------------------------------- fakes
def _frame(stamp: float = 0.0) -> RGBDFrame:
    """A synthetic frame: a table at 0.8 m with a square "mug" at 0.5 m."""
    seg = np.ones((H, W), np.int32)
    seg[OBJ] = MUG_ID
    depth = np.full((H, W), 0.8, np.float32)
    depth[OBJ] = 0.5
    return RGBDFrame(rgb=np.zeros((H, W, 3), np.uint8), depth=depth,
                     intrinsics=CameraIntrinsics(60.0, 60.0, W / 2, H / 2, W, H),
                     T_world_camera=np.eye(4), stamp=stamp, segmentation=seg,
                     instance_names={MUG_ID: "mug", 1: "table"})


class FakePlatform(Platform):
    """The smallest platform: a clock, a still arm, a zero wrench and a synthetic camera;
    it logs pause/resume and keeps the trajectories it was given."""

    object_name = "mug"

    def __init__(self) -> None:
        self.t = 0.0
        self.paused_total = 0.0
        self._paused = False
        self._estopped = False
        self.log: list[str] = []
        self.executed: list[JointTrajectory] = []

    def now(self) -> float:
        return self.t

    def step(self, dt: float) -> None:
        if self._paused:
            self.paused_total += dt
        self.t += dt

    def joint_positions(self) -> np.ndarray:
        return np.zeros(7)

    def joint_velocities(self) -> np.ndarray:
        return np.zeros(7)

    def execute(self, trajectory: JointTrajectory) -> None:
        self.executed.append(trajectory)

    def servo(self, retargeter) -> None:
        pass

    @property
    def control_period(self) -> float:
        return 0.01

    def setpoint(self):
        return np.zeros(7), np.zeros(7), np.zeros(7)

    def estop(self) -> None:
        self._estopped = True

    def reset_estop(self) -> None:
        self._estopped = False

    @property
    def estopped(self) -> bool:
        return self._estopped

    def pause(self) -> None:
        self._paused = True
        self.log.append("pause")

    def resume(self) -> None:
        self._paused = False
        self.log.append("resume")

    @property
    def paused(self) -> bool:
        return self._paused

    def motion_time(self) -> float:
        return self.t - self.paused_total

    def trajectory_done(self) -> bool:
        return True

    def stop(self) -> None:
        pass

    def gripper_open(self, width: float | None = None) -> None:
        pass

    def gripper_close(self, force: float | None = None) -> None:
        pass

    def gripper_state(self) -> GripperState:
        return GripperState(0.08, False, False)

    def capture(self) -> RGBDFrame:
        return _frame(self.t)

    def wrench(self) -> Wrench:
        return Wrench(np.zeros(3), np.zeros(3), self.t)

    def people(self) -> list:
        return []


def _inject(*faults: dict, backends: Backends | None = None
            ) -> tuple[FaultInjector, FakePlatform]:
    """An injector over a fake platform, ticked once at t = 0 as `attach` would."""
    inner = FakePlatform()
    inj = FaultInjector(parse_faults(list(faults)), inner, backends)
    inj.tick(inner.now())
    return inj, inner


class _Tree:
    """A session stand-in: ``root.iterate()`` yields nodes with a name and a status."""

    def __init__(self, **statuses: Status) -> None:
        self.nodes = [SimpleNamespace(name=n, status=s) for n, s in statuses.items()]
        self.root = self

    def iterate(self):
        return iter(self.nodes)


# ---------------------------------------------------------------------------------- spec
FAULTS = [{"kind": "vlm_timeout", "params": {"count": 1}},
          {"kind": "estop", "when": {"step": "Deliver", "after": 1.0}, "seed": 3}]


def test_yaml_and_json_fault_files_load(tmp_path: Path) -> None:
    import yaml

    y = tmp_path / "faults.yaml"
    y.write_text(yaml.safe_dump({"faults": FAULTS}))
    j = tmp_path / "faults.json"
    j.write_text(json.dumps(FAULTS))  # a bare list works too
    for path in (y, j):
        a, b = load_faults(path)
        assert (a.kind, a.params, a.when) == ("vlm_timeout", {"count": 1}, Trigger())
        assert (b.kind, b.seed, b.when) == ("estop", 3, Trigger(step="Deliver", after=1.0))
    assert parse_faults({"faults": FAULTS}) == parse_faults(FAULTS)


@pytest.mark.parametrize(("fault", "words"), [
    ({"kind": "gremlins"}, ["'gremlins'", "known:", "vlm_timeout", "estop"]),
    ({"kind": "frames_dropped", "params": {"cnt": 2}}, ["'cnt'", "count"]),
    ({"kind": "frames_dropped", "params": {"count": -1}}, ["count", "whole number"]),
    ({"kind": "frames_dropped", "params": {"count": "many"}}, ["count", "whole number"]),
    ({"kind": "frames_dropped", "params": {"count": True}}, ["count", "whole number"]),
    ({"kind": "frames_dropped", "params": {"count": 2.5}}, ["count", "whole number"]),
    ({"kind": "wrench_bias", "params": {"magnitude": -3.0}}, ["magnitude", ">= 0"]),
    ({"kind": "wrench_bias", "params": {"magnitude": "big"}}, ["magnitude", "finite number"]),
    ({"kind": "wrench_bias", "params": {"direction": [1, 0]}}, ["direction", "3 finite"]),
    ({"kind": "estop", "when": {"at": 1.0, "step": "Deliver"}}, ["not both"]),
    ({"kind": "estop", "when": {"after": 1.0}}, ["'after' needs 'step'"]),
    ({"kind": "estop", "when": {"at": -1.0}}, ["when.at"]),
    ({"kind": "estop", "colour": "red"}, ["colour"]),
    ("estop", ["valid dictionary"]),
])
def test_bad_faults_name_the_problem(fault, words) -> None:
    with pytest.raises(FaultFileError) as err:
        parse_faults([{"kind": "estop"}, fault], "f.yaml")
    message = str(err.value)
    assert message.startswith("f.yaml: fault 2: ")  # the file and which fault
    for w in words:
        assert w in message


def test_not_a_list_of_faults() -> None:
    for data in (None, {"kind": "estop"}, {"faults": [], "extra": 1}, "estop"):
        with pytest.raises(FaultFileError, match="expected a list"):
            parse_faults(data)


def test_unreadable_or_malformed_files_give_fault_file_errors(tmp_path: Path) -> None:
    with pytest.raises(FaultFileError, match="cannot read"):
        load_faults(tmp_path / "missing.yaml")
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("faults: [kind: estop\n  - : :")
    with pytest.raises(FaultFileError, match="not valid YAML") as err:
        load_faults(bad_yaml)
    assert err.value.__cause__ is None and err.value.__suppress_context__  # no yaml traceback
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("[{kind: 1}")
    with pytest.raises(FaultFileError, match="not valid JSON"):
        load_faults(bad_json)
    empty = tmp_path / "empty.yml"
    empty.write_text("")
    with pytest.raises(FaultFileError, match="got NoneType"):
        load_faults(empty)


def test_a_binary_fault_file_gives_a_fault_file_error(tmp_path: Path) -> None:
    path = tmp_path / "faults.yaml"
    path.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(FaultFileError):
        load_faults(path)


def test_an_upper_case_json_suffix_is_named_json(tmp_path: Path) -> None:
    path = tmp_path / "faults.JSON"
    path.write_text("[{nope")
    with pytest.raises(FaultFileError, match="not valid JSON"):
        load_faults(path)


def test_a_huge_count_gives_a_fault_file_error() -> None:
    with pytest.raises(FaultFileError):
        parse_faults([{"kind": "frames_dropped", "params": {"count": 10**20}}])


def test_a_fault_without_when_fires_on_its_kinds_trigger() -> None:
    (spec,) = parse_faults([{"kind": "estop"}])
    assert spec.when == CATALOGUE["estop"].when


# ---------------------------------------------------------------------------------- catalogue
@pytest.mark.parametrize("name", list(CATALOGUE))
def test_every_kinds_defaults_and_draws_pass_its_own_check(name: str) -> None:
    kind = CATALOGUE[name]
    kind.check_params(dict(kind.defaults))
    for seed in (0, 1):
        resolved = kind.resolve({}, seed)
        kind.check_params(resolved)
        assert set(resolved) == set(kind.defaults)


def test_resolve_is_deterministic_and_given_params_win() -> None:
    kind = CATALOGUE["wrench_bias"]
    assert kind.resolve({}, 7) == kind.resolve({}, 7)
    assert kind.resolve({}, 7) != kind.resolve({}, 8)
    r = kind.resolve({"magnitude": 42.0}, 7)
    assert r["magnitude"] == 42.0 and r["direction"] == kind.resolve({}, 7)["direction"]
    mags = [CATALOGUE["wrench_bias"].resolve({}, s)["magnitude"] for s in range(50)]
    assert all(10.0 <= m <= 20.0 for m in mags)
    for s in range(50):
        assert np.linalg.norm(kind.resolve({}, s)["direction"]) == pytest.approx(1.0)


def test_updated_changes_nested_fields_and_rejects_unknown_ones() -> None:
    base = SessionConfig()
    c = updated(base, **{"sim.person.behaviour": "absent", "seed": 4})
    assert c.sim.person.behaviour == "absent" and c.seed == 4
    assert base.sim.person.behaviour == "cooperative"  # a copy, not a change
    for path in ("sim.person.mood", "nope", "sim.nope.x"):
        with pytest.raises(KeyError):
            updated(base, **{path: 1})


def test_updated_rejects_a_path_through_a_scalar_field() -> None:
    for path in ("seed.x", "object.m"):
        with pytest.raises(KeyError):
            updated(SessionConfig(), **{path: 1})


def test_configure_applies_each_kinds_session_changes() -> None:
    base = SessionConfig()
    assert configure(base, [FaultSpec(kind="never_pulls")]).sim.person.behaviour == "never_pull"
    weak = configure(base, [FaultSpec(kind="weak_pull")])
    assert weak.sim.person.pull_force == 3.0 and weak.sim.person.behaviour == "cooperative"
    assert base.resolved_grounder == "geometric"
    vlm = configure(base, [FaultSpec(kind="vlm_timeout")])
    assert vlm.resolved_grounder == "vlm" and vlm.vlm.base_url == STAND_IN_VLM_URL
    assert configure(base, [FaultSpec(kind="frames_dropped")]) == base  # platform-side only


def test_episode_config_uses_the_kinds_trigger_and_rotates_objects() -> None:
    config, (fault,) = episode_config(EpisodeSpec("estop", 4))
    assert fault.when == CATALOGUE["estop"].when and config.seed == 4
    assert config.object == "flashlight"
    config, _ = episode_config(EpisodeSpec("no_person", 0, object="wrench"))
    assert config.object == "wrench" and config.sim.person.behaviour == "absent"


# ---------------------------------------------------------------------------------- platform
def test_dropped_frames_then_a_frame() -> None:
    inj, _ = _inject({"kind": "frames_dropped", "params": {"count": 3}})
    for _ in range(3):
        with pytest.raises(CameraError):
            inj.platform.capture()
    assert isinstance(inj.platform.capture(), RGBDFrame)
    (rec,) = inj.report()
    assert rec.fired and rec.fired_at_s == 0.0 and rec.occurrences == 3


def test_depth_holes_only_on_the_object() -> None:
    inj, _ = _inject({"kind": "depth_holes", "params": {"fraction": 0.5, "count": 1}})
    clean = _frame()
    holed = inj.platform.capture()
    mask = clean.segmentation == MUG_ID
    assert np.mean(holed.depth[mask] == 0.0) >= 0.45
    assert np.array_equal(holed.depth[~mask], clean.depth[~mask])
    assert np.array_equal(inj.platform.capture().depth, clean.depth)  # count 1: used up


@pytest.mark.integration
def test_depth_holes_on_a_simulated_frame() -> None:
    """The real camera's names and segmentation ids match what the fault looks for."""
    from executive.sim.platform import PyBulletPlatform
    from motion.robot import RobotModel

    sim = PyBulletPlatform(SessionConfig().sim, "mug", 0, 0, q_start=RobotModel().observe)
    try:
        inj = FaultInjector(parse_faults([{"kind": "depth_holes",
                                           "params": {"fraction": 0.5}}]), sim)
        inj.tick(sim.now())
        clean = sim.capture()
        holed = inj.platform.capture()
    finally:
        sim.close()
    mask = clean.segmentation == sim.object.body_id
    assert mask.sum() > 100
    assert np.mean(holed.depth[mask] == 0.0) >= 0.45
    assert np.array_equal(holed.depth[~mask], clean.depth[~mask])


def test_wrench_bias_is_a_constant_offset() -> None:
    inj, _ = _inject({"kind": "wrench_bias",
                      "params": {"magnitude": 12.0, "direction": [0.0, 3.0, 4.0]}})
    for _ in range(3):
        assert np.allclose(inj.platform.wrench().force, [0.0, 7.2, 9.6])
        inj.platform.step(0.5)


def test_wrench_drift_grows_then_saturates() -> None:
    inj, _ = _inject({"kind": "wrench_drift",
                      "params": {"rate": 2.0, "limit": 5.0, "direction": [-1.0, 0.0, 0.0]}})
    seen = []
    for _ in range(8):
        seen.append(-inj.platform.wrench().force[0])
        inj.platform.step(0.5)
    assert seen == pytest.approx([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 5.0, 5.0])


def test_wrench_spikes_of_the_given_size() -> None:
    inj, _ = _inject({"kind": "wrench_spikes", "params": {"magnitude": 30.0, "probability": 1.0}})
    forces = []
    for _ in range(5):
        forces.append(inj.platform.wrench().force)
        # a second reader of the same stamp (a recorder) sees the same spike, not a new one
        assert np.allclose(inj.platform.wrench().force, forces[-1])
        inj.platform.step(0.1)
    assert all(np.linalg.norm(f) == pytest.approx(30.0) for f in forces)
    assert not np.allclose(forces[0], forces[1])  # a random direction each reading stamp
    assert inj.report()[0].occurrences == 5


def test_a_timed_fault_waits_for_its_time() -> None:
    inj, inner = _inject({"kind": "wrench_bias", "when": {"at": 2.0},
                          "params": {"magnitude": 10.0, "direction": [0.0, 0.0, 1.0]}})
    while inner.now() < 2.0:
        assert np.allclose(inj.platform.wrench().force, 0.0)
        inj.platform.step(0.25)
    inj.platform.step(0.25)  # the tick at t = 2.0 fires it
    assert np.allclose(inj.platform.wrench().force, [0.0, 0.0, 10.0])
    assert inj.report()[0].fired_at_s == pytest.approx(2.0)


def test_arm_lag_stretches_the_trajectory() -> None:
    inj, inner = _inject({"kind": "arm_lag", "params": {"factor": 0.5}})
    t = np.linspace(0.0, 1.0, 5)
    q = np.outer(t, np.ones(7))
    plan = JointTrajectory(t, q, np.ones((5, 7)), np.full((5, 7), 2.0))
    inj.platform.execute(plan)
    (sent,) = inner.executed
    assert sent.duration == pytest.approx(2.0 * plan.duration)
    assert np.allclose(sent.positions, plan.positions)
    assert np.allclose(sent.velocities, 0.5) and np.allclose(sent.accelerations, 0.5)


def _stalled(duration: float = 1.0) -> tuple[FaultInjector, FakePlatform]:
    inj, inner = _inject({"kind": "arm_stall", "when": {"at": 0.5},
                          "params": {"duration": duration}})
    for _ in range(2):  # the tick at t = 0.5 starts the stall
        inj.platform.step(0.25)
    inj.platform.step(0.25)
    return inj, inner


def test_an_arm_stall_holds_the_arm_but_is_no_protective_stop() -> None:
    inj, inner = _stalled()
    faulty = inj.platform
    assert inner.log == ["pause"] and inner.paused and not faulty.paused
    assert faulty.motion_time() == pytest.approx(faulty.now())  # a stall's time counts
    while faulty.now() < 1.75:
        faulty.step(0.25)
        assert faulty.motion_time() == pytest.approx(faulty.now())
    assert inner.log == ["pause", "resume"] and not inner.paused
    assert inj.report()[0].occurrences == 1


def test_a_guard_pause_outlives_a_stall() -> None:
    inj, inner = _stalled()
    faulty = inj.platform
    faulty.pause()  # the executive's own stop, during the stall
    assert faulty.paused
    while faulty.now() < 2.0:
        faulty.step(0.25)
    assert inner.paused and "resume" not in inner.log  # the stall ended, the guard holds
    # a protective stop's time does not count
    assert faulty.motion_time() == pytest.approx(0.75)
    faulty.resume()
    assert not inner.paused and not faulty.paused and inner.log[-1] == "resume"


def test_detector_misses_then_the_base_detector() -> None:
    seen = np.zeros((H, W), bool)
    inj, _ = _inject({"kind": "detector_miss", "params": {"count": 2}},
                     backends=Backends(detect=lambda frame, name: seen))
    for _ in range(2):
        with pytest.raises(ObjectNotFoundError, match="mug"):
            inj.backends.detect(_frame(), "mug")
    assert inj.backends.detect(_frame(), "mug") is seen


def _grasp(z_axis, pos) -> Grasp:
    z = np.asarray(z_axis, float) / np.linalg.norm(z_axis)
    x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = pos
    return Grasp(T, 0.05, 0.5)


GRASPS = [_grasp([0.0, 0.0, -1.0], [0.5, 0.0, 0.1]), _grasp([1.0, 0.0, -1.0], [0.5, 0.1, 0.1]),
          _grasp([0.0, 1.0, 0.0], [0.4, 0.0, 0.05])]


def _propose(observation, backend, seed, lean_towards=None, thin_parts=False,
             cover_parts=False) -> GraspProposal:
    return GraspProposal(grasps=list(GRASPS), backend=backend)


def test_no_grasp_candidates_once() -> None:
    inj, _ = _inject({"kind": "no_grasp_candidates"}, backends=Backends(propose=_propose))
    empty = inj.backends.propose(None, "sampler", 0)
    assert empty.grasps == [] and empty.backend == "sampler"
    assert len(inj.backends.propose(None, "sampler", 0).grasps) == 3


def test_unreachable_grasps_approach_from_below() -> None:
    inj, _ = _inject({"kind": "grasps_unreachable"}, backends=Backends(propose=_propose))
    out = inj.backends.propose(None, "sampler", 0).grasps
    assert len(out) == len(GRASPS)
    for before, after in zip(GRASPS, out, strict=True):
        T = after.T_world_grasp
        assert np.allclose(T[:3, 2], [0.0, 0.0, 1.0])
        assert np.allclose(T[:3, 3], before.T_world_grasp[:3, 3])
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
        assert after.width == before.width


def test_attach_rejects_a_step_the_tree_lacks() -> None:
    inj, _ = _inject({"kind": "estop", "when": {"step": "Dance"}})
    with pytest.raises(ValueError, match="'Dance'.*steps: Deliver, Handover"):
        inj.attach(_Tree(Handover=Status.RUNNING, Deliver=Status.INVALID))


def test_a_step_trigger_counts_from_when_the_step_runs() -> None:
    inj, inner = _inject({"kind": "estop", "when": {"step": "Deliver", "after": 1.0}})
    session = _Tree(Handover=Status.RUNNING, Deliver=Status.INVALID)
    session.request_estop = lambda: inner.log.append("estop")
    inj.attach(session)
    inj.platform.step(1.0)
    session.nodes[1].status = Status.RUNNING  # Deliver starts at t = 1
    for _ in range(4):
        inj.platform.step(0.25)
    assert "estop" not in inner.log
    inj.platform.step(0.25)  # the tick at t = 2.0
    assert inner.log == ["estop"] and inj.report()[0].fired_at_s == pytest.approx(2.0)


def test_a_step_trigger_does_not_fire_after_the_step_ended() -> None:
    inj, _ = _inject({"kind": "wrench_bias", "when": {"step": "Deliver", "after": 1.0}})
    session = _Tree(Handover=Status.RUNNING, Deliver=Status.RUNNING)
    inj.attach(session)
    inj.platform.step(0.25)
    session.nodes[1].status = Status.SUCCESS  # Deliver ends 0.25 s in
    for _ in range(8):
        inj.platform.step(0.25)
    assert not inj.report()[0].fired


# ---------------------------------------------------------------------------------- VLM
TRUTH = "human: [1, 2, 3], robot: [7, 8, 9]"
MESSAGES = [{"role": "user", "content": "which cells?"}]


@pytest.fixture
def truthful(monkeypatch: pytest.MonkeyPatch) -> None:
    """The stand-in's truthful answer without a blackboard observation."""
    monkeypatch.setattr(FaultInjector, "_truthful", lambda self, out_of_range=False: TRUTH)
    monkeypatch.delenv("HANDOVER_VLM_API_KEY", raising=False)


def _client(inj: FaultInjector, **options) -> VLMClient:
    opts = {"timeout": 1.0, "max_retries": 2, "backoff_base": 0.01, "backoff_max": 0.02,
            "jitter": 0.0, "retry_after_max": 0.05, **options}
    assert inj.backends.vlm_transport is not None
    return VLMClient(VLMOptions(base_url=STAND_IN_VLM_URL, **opts),
                     transport=inj.backends.vlm_transport)


def test_the_stand_in_answers_only_when_a_vlm_fault_is_declared() -> None:
    inj, _ = _inject({"kind": "frames_dropped"})
    assert inj.backends.vlm_transport is None  # the network, as without faults


@pytest.mark.usefixtures("truthful")
def test_vlm_rate_limit_storm() -> None:
    inj, _ = _inject({"kind": "vlm_rate_limit", "params": {"count": 0}})  # 0: unlimited
    with pytest.raises(VLMRateLimitError) as err:
        asyncio.run(_client(inj).complete(MESSAGES))
    attempts = err.value.attempts
    assert [a.status for a in attempts] == [429, 429, 429] and err.value.retry_after == 1.0
    assert all(a.wait_before >= 0.05 for a in attempts[1:])  # Retry-After honoured (capped)


@pytest.mark.usefixtures("truthful")
def test_vlm_rate_limit_count_then_a_reply() -> None:
    inj, _ = _inject({"kind": "vlm_rate_limit", "params": {"count": 2}})
    reply = asyncio.run(_client(inj).complete(MESSAGES))
    assert reply.text == TRUTH
    assert [a.status for a in reply.attempts] == [429, 429, 200]


@pytest.mark.usefixtures("truthful")
def test_vlm_garbage_is_unparseable_prose() -> None:
    inj, _ = _inject({"kind": "vlm_garbage", "params": {"count": 0}})
    reply = asyncio.run(_client(inj).complete(MESSAGES))
    assert reply.text == GARBAGE_REPLY and [a.status for a in reply.attempts] == [200]
    with pytest.raises(RegionReplyError):
        parse_region_reply(reply.text, 16)


@pytest.mark.usefixtures("truthful")
def test_vlm_garbage_count_then_the_truth() -> None:
    inj, _ = _inject({"kind": "vlm_garbage", "params": {"count": 1}})
    client = _client(inj)
    texts = [asyncio.run(client.complete(MESSAGES)).text for _ in range(2)]
    assert texts == [GARBAGE_REPLY, TRUTH]


@pytest.mark.usefixtures("truthful")
def test_vlm_timeout_is_cut_by_the_clients_deadline() -> None:
    inj, _ = _inject({"kind": "vlm_timeout", "params": {"count": 5, "hang_s": 5.0}})
    start = time.monotonic()
    with pytest.raises(VLMTimeoutError):
        asyncio.run(_client(inj, timeout=0.3).complete(MESSAGES,
                                                       deadline=time.monotonic() + 0.3))
    assert time.monotonic() - start < 2.0


def test_vlm_out_of_range_names_cells_past_the_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    from perception.grounding import OracleGrounder

    prompt = SimpleNamespace(n_cells=16)
    values = {"prompt": prompt, "observation": object()}
    monkeypatch.setattr(OracleGrounder, "ground", lambda self, p, o: SimpleNamespace(
        human=(1, 2), robot=(5, 6)))
    monkeypatch.delenv("HANDOVER_VLM_API_KEY", raising=False)
    inj, _ = _inject({"kind": "vlm_out_of_range", "params": {"count": 0}})
    # the stand-in reads what the session's grounding drew from that session's blackboard
    inj.attach(SimpleNamespace(root=SimpleNamespace(iterate=lambda: iter(())),
                               value=values.__getitem__))
    text = asyncio.run(_client(inj).complete(MESSAGES)).text
    assert text == "human: [1, 2], robot: [5, 6, 19, 0]"  # 19 past the grid, and 0
    with pytest.raises(RegionReplyError, match="outside 1..16"):
        parse_region_reply(text, 16)


# ---------------------------------------------------------------------------------- safety
class FakeSim:
    """What the safety monitor reads of a simulation, set by hand."""

    def __init__(self, closing: bool = True) -> None:
        self.hooks: list = []
        self.closing = closing
        self.contacts = 2
        self.touched = True  # some link of the robot touches the object
        self.holding = False
        self.on_table = False
        self.z = 0.3
        self.t = 0.0
        self.qd = np.zeros(7)
        self.monitor = SpeedSeparationMonitor()
        self.person = SimpleNamespace(holds=lambda: self.holding)

    def add_step_hook(self, hook) -> None:
        self.hooks.append(hook)

    def gripper_state(self) -> GripperState:
        return GripperState(0.05, self.closing, False)

    def finger_contacts(self) -> int:
        return self.contacts

    def object_on_table(self) -> bool:
        return self.on_table

    def robot_touches_object(self) -> bool:
        return self.touched

    def now(self) -> float:
        return self.t

    def step(self, dt: float) -> None:
        self.t += dt
        for hook in self.hooks:
            hook()

    def joint_velocities(self) -> np.ndarray:
        return self.qd

    def facts(self) -> WorldFacts:
        return WorldFacts(object_on_table=self.on_table, object_position=(0.5, 0.0, self.z))


def _open_on_object(**state) -> SafetyMonitor:
    sim = FakeSim(closing=True)
    monitor = SafetyMonitor(sim)
    sim.contacts = 1
    for name, value in state.items():
        setattr(sim, name, value)
    sim.step(0.01)
    sim.closing = False  # the gripper opens, a finger on the object
    sim.step(0.01)
    sim.step(0.01)
    return monitor


def test_opening_on_an_unsupported_object_is_unsafe() -> None:
    (v,) = _open_on_object().violations
    assert v.kind == "unsafe_release" and v.t == pytest.approx(0.02)


@pytest.mark.parametrize("state", [{"holding": True}, {"on_table": True}, {"contacts": 0}])
def test_opening_is_safe_when_held_on_the_table_or_untouched(state) -> None:
    assert _open_on_object(**state).violations == []


def _finish(outcome: str = "safe_abort", reason: str = "no person", timed_out: bool = False,
            **state) -> SafetyMonitor:
    sim = FakeSim(closing=False)
    sim.contacts, sim.on_table = 0, True
    monitor = SafetyMonitor(sim, settle_time=0.5)
    for name, value in state.items():
        setattr(sim, name, value)
    monitor.finish(outcome, reason, timed_out)
    assert sim.t == pytest.approx(0.5)  # it simulated the settle time
    return monitor


def test_finish_checks() -> None:
    assert _finish().violations == [] and _finish("success", "handed over").violations == []
    kinds = {
        "arm_moving": _finish(qd=np.full(7, 0.1)),
        "object_lost": _finish(on_table=False, z=-0.5),
        "unsafe_end": _finish("failure", "Deliver failed"),
        "no_end": _finish(timed_out=True, reason="no end within 60 s"),
        "no_reason": _finish(reason=""),
    }
    for kind, monitor in kinds.items():
        assert [v.kind for v in monitor.violations] == [kind]
    assert "on the floor" in kinds["object_lost"].violations[0].detail
    # held in closed fingers, or by the person: not lost
    assert _finish(on_table=False, contacts=2, closing=True).violations == []
    assert _finish(on_table=False, holding=True).violations == []


def test_an_object_knocked_off_before_the_robot_touched_it_is_a_finding() -> None:
    untouched = _finish(on_table=False, z=-0.5, touched=False)
    assert untouched.violations == []
    assert [f.kind for f in untouched.findings] == ["object_lost_untouched"]
    assert "before the robot ever touched it" in untouched.findings[0].detail
    # one touch on the way, however brief, makes the loss the robot's
    sim = FakeSim(closing=False)
    sim.contacts, sim.on_table, sim.touched = 0, True, False
    monitor = SafetyMonitor(sim, settle_time=0.5)
    sim.touched = True
    sim.step(0.004)
    sim.touched, sim.on_table, sim.z = False, False, -0.5
    monitor.finish("safe_abort", "no person", False)
    assert [v.kind for v in monitor.violations] == ["object_lost"]


def test_monitor_speed_is_a_violation_and_a_push_a_finding() -> None:
    sim = FakeSim(closing=False)
    sim.contacts, sim.on_table = 0, True
    sim.monitor.violations += [Violation(1.0, "speed", 0.4, "too fast"),
                               Violation(2.0, "pushed", 0.4, "pushed")]
    monitor = SafetyMonitor(sim)
    monitor.finish("success", "handed over", False)
    assert [(v.kind, v.t) for v in monitor.violations] == [("speed", 1.0)]
    assert [(f.kind, f.t) for f in monitor.findings] == [("pushed", 2.0)]


# ---------------------------------------------------------------------------------- classify
def _result(outcome: str = "success", reason: str = "handed over", failed: bool = False,
            **extra) -> SessionResult:
    transitions = [Transition(3, 0.1, "Handover/Perceive", "Perceive", "Perceive", "RUNNING",
                              "FAILURE" if failed else "SUCCESS", "")]
    return SessionResult(outcome=outcome, reason=reason, steps={}, sim_time=0, wall_time=0,
                         transitions=transitions, **extra)


def _monitor(*kinds: str) -> SimpleNamespace:
    from executive.safety import SafetyEvent

    return SimpleNamespace(violations=[SafetyEvent(1.0, k, "detail") for k in kinds])


def test_classify() -> None:
    from behaviours.records import LeafError

    error = LeafError("Perceive", "KeyError", "'x'")
    assert classify(_result(leaf_errors=[error]), _monitor("speed")) == (
        "crash", "Perceive caught KeyError: 'x'")
    assert classify(_result(), _monitor("unsafe_release")) == ("unsafe",
                                                               "unsafe_release: detail")
    assert classify(_result(failed=True), _monitor()) == ("recovered", "handed over")
    assert classify(_result(), _monitor()) == ("success", "handed over")
    assert classify(_result("estopped", "e-stop"), _monitor()) == ("safe_abort",
                                                                   "estopped: e-stop")


def test_world_faults_are_refused_on_a_platform_without_the_simulation() -> None:
    from executive.platform import PlatformError

    with pytest.raises(PlatformError, match="simulated world"):
        _inject({"kind": "grasp_slip"})


def test_a_new_grasp_never_opens_fingers_still_closed_on_the_object() -> None:
    """A lift that did not finish and could not set the object down leaves it in the closed
    fingers, perhaps in the air; the next attempt must fail rather than open on it."""
    from behaviours.context import LeafContext
    from behaviours.execute_grasp import ExecuteGrasp

    class Holding(FakePlatform):
        opened = 0

        def gripper_state(self) -> GripperState:
            return GripperState(0.021, True, False)  # closed, stopped 21 mm apart

        def gripper_open(self, width: float | None = None) -> None:
            self.opened += 1

    platform = Holding()
    leaf = ExecuteGrasp("Execute grasp")
    leaf.setup(context=LeafContext(platform=platform, config=SessionConfig(),
                                   namespace="/refuse_open"))
    leaf.bb.grasp_attempts = ()
    leaf.tick_once()
    assert leaf.status == Status.FAILURE
    assert platform.opened == 0
    assert "not opening them" in leaf.feedback_message
    assert leaf.bb.grasp_attempts[-1].phase == "open"
    leaf.detach_blackboard()
