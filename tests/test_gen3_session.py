"""Sessions on the real cell (executive/gen3/session.py) and ``handover run --platform gen3``.

No kortex_api, RealSense or pose model is needed: the CLI tests fake the vendor packages'
loaders, and the session tests drive the Gen3 platform against the in-memory Kortex stand-in
(tests/kortex_standin.py) with a wrist camera that renders the pybullet world.
"""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import time
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError
from typer.testing import CliRunner

from executive.cli import app
from executive.config import SessionConfig
from executive.gen3.config import Gen3Config
from executive.gen3.kortex import INSTALL_STEPS, KORTEX_WHEEL
from executive.gen3.session import HardwareConfig, gen3_session, run_gen3
from executive.platform import PlatformError
from motion.robot import RobotModel
from perception.types import HumanKeypoints, RGBDFrame
from tests.kortex_standin import StandinKortex

ROOT = Path(__file__).resolve().parent.parent
ROBOT = RobotModel()
CALIBRATION = """\
parent_frame: end_effector_link
child_frame: camera_color_optical_frame
translation_m: [0.0, -0.055, 0.02]
rotation:
  quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
"""
_BOX = re.compile(r"[\u2500-\u257f]")  # the rule and corner characters of rich's panels


def _flat(text: str) -> str:
    """Console output without panel borders and line breaks (rich wraps to the terminal)."""
    return " ".join(_BOX.sub(" ", text).split())


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    calibration = tmp_path / "T_endeffector_camera.yaml"
    calibration.write_text(CALIBRATION)
    pose = tmp_path / "pose_landmarker.task"
    pose.write_bytes(b"not a real model: never loaded by these tests")
    return {"calibration": calibration, "pose": pose}


def _hide_kortex(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every import of kortex_api fail, whether or not the wheel is installed."""
    for name in list(sys.modules):
        if name == "kortex_api" or name.startswith("kortex_api."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "kortex_api", None)


@pytest.fixture
def fake_kortex(monkeypatch: pytest.MonkeyPatch) -> None:
    """kortex_api importable as far as the CLI's check goes (the CLI looks ``load_kortex`` up in
    executive.gen3.kortex when it runs); the arm itself must never be reached."""
    monkeypatch.setattr("executive.gen3.kortex.load_kortex", lambda: types.SimpleNamespace())

    def no_arm(*args: object, **kwargs: object) -> None:
        raise AssertionError("a usage check let the CLI go on to the arm")

    monkeypatch.setattr("executive.gen3.session.run_gen3", no_arm)


@pytest.fixture
def fake_vendor(fake_kortex: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """kortex_api and pyrealsense2 both importable, as far as the CLI's checks go."""
    monkeypatch.setattr("perception.realsense.load_pyrealsense2",
                        lambda: types.ModuleType("pyrealsense2"))


def _invoke(*args: str) -> Any:
    result = CliRunner().invoke(app, ["run", "--platform", "gen3", "--object", "mug", *args])
    # a typer.Exit / usage error is a SystemExit; anything else escaped as a traceback
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        result.exception
    assert "Traceback" not in result.output
    return result


# ==================================================================== the CLI
def test_without_kortex_the_cli_prints_the_install_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    _hide_kortex(monkeypatch)
    result = _invoke("--robot-ip", "127.0.0.1")
    assert result.exit_code == 1
    err = result.stderr
    assert INSTALL_STEPS in err  # printed whole, not wrapped
    for words in (KORTEX_WHEEL, "pip install", "protobuf", "docs/hardware.md"):
        assert words in err


def _kortex_hider(tmp_path: Path) -> Path:
    """A folder whose ``kortex_api`` package fails to import: put first on PYTHONPATH, it hides
    a real installation from a child process."""
    package = tmp_path / "hide" / "kortex_api"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text(
        'raise ImportError("kortex_api is hidden by the test")\n')
    return package.parent


@pytest.mark.parametrize("how", ["module", "script"])
def test_without_kortex_a_real_process_exits_with_the_steps_and_no_traceback(
        how: str, tmp_path: Path) -> None:
    if how == "module":
        command = [sys.executable, "-m", "executive.cli"]
    else:
        script = Path(sys.executable).with_name("handover")
        if not script.is_file():
            pytest.skip("the handover console script is not installed next to this python")
        command = [str(script)]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(_kortex_hider(tmp_path)), str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.run([*command, "run", "--platform", "gen3", "--robot-ip", "127.0.0.1",
                           "--object", "mug"], capture_output=True, text=True, timeout=120,
                          cwd=ROOT, env=env)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    for words in (KORTEX_WHEEL, "pip install", "protobuf==3.20.3", "docs/hardware.md",
                  "hidden by the test"):
        assert words in proc.stderr, proc.stderr


