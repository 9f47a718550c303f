"""SessionRecorder: a short synthetic session recorded to .rrd and read back with Rerun's own
reader (rerun.chunk), plus the tree layout, the bounded executed path and input checks."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import rerun.chunk
import rerun.urdf
from scipy.spatial.transform import Rotation

from executive.config import SessionConfig
from executive.recording import (
    GRIPPER_OPEN,
    STATUS_COLORS,
    TREE_DX,
    TREE_DY,
    SessionRecorder,
    gripper_glyphs,
    tree_layout,
)
from executive.tree_shape import TreeShape, tree_shape
from motion.robot import ARM_JOINTS, URDF_PATH, RobotModel
from motion.trajectory import JointTrajectory, time_optimal
from perception.types import CameraIntrinsics, Grasp, HumanKeypoints, RGBDFrame
from trees.handover import create_tree

W, H = 640, 480


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def structure() -> TreeShape:
    return tree_shape(create_tree(SessionConfig()))


@pytest.fixture(scope="module")
def traj(robot: RobotModel) -> JointTrajectory:
    return time_optimal(np.stack([robot.observe, robot.home]), robot.v_max, robot.a_max)


def make_frame(robot: RobotModel, seed: int = 0) -> RGBDFrame:
    """A 640x480 frame from the observation pose: a textured table and a box on it."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    rgb = np.stack([u / W * 200 + 30, v / H * 150 + 50, np.full_like(u, 120)], axis=-1)
    rgb[200:280, 280:380] = (200, 60, 40)
    rgb = np.clip(rgb + rng.normal(0.0, 4.0, rgb.shape), 0, 255).astype(np.uint8)
    depth = (0.48 + 0.0003 * (v - H / 2)).astype(np.float32)
    depth[200:280, 280:380] = 0.42
    depth[:5, :5] = np.nan  # invalid pixels
    intr = CameraIntrinsics(615.0, 615.0, W / 2, H / 2, W, H)
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=intr,
                     T_world_camera=robot.fk(robot.observe, "camera_color_frame"), stamp=0.0)


def make_grasps(n: int, seed: int = 1) -> list[Grasp]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T[:3, 3] = [0.55, 0.0, 0.05] + rng.normal(0.0, 0.03, 3)
        out.append(Grasp(T_world_grasp=T, width=0.03, quality=float(rng.random())))
    return out


def keypoints() -> HumanKeypoints:
    return HumanKeypoints(shoulder=np.array([1.0, -0.2, 0.45]),
                          elbow=np.array([0.9, -0.25, 0.2]),
                          wrist=np.array([0.75, -0.2, 0.15]), stamp=0.0,
                          left_shoulder=np.array([1.0, 0.15, 0.45]),
                          head=np.array([1.0, -0.02, 0.7]))


def record_session(path: Path, robot: RobotModel, structure: TreeShape,
                   traj: JointTrajectory, ticks: int = 10) -> None:
    frame = make_frame(robot)
    grasps = make_grasps(12)
    mask_h = np.zeros((H, W), dtype=bool)
    mask_h[200:280, 280:330] = True
    mask_r = np.zeros((H, W), dtype=bool)
    mask_r[200:280, 330:380] = True
    cloud = np.random.default_rng(2).normal([0.55, 0.0, 0.04], 0.02, (500, 3))
    paths = structure.paths
    with SessionRecorder(path, robot) as rec:
        for i in range(ticks):
            t = i / 30.0
            rec.set_time(t, i)
            q, _ = traj.sample(t * 10.0)
            rec.log_camera(frame)
            rec.log_arm(q, gripper_width=0.085 - 0.005 * i)
            rec.log_executed(q)
            rec.log_wrench(np.array([0.1 * i, -0.2, 9.0]), np.array([0.0, 0.01 * i, 0.0]))
            rec.log_tree(structure, {paths[0]: "RUNNING", paths[1]: "RUNNING",
                                     paths[2]: "SUCCESS" if i > 2 else "RUNNING"})
            rec.log_person(keypoints() if i < 8 else None)
            if i == 2:
                rec.log_prompt(frame.rgb)
                rec.log_object(cloud)
                rec.log_regions(mask_h, mask_r, cloud[:200], cloud[200:])
                rec.log_grasps(grasps, human_idx=[0, 1, 2], robot_idx=[3, 4, 5, 6],
                               chosen=grasps[3], rejected=[grasps[4]])
                rec.log_trajectory("deliver", traj)


def read_rows(store: rerun.chunk.LazyStore, entity: str, component: str) -> list[tuple]:
    """(tick, value) of every row of ``component`` on ``entity`` (tick None when static),
    in tick order."""
    rows: list[tuple] = []
    for chunk in store.stream().filter(content=entity).to_chunks():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        values = batch.column(component).to_pylist()
        ticks = (batch.column("tick").to_pylist() if "tick" in batch.schema.names
                 else [None] * len(values))
        rows.extend(zip(ticks, values, strict=True))
    return sorted(rows, key=lambda r: -1 if r[0] is None else r[0])


@pytest.fixture(scope="module")
def session_file(tmp_path_factory: pytest.TempPathFactory, robot: RobotModel,
                 structure: TreeShape, traj: JointTrajectory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "session.rrd"
    record_session(path, robot, structure, traj)
    return path


def test_recording_has_every_entity_and_the_sim_time_timeline(session_file: Path) -> None:
    store = rerun.chunk.RrdReader(session_file).store()
    schema = store.schema()
    entities = set(schema.entity_paths())
    expected = {
        "/world/camera", "/world/camera/rgb", "/world/camera/depth", "/world/camera/regions",
        "/prompt", "/world/regions/human", "/world/regions/robot", "/world/object",
        "/world/grasps/candidates", "/world/grasps/human", "/world/grasps/robot",
        "/world/grasps/chosen", "/world/grasps/rejected", "/world/arm/joints",
        "/world/arm/mount", "/world/person/arm", "/world/person/keypoints",
        "/world/plans/deliver", "/world/executed/seg0000", "/world/wrench",
        "/wrench/force/x", "/wrench/force/y", "/wrench/force/z", "/wrench/torque/x",
        "/wrench/torque/y", "/wrench/torque/z", "/tree",
    }
    assert expected <= entities, sorted(expected - entities)
    assert any(e.startswith("/world/arm/gen3_gripper/visual_geometries/forearm_link")
               for e in entities)
    timelines = {str(c) for c in schema.index_columns()}
    assert any("sim_time" in t for t in timelines), timelines
    assert any("tick" in t for t in timelines), timelines

    def has(entity: str, component: str) -> bool:
        return schema.column_for(entity, component) is not None

    assert has("/world/camera", "Pinhole:image_from_camera")
    assert has("/world/camera", "Transform3D:translation")
    assert has("/world/camera/rgb", "EncodedImage:blob")  # JPEG, not raw pixels
    assert has("/world/camera/depth", "DepthImage:buffer")
    assert has("/world/camera/regions", "SegmentationImage:buffer")
    assert has("/prompt", "EncodedImage:blob")
    assert has("/world", "AnnotationContext:context")
    assert has("/world/regions/human", "Points3D:positions")
    assert has("/world/grasps/chosen", "LineStrips3D:strips")
    assert has("/world/plans/deliver", "LineStrips3D:strips")
    assert has("/wrench/force/z", "Scalars:scalars")
    assert has("/world/wrench", "Arrows3D:vectors")
    assert has("/tree", "GraphNodes:node_ids")
    assert has("/tree", "GraphNodes:positions")
    assert has("/tree", "GraphEdges:edges")


def test_ten_640x480_frames_stay_small(session_file: Path) -> None:
    # raw RGB alone would be 9.2 MB, float depth 12 MB
    assert session_file.stat().st_size < 2_000_000


def test_values_read_back(session_file: Path, structure: TreeShape) -> None:
    store = rerun.chunk.RrdReader(session_file).store()
    # scalars: one per tick, on the sim_time/tick timelines
    fz = read_rows(store, "/wrench/force/z", "Scalars:scalars")
    assert [t for t, _ in fz] == list(range(10))
    assert all(v == [9.0] for _, v in fz)
    # tree: node ids are the paths, labels the names; edges parent -> child
    ids = read_rows(store, "/tree", "GraphNodes:node_ids")
    assert ids[0][1] == structure.paths
    labels = read_rows(store, "/tree", "GraphNodes:labels")
    assert labels[0][1] == [n.name for n in structure]
    edges = read_rows(store, "/tree", "GraphEdges:edges")[0][1]
    assert len(edges) == len(structure) - 1
    # colours: logged at tick 0 and when node 2 turned SUCCESS at tick 3 only
    colors = read_rows(store, "/tree", "GraphNodes:colors")
    assert [t for t, _ in colors] == [0, 3]
    # the person is cleared at tick 8
    cleared = read_rows(store, "/world/person", "Clear:is_recursive")
    assert [t for t, _ in cleared] == [8]
    # grasp groups: 3 human, 4 robot, 5 others, 1 chosen, 1 rejected
    for name, n in (("human", 3), ("robot", 4), ("candidates", 5), ("chosen", 1),
                    ("rejected", 1)):
        strips = read_rows(store, f"/world/grasps/{name}", "LineStrips3D:strips")
        assert len(strips[-1][1]) == n, name
    # depth: uint16 millimetres, meter = 1000
    meter = read_rows(store, "/world/camera/depth", "DepthImage:meter")
    assert meter[0][1] == [1000.0]


def test_arm_uses_the_urdf_loader_and_our_fk_matches_rerun_joints(
        tmp_path: Path, robot: RobotModel) -> None:
    path = tmp_path / "arm.rrd"
    q = np.random.default_rng(3).uniform(-1.5, 1.5, 7)
    q[[1, 3, 5]] = np.clip(q[[1, 3, 5]], robot.q_lower[[1, 3, 5]] + 0.1,
                           robot.q_upper[[1, 3, 5]] - 0.1)
    with SessionRecorder(path, robot) as rec:
        rec.set_time(0.0, 0)
        rec.log_arm(q, gripper_width=0.04)
        rec.set_time(0.1, 1)
        rec.log_arm(q)  # unchanged: nothing logged
    store = rerun.chunk.RrdReader(path).store()
    # the loader's geometry is attached to the URDF's link frames
    frames: set[str] = set()
    for e in store.schema().entity_paths():
        if e.startswith("/world/arm/gen3_gripper/"):
            rows = read_rows(store, e, "CoordinateFrame:frame")
            frames.update(v[0] for _, v in rows)
    assert {"base_link", "forearm_link", "bracelet_link", "gripper_base_link",
            "finger_left_link"} <= frames
    for f in frames:
        robot.frame_id(f)  # every one is a frame of our model
    # base_link is tied to the world entity's frame
    mount = read_rows(store, "/world/arm/mount", "Transform3D:parent_frame")
    assert mount[0][1] == ["tf#/world"]
    assert read_rows(store, "/world/arm/mount", "Transform3D:child_frame")[0][1] == ["base_link"]

    child = read_rows(store, "/world/arm/joints", "Transform3D:child_frame")
    trans = read_rows(store, "/world/arm/joints", "Transform3D:translation")
    quat = read_rows(store, "/world/arm/joints", "Transform3D:quaternion")
    assert {t for t, _ in child} == {0}  # the second, unchanged call logged nothing
    logged = {c[1][0]: (np.array(tr[1][0]), np.array(qu[1][0]))
              for c, tr, qu in zip(child, trans, quat, strict=True)}
    assert len(logged) == 9  # 7 arm joints and 2 fingers
    urdf = rerun.urdf.UrdfTree.from_file_path(URDF_PATH)
    for i, name in enumerate(ARM_JOINTS):
        joint = urdf.get_joint_by_name(name)
        assert joint is not None
        ref = joint.compute_transform(float(q[i]), clamp=False)
        assert ref.translation is not None and ref.quaternion is not None
        t_ref = np.array(ref.translation.as_arrow_array().to_pylist()[0])
        q_ref = np.array(ref.quaternion.as_arrow_array().to_pylist()[0])
        t_got, q_got = logged[joint.child_link]
        np.testing.assert_allclose(t_got, t_ref, atol=1e-5)
        assert min(np.abs(q_got - q_ref).max(), np.abs(q_got + q_ref).max()) < 1e-5, name


def test_tree_layout_is_a_tidy_top_down_layout(structure: TreeShape) -> None:
    pos = tree_layout(structure)
    assert pos == tree_layout(structure)  # deterministic
    leaves = [n.path for n in structure if n.is_leaf]  # depth-first order
    assert [pos[p][0] for p in leaves] == [k * TREE_DX for k in range(len(leaves))]
    for n in structure:
        depth = n.path.count("/")
        assert pos[n.path][1] == depth * TREE_DY
        if n.children:
            xs = [pos[c][0] for c in n.children]
            assert pos[n.path][0] == pytest.approx((xs[0] + xs[-1]) / 2)
            assert xs == sorted(xs)
    root = structure.root.path
    assert structure.node(root).parent is None
    assert 0.0 < pos[root][0] < (len(leaves) - 1) * TREE_DX


def test_tree_colours_follow_status_and_accept_py_trees_status(
        tmp_path: Path, robot: RobotModel, structure: TreeShape) -> None:
    from py_trees.common import Status

    path = tmp_path / "tree.rrd"
    paths = structure.paths
    with SessionRecorder(path, robot) as rec:
        rec.set_time(0.0, 0)
        rec.log_tree(structure, {paths[0]: Status.RUNNING, paths[2]: Status.FAILURE,
                                 paths[3]: "SUCCESS"})
    store = rerun.chunk.RrdReader(path).store()
    colors = read_rows(store, "/tree", "GraphNodes:colors")[0][1]

    def packed(status: str) -> int:
        r, g, b = STATUS_COLORS[status]
        return (r << 24) | (g << 16) | (b << 8) | 255

    assert colors[0] == packed("RUNNING")
    assert colors[1] == packed("INVALID")
    assert colors[2] == packed("FAILURE")
    assert colors[3] == packed("SUCCESS")


def test_executed_path_is_bounded_and_skips_standstill(tmp_path: Path,
                                                       robot: RobotModel) -> None:
    with SessionRecorder(tmp_path / "exec.rrd", robot) as rec:
        rec.executed_segment = 50
        rec.executed_max_points = 200
        q = robot.observe.copy()
        for i in range(1000):
            q[0] = robot.observe[0] + 0.002 * i  # ~1 mm of tool travel per step or more
            rec.set_time(i / 30.0, i)
            rec.log_executed(q)
        assert rec._exec_closed_points <= 200
        assert len(rec._exec_current) <= 50
        shown = rec._exec_closed_points + len(rec._exec_current)
        n_before = rec._exec_index, len(rec._exec_current)
        for _ in range(10):
            rec.log_executed(q)  # standing still: nothing appended
        assert (rec._exec_index, len(rec._exec_current)) == n_before
        assert shown <= 250


def test_two_recorders_coexist_without_the_global_recording(
        tmp_path: Path, robot: RobotModel) -> None:
    a = SessionRecorder(tmp_path / "a.rrd", robot, application_id="handover_a")
    b = SessionRecorder(tmp_path / "b.rrd", robot, application_id="handover_b")
    a.set_time(0.0, 0)
    b.set_time(0.0, 0)
    a.log_object(np.zeros((3, 3)))
    b.log_person(keypoints())
    a.close()
    b.close()
    a.close()  # idempotent
    assert rr.get_global_data_recording() is None
    ea = set(rerun.chunk.RrdReader(tmp_path / "a.rrd").store().schema().entity_paths())
    eb = set(rerun.chunk.RrdReader(tmp_path / "b.rrd").store().schema().entity_paths())
    assert "/world/object" in ea and "/world/object" not in eb
    assert "/world/person/arm" in eb and "/world/person/arm" not in ea
    with pytest.raises(RuntimeError, match="closed"):
        a.log_object(np.zeros((3, 3)))


def test_gripper_glyph_shape() -> None:
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.3]
    g = gripper_glyphs(T[None])
    assert g.shape == (1, 7, 3)
    # fingertips +-42.5 mm along x at the grasp point, the stem behind along -z
    np.testing.assert_allclose(g[0, 0], [0.1 - GRIPPER_OPEN / 2, 0.2, 0.3])
    np.testing.assert_allclose(g[0, -1], [0.1 + GRIPPER_OPEN / 2, 0.2, 0.3])
    assert g[0, 3, 2] < g[0, 2, 2] < 0.3