def test_with_kortex_but_no_pyrealsense2_the_cli_says_how_to_install_it(
        fake_kortex: None, files: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    result = _invoke("--camera-calibration", str(files["calibration"]),
                     "--pose-model", str(files["pose"]))
    assert result.exit_code == 1
    err = _flat(result.stderr)
    assert "pyrealsense2" in err and "pip install pyrealsense2" in err
    assert KORTEX_WHEEL not in err


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda f: ["--pose-model", f["pose"]], ["--camera-calibration", "is required"]),
        (lambda f: ["--camera-calibration", f["calibration"]], ["--pose-model", "is required"]),
        (lambda f: ["--camera-calibration", f["calibration"], "--pose-model", f["weights.pt"]],
         ["pose_model", ".task", ".onnx"]),
        (lambda f: ["--camera-calibration", f["calibration"], "--pose-model",
                    f["calibration"].with_name("missing.task")], ["pose_model", "is not a file"]),
        (lambda f: ["--camera-calibration", f["calibration"].with_name("missing.yaml"),
                    "--pose-model", f["pose"]], ["camera_calibration", "is not a file"]),
        (lambda f: ["--camera-calibration", f["inverted.yaml"], "--pose-model", f["pose"]],
         ["camera_calibration", "parent_frame", "inverted"]),
        (lambda f: ["--camera-calibration", f["calibration"], "--pose-model", f["pose"],
                    "--detector-model", f["pose"]], ["detector_model", "is not a folder"]),
        (lambda f: ["--camera-calibration", f["calibration"], "--pose-model", f["pose"],
                    "--camera-serial", ""], ["camera_serial", "at least 1 character"]),
        (lambda f: ["--camera-calibration", f["calibration"], "--pose-model", f["pose"],
                    "--faults", f["faults.yaml"]], ["--faults", "simulation only"]),
        (lambda f: ["--camera-calibration", f["calibration"], "--pose-model", f["pose"],
                    "--objects", f["calibration"].parent], ["--objects", "simulation only"]),
        (lambda f: ["--camera-calibration", f["calibration"], "--pose-model", f["pose"],
                    "--gui"], ["--gui", "simulation only"]),
        (lambda f: ["--camera-calibration", f["calibration"], "--pose-model", f["pose"],
                    "--robot-ip", "999.1.1.1"], ["robot_ip", "999.1.1.1", "IPv4"]),
    ],
    ids=["no-calibration", "no-pose-model", "pose-suffix", "pose-missing",
         "calibration-missing", "calibration-inverted", "detector-not-a-folder", "serial-empty",
         "faults", "objects", "gui", "robot-ip"],
)
def test_gen3_usage_errors_exit_2_naming_the_option(fake_vendor: None, files: dict[str, Path],
                                                   edit, words) -> None:  # type: ignore[no-untyped-def]
    (files["calibration"].parent / "weights.pt").write_bytes(b"x")
    (files["calibration"].parent / "faults.yaml").write_text("faults: []\n")
    (files["calibration"].parent / "inverted.yaml").write_text(
        CALIBRATION.replace("parent_frame: end_effector_link",
                            "parent_frame: camera_color_optical_frame")
        .replace("child_frame: camera_color_optical_frame", "child_frame: end_effector_link"))
    paths = {**files, **{name: files["calibration"].parent / name
                         for name in ("weights.pt", "faults.yaml", "inverted.yaml")}}
    result = _invoke(*map(str, edit(paths)))
    assert result.exit_code == 2, result.output
    text = _flat(result.output)
    for w in words:
        assert w in text, text