def test_per_tick_methods_are_cheap_enough_for_30_hz(
        tmp_path: Path, robot: RobotModel, structure: TreeShape) -> None:
    paths = structure.paths
    rng = np.random.default_rng(4)
    with SessionRecorder(tmp_path / "timing.rrd", robot) as rec:
        t0 = time.perf_counter()
        for i in range(300):
            rec.set_time(i / 30.0, i)
            q = robot.observe + 0.002 * i  # every joint moves: all logged, path appended
            rec.log_arm(q)
            rec.log_tree(structure, {paths[0]: "RUNNING", paths[1 + i // 60]: "RUNNING"})
            rec.log_executed(q)
            rec.log_wrench(rng.normal(size=3), rng.normal(size=3))
        per_tick = (time.perf_counter() - t0) / 300
    print(f"log_arm + log_tree + log_executed + log_wrench: {per_tick * 1e3:.2f} ms per tick")
    assert per_tick < 10e-3  # a third of a 30 Hz period, with room for a slow CI machine


def bad_frame(robot: RobotModel, **changes: object) -> RGBDFrame:
    f = make_frame(robot)
    for k, v in changes.items():
        setattr(f, k, v)
    return f


def test_bad_inputs_raise_value_error(tmp_path: Path, robot: RobotModel,
                                      structure: TreeShape, traj: JointTrajectory) -> None:
    grasps = make_grasps(3)
    nan_pose = np.full((4, 4), np.nan)
    with SessionRecorder(tmp_path / "bad.rrd", robot) as rec:
        rec.log_camera(make_frame(robot))
        cases = [
            lambda: rec.set_time(float("nan"), 0),
            lambda: rec.set_time(0.0, -1),
            lambda: rec.set_time(0.0, 1.5),  # type: ignore[arg-type]
            lambda: rec.log_arm(np.zeros(6)),
            lambda: rec.log_arm(np.full(7, np.nan)),
            lambda: rec.log_arm(robot.observe, gripper_width=0.5),
            lambda: rec.log_executed(np.array([0.0] * 6 + [np.inf])),
            lambda: rec.log_camera(bad_frame(robot, rgb=np.zeros((H, W), np.uint8))),
            lambda: rec.log_camera(bad_frame(robot, rgb=np.zeros((H, W, 3), np.float32))),
            lambda: rec.log_camera(bad_frame(robot, depth=np.zeros((10, 10), np.float32))),
            lambda: rec.log_camera(bad_frame(robot, T_world_camera=nan_pose)),
            lambda: rec.log_camera(bad_frame(
                robot, intrinsics=CameraIntrinsics(615.0, 615.0, 160.0, 120.0, 320, 240))),
            lambda: rec.log_prompt(np.zeros((10, 10, 4), np.uint8)),
            lambda: rec.log_regions(np.zeros((H, W), bool), np.zeros((H, W - 1), bool),
                                    np.zeros((0, 3)), np.zeros((0, 3))),
            lambda: rec.log_regions(np.zeros((10, 10), bool), np.zeros((10, 10), bool),
                                    np.zeros((0, 3)), np.zeros((0, 3))),  # not the camera's
            lambda: rec.log_regions(np.zeros((H, W), np.uint8), np.zeros((H, W), bool),
                                    np.zeros((0, 3)), np.zeros((0, 3))),
            lambda: rec.log_regions(np.zeros((H, W), bool), np.zeros((H, W), bool),
                                    np.full((4, 3), np.nan), np.zeros((0, 3))),
            lambda: rec.log_object(np.zeros((5, 2))),
            lambda: rec.log_object(np.array([[0.0, np.nan, 0.0]])),
            lambda: rec.log_grasps(grasps, [0, 3], [1], None, []),
            lambda: rec.log_grasps(grasps, [0], [1], Grasp(nan_pose, 0.02), []),
            lambda: rec.log_grasps(grasps, [True], [1], None, []),  # type: ignore[list-item]
            lambda: rec.log_person(HumanKeypoints(np.zeros(3), np.array([np.nan, 0, 0]),
                                                  np.zeros(3), 0.0)),
            lambda: rec.log_person(HumanKeypoints(np.zeros(2), np.zeros(3), np.zeros(3), 0.0)),
            lambda: rec.log_trajectory("a/b", traj),
            lambda: rec.log_trajectory("", traj),
            lambda: rec.log_trajectory("x", np.zeros((3, 7))),  # type: ignore[arg-type]
            lambda: rec.log_wrench(np.zeros(2), np.zeros(3)),
            lambda: rec.log_wrench(np.zeros(3), np.array([0.0, np.nan, 0.0])),
            lambda: rec.log_tree(structure, {structure.root.path: "DONE"}),
            lambda: rec.log_tree(structure, {"Nowhere/node": "RUNNING"}),
            lambda: rec.log_tree(structure.to_json(), {}),  # type: ignore[arg-type]
            lambda: rec.log_tree("tree", {}),  # type: ignore[arg-type]
        ]
        for i, case in enumerate(cases):
            with pytest.raises(ValueError):
                case()
                pytest.fail(f"case {i} did not raise")
        # the recorder still works after rejected input
        rec.log_tree(structure, {})
        rec.log_grasps(grasps, [], [], None, [])
    with pytest.raises(ValueError):
        SessionRecorder(tmp_path / "q.rrd", robot, jpeg_quality=0)


def test_a_recording_can_also_be_served_for_the_web_viewer(robot: RobotModel,
                                                           tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    path = tmp_path / "live.rrd"
    with SessionRecorder(path, robot, serve=("127.0.0.1", port)) as rec:
        rec.set_time(0.0, 0)
        rec.log_arm(robot.observe)
        deadline = time.monotonic() + 10
        while True:  # the gRPC server listens on the loopback only
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the recording's gRPC server is not up"
                time.sleep(0.1)
    assert path.stat().st_size > 1000  # the file is written as well