# ==================================================================== HardwareConfig
def test_hardware_config_defaults(files: dict[str, Path]) -> None:
    hw = HardwareConfig(camera_calibration=files["calibration"], pose_model=files["pose"])
    assert hw.robot == Gen3Config() and hw.robot.speed_scale == 0.3
    assert hw.table_top == 0.0 and hw.camera_serial is None
    assert hw.detector_model is None and hw.segmenter_model is None
    onnx = files["pose"].with_name("movenet.ONNX")  # the suffix in any case
    onnx.write_bytes(b"x")
    assert HardwareConfig(camera_calibration=files["calibration"], pose_model=onnx,
                          detector_model=onnx.parent, segmenter_model=onnx.parent,
                          table_top=-1.0).pose_model == onnx
    with pytest.raises(ValidationError):
        hw.table_top = 0.5  # type: ignore[misc]  # frozen


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"camera_calibration": Path("/no/such/calibration.yaml")},
         ["camera_calibration", "is not a file"]),
        ({"camera_calibration": "folder"}, ["camera_calibration", "is not a file"]),
        ({"pose_model": Path("/no/such/model.task")}, ["pose_model", "is not a file"]),
        ({"pose_model": "calibration"}, ["pose_model", ".task file or an .onnx"]),
        ({"detector_model": "calibration"}, ["detector_model", "is not a folder"]),
        ({"segmenter_model": Path("/no/such/sam")}, ["segmenter_model", "is not a folder"]),
        ({"table_top": 1.5}, ["table_top", "less than or equal to 1"]),
        ({"table_top": -1.01}, ["table_top", "greater than or equal to -1"]),
        ({"calibration_file": "x"}, ["calibration_file", "Extra inputs"]),
        ({"camera_calibration": "far.yaml"}, ["camera_calibration", "translation_m", "0.5 m"]),
        ({"camera_calibration": "calibration.txt"}, ["camera_calibration", ".json, .yaml"]),
    ],
)
def test_hardware_config_refuses_unusable_files_and_values(
        files: dict[str, Path], change: dict[str, object], words: list[str]) -> None:
    folder = files["calibration"].parent
    (folder / "far.yaml").write_text(CALIBRATION.replace("[0.0, -0.055, 0.02]", "[0, 0, 55]"))
    (folder / "calibration.txt").write_text(CALIBRATION)
    named = {"folder": folder, "calibration": files["calibration"],
             "far.yaml": folder / "far.yaml", "calibration.txt": folder / "calibration.txt"}
    given: dict[str, object] = {"camera_calibration": files["calibration"],
                                "pose_model": files["pose"]}
    given.update({key: named.get(value, value) if isinstance(value, str) else value
                  for key, value in change.items()})
    with pytest.raises(ValidationError) as info:
        HardwareConfig(**given)  # type: ignore[arg-type]
    for w in words:
        assert w in str(info.value), str(info.value)


# ==================================================================== opening and closing
class FakeRealSense:
    """Stands in for perception.realsense.RealSenseCamera in gen3_session."""

    def __init__(self, options: Any, events: list[str]) -> None:
        self.options = options
        self.events = events
        self.T_endeffector_camera = np.eye(4)
        self.started = self.stopped = False

    def start(self) -> None:
        self.events.append("camera start")
        self.started = True

    def stop(self) -> None:
        self.events.append("camera stop")
        self.stopped = True


class NoPeople:
    def people(self, frame: RGBDFrame) -> list[HumanKeypoints]:
        return []


@pytest.fixture
def opened(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[StandinKortex, list[FakeRealSense],
                                                           list[str]]]:
    """A stand-in arm whose connection attempts are logged next to the camera's life cycle,
    and the RealSense gen3_session opens replaced by a fake that records it."""
    events: list[str] = []
    cameras: list[FakeRealSense] = []

    def make(options: Any) -> FakeRealSense:
        cameras.append(FakeRealSense(options, events))
        return cameras[-1]

    monkeypatch.setattr("perception.realsense.RealSenseCamera", make)
    k = StandinKortex(q0=ROBOT.observe)
    record = k.record

    def logged(name: str, payload: Any = None) -> None:
        if name in ("connect", "CloseSession", "disconnect"):
            events.append(f"arm {name}")
        record(name, payload)

    k.record = logged  # type: ignore[method-assign]
    yield k, cameras, events


def test_run_gen3_closes_the_arm_and_stops_the_camera_when_the_run_raises(
        files: dict[str, Path], opened, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    k, cameras, events = opened
    hw = HardwareConfig(camera_calibration=files["calibration"], pose_model=files["pose"],
                        camera_serial="123456789012")

    def explode(self: Any, on_tick: Any = None) -> Any:
        raise RuntimeError("the tree blew up")

    monkeypatch.setattr("executive.session.Session.run", explode)
    with pytest.raises(RuntimeError, match="blew up"):
        run_gen3(SessionConfig(object="mug", grounder="geometric"), hw, kortex=k,
                 people=NoPeople(), detect=lambda frame, name: np.zeros((1, 1), bool))
    [camera] = cameras
    assert camera.options.calibration == files["calibration"]
    assert camera.options.serial == "123456789012"
    # the camera opened before the arm was touched, and everything was released
    assert events.index("camera start") < events.index("arm connect")
    assert camera.stopped and k.sessions_closed == 1 and k.disconnects >= 1
    assert k.unsubscribed == k.subscriptions == 1


def test_run_gen3_returns_the_result_and_closes_on_success(
        files: dict[str, Path], opened, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    k, cameras, _ = opened
    hw = HardwareConfig(camera_calibration=files["calibration"], pose_model=files["pose"])
    seen: list[Any] = []

    def finish(self: Any, on_tick: Any = None) -> str:
        seen.append(self)
        return "the result"

    monkeypatch.setattr("executive.session.Session.run", finish)
    assert run_gen3(SessionConfig(object="mug"), hw, kortex=k, people=NoPeople()) == \
        "the result"
    [session] = seen
    assert session.lockstep is False and session.owned == cameras
    assert cameras[0].stopped and k.sessions_closed == 1


def test_an_unreachable_arm_stops_the_camera_opened_for_it(files: dict[str, Path],
                                                           opened) -> None:  # type: ignore[no-untyped-def]
    k, cameras, events = opened
    k.refuse_connections = 1
    hw = HardwareConfig(camera_calibration=files["calibration"], pose_model=files["pose"])
    with pytest.raises(PlatformError, match="cannot connect to the Gen3 at 192.168.1.10"):
        gen3_session(SessionConfig(object="mug"), hw, kortex=k, people=NoPeople())
    assert events == ["camera start", "arm connect", "arm disconnect", "camera stop"]
    assert cameras[0].stopped


def test_a_session_that_cannot_be_built_closes_the_arm_and_the_camera(
        files: dict[str, Path], opened, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    k, cameras, _ = opened

    def broken(*args: object, **kwargs: object) -> None:
        raise ValueError("no tree today")

    monkeypatch.setattr("executive.session.Session", broken)
    hw = HardwareConfig(camera_calibration=files["calibration"], pose_model=files["pose"])
    with pytest.raises(ValueError, match="no tree today"):
        gen3_session(SessionConfig(object="mug"), hw, kortex=k, people=NoPeople())
    assert k.sessions_closed == 1 and cameras[0].stopped


# ==================================================================== one tree, two platforms
class SimCamera:
    """A wrist camera looking at the pybullet world from where the Gen3 platform will say it
    is: fk of the stand-in arm's joint angles. Frames carry no segmentation or part labels."""

    def __init__(self, world: Any, arm: Any) -> None:
        self.world = world
        self.arm = arm
        q = ROBOT.observe
        self.T_endeffector_camera = np.linalg.inv(ROBOT.fk(q, "end_effector_link")) @ \
            ROBOT.fk(q, "camera_color_frame")
        self.poses: list[np.ndarray] = []

    def read(self) -> tuple[np.ndarray, np.ndarray, Any, float]:
        T = ROBOT.fk(self.arm.q_rad(), "camera_color_frame")  # noqa: N806
        frame = self.world.render(T)
        self.poses.append(T)
        return frame.rgb, frame.depth, frame.intrinsics, time.monotonic()


class SimPeople:
    """The simulated person's keypoints, stamped with the frame they are 'seen' in."""

    def __init__(self, world: Any) -> None:
        self.world = world
        self.frames: list[RGBDFrame] = []

    def people(self, frame: RGBDFrame) -> list[HumanKeypoints]:
        self.frames.append(frame)
        return [dataclasses.replace(p, stamp=frame.stamp) for p in self.world.people()]


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


@pytest.mark.integration
def test_the_simulation_tree_file_runs_on_the_gen3_platform_to_its_first_motion(
        monkeypatch: pytest.MonkeyPatch, files: dict[str, Path]) -> None:
    import perception.real_detection as real_detection
    import trees.handover as handover
    from executive.gen3.platform import Gen3Platform
    from executive.sim.session import simulated_session

    loaded: list[Path] = []
    load_tree = handover.load_tree

    def spy_load(path: Path, *args: Any, **kwargs: Any) -> Any:
        loaded.append(Path(path))
        return load_tree(path, *args, **kwargs)

    detections: list[tuple[str, np.ndarray]] = []
    detect_real = real_detection.detect_object_real

    def spy_detect(frame: RGBDFrame, name: str, *args: Any) -> np.ndarray:
        mask = detect_real(frame, name, *args)
        detections.append((name, mask))
        return mask

    monkeypatch.setattr(handover, "load_tree", spy_load)
    monkeypatch.setattr(real_detection, "detect_object_real", spy_detect)
    config = SessionConfig(object="mug", grounder="geometric")
    hw = HardwareConfig(camera_calibration=files["calibration"], pose_model=files["pose"])

    simulated = simulated_session(config)
    # the simulated session's world, PyBulletPlatform(SimConfig(), "mug", 0, 0,
    # q_start=observe), is what the Gen3's camera sees; it is never stepped
    world: Any = simulated.platform
    session = None
    try:
        sim_structure = simulated.structure
        k = StandinKortex(q0=ROBOT.observe)  # the arm at the observation pose, wall clock
        camera, people = SimCamera(world, k.arm), SimPeople(world)
        session = gen3_session(config, hw, kortex=k, camera=camera, people=people)
        assert isinstance(session.platform, Gen3Platform) and session.lockstep is False
        deadline = time.monotonic() + 60.0
        running = True
        while running and not k.payloads("PlayPreComputedJointTrajectory"):
            assert time.monotonic() < deadline, f"no motion in 60 s: {session.current_step()}"
            running = session.tick_once()
        records = {name: (r.status, r.message) for name, r in session.records.items()}
        assert running, f"the tree ended before any motion: {records}"

        # the same file, the same tree
        assert loaded == [handover.TREE_FILE, handover.TREE_FILE]
        assert session.structure == sim_structure

        # Perceive: the depth-only tabletop detector on a frame with no labels
        assert session.records["Perceive"].status == "SUCCESS", records
        assert detections and detections[0][0] == "mug"
        frame = session.value("frame")
        assert frame.segmentation is None and frame.part_labels is None
        assert np.allclose(frame.T_world_camera, camera.poses[-1], atol=1e-9)
        truth = world.render(frame.T_world_camera)
        on_mug = truth.segmentation == world.object.body_id
        mask = session.value("observation").mask
        assert (mask & on_mug).sum() / (mask | on_mug).sum() > 0.8
        assert people.frames, "the people source was never asked"

        regions, ranking = session.value("regions"), session.value("ranking")
        assert regions.cells.grounder == "geometric"
        assert len(regions.pc_human) and len(regions.pc_robot)
        assert ranking.grasps

        # the first motion: the planned move to the pre-grasp, in degrees, every 1 ms, from
        # the configuration the arm reported
        [msg] = k.payloads("PlayPreComputedJointTrajectory")
        els = msg.trajectory_elements
        times = np.array([e.time_from_start for e in els])
        angles = np.array([list(e.joint_angles) for e in els])
        speeds = np.array([list(e.joint_speeds) for e in els])
        assert times[0] == 0.0 and np.allclose(np.diff(times), 0.001)
        measured = ROBOT.wrap(ROBOT.observe)
        assert np.allclose(angles[0], np.degrees(measured), atol=1e-6)
        plan = session.value("grasp_plan").to_pre
        assert np.allclose(plan.positions[0], measured, atol=1e-9)
        scale = hw.robot.speed_scale
        assert abs(times[-1] - plan.duration / scale) < 0.0011
        for j in (len(els) // 3, len(els) - 1):
            q, qd = plan.sample(scale * times[j])
            assert np.allclose(_wrap_deg(angles[j] - np.degrees(q)), 0.0, atol=1e-3)
            assert np.allclose(speeds[j], scale * np.degrees(qd), atol=0.05)
        assert np.max(np.abs(speeds)) > 1.0  # deg/s: it does move
        events = [n.action_event for n in k.arm.notifications]
        assert k.Base_pb2.ACTION_START in events and k.Base_pb2.ACTION_ABORT not in events
        assert k.arm.play is not None, "the stand-in is not playing it"
    finally:
        if session is not None:
            session.workers.wait(timeout=30.0)
            session.close()
            session.platform.close()
        simulated.close()
        world.close()
