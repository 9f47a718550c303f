"""A Rerun recording (.rrd) of one handover session, on the simulation-time timeline.

`SessionRecorder` owns one `rerun.RecordingStream` (never the global one, so two recorders can
write two files side by side) whose only sink is the .rrd file, plus a spawned viewer when asked.
Every value is logged at the time last given to `SessionRecorder.set_time`: the duration
timeline ``sim_time`` [s] and the sequence ``tick``.

Entity tree (world = robot base frame, z up, metres)::

    world                      ViewCoordinates (right-handed, z up); AnnotationContext of the
                               region classes (1 human, 2 robot)
    world/camera               Transform3D T_world_camera + Pinhole (optical frame, RDF)
    world/camera/rgb           JPEG image
    world/camera/depth         DepthImage, uint16 millimetres (meter = 1000), 0 = no depth
    world/camera/regions       SegmentationImage of the region masks
    prompt                     JPEG of the visual prompt
    world/regions/human|robot  Points3D of PC_human (orange) and PC_robot (blue)
    world/object               Points3D of the object's cloud
    world/grasps/candidates|human|robot|rejected|chosen
                               gripper glyphs (LineStrips3D): grey, orange, blue, red, green
    world/arm/gen3_gripper/... the robot, loaded by Rerun's URDF loader (see below)
    world/arm/joints           Transform3D of each moving joint (named frames)
    world/person/arm|keypoints shoulder-elbow-wrist strip and points
    world/plans/<name>         planned tool path (LineStrips3D)
    world/executed/segNNNN     executed tool path, in segments of at most 200 points
    world/wrench               Arrows3D of the wrist force at the tool, 1 cm per newton
    wrench/force/x|y|z, wrench/torque/x|y|z    Scalars
    tree                       GraphNodes + GraphEdges of the behaviour tree

How the arm is drawn
--------------------
Rerun 0.41 loads the URDF itself: `RecordingStream.log_file_from_path` with the built-in URDF
data loader runs in-process, needs no network or viewer, and writes into a file recording (the
loader's threads are joined by `flush`, which the constructor calls). It logs every link's
primitive shapes (visual and collision, here the same boxes and cylinders) under
``world/arm/gen3_gripper``, each attached to a named transform frame called after its link
(``CoordinateFrame``), and the joints' zero-angle transforms as static Transform3Ds between
those frames on ``/tf_static``. That is Rerun's documented way to show a URDF
(rerun.io/docs/howto/urdf and the animated_urdf example); it was chosen over drawing the shapes
ourselves because it keeps the drawing exactly the URDF's, materials included, with no geometry
parsing here. Two things are added to it:

- the loader's root frame ``base_link`` is tied to the ``world`` entity's implicit frame
  (``tf#/world``) by one static identity Transform3D, so the arm shares the frame of everything
  else (the world frame is the robot base frame);
- `log_arm` logs, on ``world/arm/joints``, the transform of each of the seven arm joints
  (parent link -> child link) computed with Pinocchio forward kinematics of our `RobotModel`
  (the model the planners use), and the two finger joints from the gripper opening when given.
  Nothing is logged while the arm stands still, so a resting arm costs nothing.

What could not be checked here (no viewer runs in the tests) is the picture itself: the tests
read the file back and check the loader's entities, the link frames and that the joint
transforms equal those of Rerun's own URDF joint model (``rerun.urdf``), but not the rendering.

Sizes and costs
---------------
Images are JPEG-compressed: a raw 640x480 frame is 0.9 MB, a simulated one as JPEG (quality
80) about 2 kB. Depth is stored as uint16 millimetres, which the file's compression brings to
about 8 kB per simulated frame and 250 kB per noisy synthetic one; float32 metres took 51 kB
and 1.2 MB (millimetres are plenty for viewing). The recording's fixed part (the URDF's shapes)
is about 0.2 MB. The executed path is appended only when the tool has moved at least 1 mm and
is logged in segments, so one tick logs at most 200 points, not the whole history. Tree colours
are logged only when a status changed, a cleared person only once. The per-tick methods
(`log_arm`, `log_tree`, `log_executed`, `log_wrench`) took 1.5-2.3 ms together per tick with
every joint moving (300 ticks, measured by the tests); `log_camera` about 6 ms with depth, 2 ms
without.

A recorder is not thread-safe; it keeps its own Pinocchio data, so it never touches the model's
shared ``pin_data`` that planners in worker threads use.

One module over 500 lines: one recorder, a method per entity of the tree above, each
validating its own input; the entity layout is kept in one place so the tree above stays true.
"""

from __future__ import annotations

import math
import numbers
import re
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pinocchio as pin
import rerun as rr
import rerun.urdf

from executive.tree_shape import TreeShape
from motion.robot import ARM_JOINTS, FINGER_JOINTS, FINGER_STROKE, URDF_PATH, RobotModel
from motion.trajectory import JointTrajectory
from perception.types import Grasp, HumanKeypoints, RGBDFrame
from perception.validation import as_points, as_pose, as_vector, check_finite
from perception.visual_prompt import VisualPrompt

ARM_ENTITY = "world/arm"
JOINTS_ENTITY = "world/arm/joints"
WORLD_FRAME = "tf#/world"
"""Rerun's implicit transform frame of the ``world`` entity."""

STATUSES = ("INVALID", "RUNNING", "SUCCESS", "FAILURE")
STATUS_COLORS: dict[str, tuple[int, int, int]] = {
    "INVALID": (150, 150, 150),
    "RUNNING": (40, 110, 230),
    "SUCCESS": (40, 170, 70),
    "FAILURE": (220, 45, 45),
}

HUMAN_COLOR = (255, 140, 0)
ROBOT_COLOR = (30, 144, 255)
CHOSEN_COLOR = (30, 200, 60)
REJECTED_COLOR = (220, 30, 50)
CANDIDATE_COLOR = (170, 170, 170)
OBJECT_COLOR = (230, 220, 120)
PERSON_COLOR = (200, 90, 200)
EXECUTED_COLOR = (250, 250, 250)
FORCE_COLOR = (255, 60, 60)
PLAN_COLORS = ((0, 200, 200), (200, 200, 0), (160, 100, 255), (255, 120, 180), (120, 220, 120))
AXIS_COLORS = ((220, 50, 50), (50, 170, 50), (50, 90, 220))

GRIPPER_OPEN = 0.085
"""Opening of the drawn gripper glyphs [m] (the gripper's stroke)."""
FINGER_LENGTH = 0.05
STEM_LENGTH = 0.04
FORCE_SCALE = 0.01
"""Length of the force arrow per newton [m/N]."""

TREE_DX = 180.0
TREE_DY = 90.0
"""Spacing of the tree layout: leaves ``TREE_DX`` apart, depths ``TREE_DY`` apart (graph view
units; the root has the smallest y, at the top where the view's y points down)."""

_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def _glyph_template(opening: float = GRIPPER_OPEN) -> np.ndarray:
    """One polyline of a parallel gripper in its grasp frame: fingertips at z = 0, +-opening/2
    along x (the closing axis), the palm ``FINGER_LENGTH`` back along -z (the approach is +z)
    and a stem behind the palm."""
    h, lf, ls = opening / 2.0, FINGER_LENGTH, STEM_LENGTH
    return np.array([
        [-h, 0.0, 0.0], [-h, 0.0, -lf], [0.0, 0.0, -lf], [0.0, 0.0, -lf - ls],
        [0.0, 0.0, -lf], [h, 0.0, -lf], [h, 0.0, 0.0],
    ])


_GLYPH = _glyph_template()


def gripper_glyphs(poses: np.ndarray, opening: float = GRIPPER_OPEN) -> np.ndarray:
    """Polylines (N, 7, 3) of gripper glyphs at the poses (N, 4, 4), world frame [m]."""
    template = _GLYPH if opening == GRIPPER_OPEN else _glyph_template(opening)
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    return np.einsum("nij,pj->npi", poses[:, :3, :3], template) + poses[:, None, :3, 3]


def tree_layout(shape: TreeShape, dx: float = TREE_DX,
                dy: float = TREE_DY) -> dict[str, tuple[float, float]]:
    """Top-down tidy layout of a tree's shape: y = depth * dy, the leaves ``dx`` apart in
    depth-first order, each parent centred over its children's span."""
    if not isinstance(shape, TreeShape):
        raise ValueError(f"the tree must be a TreeShape, got {type(shape).__name__}")
    pos: dict[str, tuple[float, float]] = {}
    next_leaf = 0
    # iterative post-order (a deep tree must not hit the recursion limit)
    stack: list[tuple[str, int, bool]] = [(shape.root.path, 0, False)]
    while stack:
        path, depth, expanded = stack.pop()
        kids = shape.node(path).children
        if not kids:
            pos[path] = (next_leaf * dx, depth * dy)
            next_leaf += 1
        elif expanded:
            pos[path] = ((pos[kids[0]][0] + pos[kids[-1]][0]) / 2.0, depth * dy)
        else:
            stack.append((path, depth, True))
            stack.extend((k, depth + 1, False) for k in reversed(kids))
    return pos


def _points(value: object, name: str) -> np.ndarray:
    """(N, 3) finite float array; N may be 0."""
    return as_points(value, name)


def _vector3(value: object, name: str) -> np.ndarray:
    return as_vector(value, name, 3)


def _rgb(value: object, name: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{name} must be an (H, W, 3) image, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8, got {arr.dtype}")
    return np.ascontiguousarray(arr)


def _mask(value: object, name: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be an (H, W) mask, got shape {arr.shape}")
    if arr.dtype != np.bool_:
        raise ValueError(f"{name} must be a boolean mask, got {arr.dtype}")
    return arr


def _stack_poses(grasps: Sequence[Grasp], name: str) -> np.ndarray:
    """The grasps' poses as (N, 4, 4), checked as rigid transforms all at once."""
    if len(grasps) == 0:
        return np.zeros((0, 4, 4))
    try:
        poses = np.stack([np.asarray(g.T_world_grasp, dtype=np.float64) for g in grasps])
    except (AttributeError, TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be Grasps with (4, 4) poses: {exc}") from exc
    if poses.shape[1:] != (4, 4):
        raise ValueError(f"{name}: grasp poses must have shape (4, 4), got {poses.shape[1:]}")
    bad = ~np.all(np.isfinite(poses), axis=(1, 2))
    rot = np.nan_to_num(poses[:, :3, :3], nan=0.0, posinf=0.0, neginf=0.0)
    err = np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max(axis=(1, 2))
    bad |= (err > 1e-6) | (np.linalg.det(rot) < 0.0)
    bad |= np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > 1e-9
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{i}].T_world_grasp is not a rigid transform "
                         "(NaN, last row or rotation)")
    return poses


def _indices(value: Sequence[int], n: int, name: str) -> list[int]:
    out: list[int] = []
    for i in value:
        if isinstance(i, bool) or not isinstance(i, numbers.Integral) or not 0 <= i < n:
            raise ValueError(f"{name} must be indices into the {n} candidates, got {i!r}")
        out.append(int(i))
    return out


class SessionRecorder:
    """Writes one session's Rerun recording (.rrd) on the simulation-time timeline "sim_time"
    (and a "tick" sequence).

    Parameters
    ----------
    path
        The .rrd file to write (its folder is created; an existing file is replaced).
    robot
        The kinematic model; its forward kinematics places the arm, the plans and the tool.
    application_id
        Rerun application id (the viewer groups recordings by it).
    spawn
        Also start a Rerun viewer and stream to it; by default only the file is written.
    serve
        Also serve the recording over gRPC on this (bind address, port), for Rerun's web
        viewer to show it live (``rerun+http://<address>:<port>/proxy``).
    urdf_path
        The robot description drawn; defaults to `motion.robot.URDF_PATH` (the model's).
    jpeg_quality
        JPEG quality of the camera and prompt images (1-100).

    Use as a context manager, or call `close` (idempotent) to finish the file.
    """

    def __init__(self, path: Path, robot: RobotModel, application_id: str = "handover",
                 spawn: bool = False, *, urdf_path: Path | None = None,
                 jpeg_quality: int = 80, serve: tuple[str, int] | None = None) -> None:
        if not isinstance(robot, RobotModel):
            raise ValueError(f"robot must be a RobotModel, got {type(robot).__name__}")
        if isinstance(jpeg_quality, bool) or not isinstance(jpeg_quality, int) \
                or not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be an integer in [1, 100], got {jpeg_quality!r}")
        self.path = Path(path)
        self.robot = robot
        self.jpeg_quality = jpeg_quality
        self.urdf_path = Path(urdf_path) if urdf_path is not None else URDF_PATH
        self._closed = False

        # own Pinocchio data: the model's pin_data may be in use by a planner's worker thread
        self._pin_data = robot.pin_model.createData()
        self._tool_fid = robot.frame_id("tool_frame")
        urdf = rerun.urdf.UrdfTree.from_file_path(self.urdf_path)
        self._arm_joints: list[tuple[str, int, int]] = []  # (child frame, parent fid, child fid)
        self._arm_parents: list[str] = []
        for name in ARM_JOINTS:
            joint = urdf.get_joint_by_name(name)
            if joint is None:
                raise ValueError(f"{self.urdf_path}: no joint {name!r}")
            self._arm_joints.append((joint.child_link, robot.frame_id(joint.parent_link),
                                     robot.frame_id(joint.child_link)))
            self._arm_parents.append(joint.parent_link)
        self._fingers = [urdf.get_joint_by_name(n) for n in FINGER_JOINTS]
        self._last_q: np.ndarray | None = None
        self._last_finger: float | None = None
        self._tool: np.ndarray | None = None  # tool position at the last FK [m]
        self._fk_key: bytes | None = None

        self._camera_shape: tuple[int, int] | None = None
        self._camera_K: tuple[float, ...] | None = None
        self._plan_colors: dict[str, tuple[int, int, int]] = {}
        self._person_shown = False
        self._tree_key: TreeShape | None = None
        self._tree_paths: list[str] = []
        self._tree_index: dict[str, int] = {}
        self._tree_colors_last: np.ndarray | None = None
        self._status_colors = {s: np.array([*c, 255], dtype=np.uint8)
                               for s, c in STATUS_COLORS.items()}

        # executed tool path: the open segment and the points of the closed ones still shown
        self.executed_min_step = 1e-3
        self.executed_segment = 200
        self.executed_max_points = 2000
        self._exec_current: list[np.ndarray] = []
        self._exec_index = 0
        self._exec_closed: deque[tuple[str, int]] = deque()
        self._exec_closed_points = 0

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application_id)
        sinks: list[Any] = [rr.FileSink(self.path)]
        if spawn:
            self.rec.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        if serve is not None:
            # a late viewer gets the session from its start: the server keeps it in memory
            sinks.append(rr.GrpcServerSink(bind_ip=serve[0], port=serve[1],
                                           server_memory_limit="512MiB"))
        if len(sinks) > 1:
            self.rec.set_sinks(*sinks)
        else:
            self.rec.save(self.path)
        self._log_static()

    # ------------------------------------------------------------------ set-up
    def _log_static(self) -> None:
        rec = self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world", rr.AnnotationContext([
            rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0, 0)),
            rr.AnnotationInfo(id=1, label="human", color=HUMAN_COLOR),
            rr.AnnotationInfo(id=2, label="robot", color=ROBOT_COLOR),
        ]), static=True)
        rec.log_file_from_path(self.urdf_path, entity_path_prefix=ARM_ENTITY, static=True)
        # the world frame is the robot base frame
        rec.log(f"{ARM_ENTITY}/mount", rr.Transform3D(
            translation=[0.0, 0.0, 0.0], quaternion=rr.Quaternion(xyzw=[0.0, 0.0, 0.0, 1.0]),
            parent_frame=WORLD_FRAME, child_frame="base_link"), static=True)
        for kind in ("force", "torque"):
            unit = "N" if kind == "force" else "N m"
            for axis, color in zip("xyz", AXIS_COLORS, strict=True):
                rec.log(f"wrench/{kind}/{axis}",
                        rr.SeriesLines(colors=[color], names=[f"{kind} {axis} [{unit}]"]),
                        static=True)
        rec.flush()  # waits for the URDF loader

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"the recording {self.path} is closed")

    # ------------------------------------------------------------------ time
    def set_time(self, t: float, tick: int) -> None:
        """Log what follows at simulation time ``t`` [s] and tick ``tick``."""
        self._check_open()
        t = check_finite("t", t)
        if isinstance(tick, bool) or not isinstance(tick, numbers.Integral) or tick < 0:
            raise ValueError(f"tick must be an integer >= 0, got {tick!r}")
        self.rec.set_time("sim_time", duration=t)
        self.rec.set_time("tick", sequence=int(tick))

    # ------------------------------------------------------------------ perception
    def log_camera(self, frame: RGBDFrame, depth: bool = True) -> None:
        """The camera's pose and pinhole, its RGB image (JPEG) and, with ``depth``, its depth
        image (uint16 mm; NaN, inf and non-positive depths become 0 = none)."""
        self._check_open()
        rgb = _rgb(frame.rgb, "frame.rgb")
        h, w = rgb.shape[:2]
        intr = frame.intrinsics
        if (intr.width, intr.height) != (w, h):
            raise ValueError(f"intrinsics are for {intr.width}x{intr.height}, the image is "
                             f"{w}x{h}")
        K = np.asarray(intr.K, dtype=np.float64)
        if not np.all(np.isfinite(K)) or intr.fx <= 0.0 or intr.fy <= 0.0:
            raise ValueError(f"intrinsics must be finite with positive focal lengths: {intr}")
        T = as_pose(frame.T_world_camera, "frame.T_world_camera")
        d = None
        if depth:
            d = np.asarray(frame.depth)
            if d.shape != (h, w):
                raise ValueError(f"frame.depth must have shape {(h, w)}, got {d.shape}")
            with np.errstate(invalid="ignore"):
                mm = np.where(np.isfinite(d) & (d > 0.0), d * 1000.0, 0.0)
            d = np.round(np.minimum(mm, 65535.0)).astype(np.uint16)

        rec = self.rec
        rec.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        key = (intr.fx, intr.fy, intr.cx, intr.cy, float(w), float(h))
        if key != self._camera_K:
            rec.log("world/camera", rr.Pinhole(image_from_camera=K, resolution=[w, h],
                                               camera_xyz=rr.ViewCoordinates.RDF,
                                               image_plane_distance=0.1))
            self._camera_K = key
        self._camera_shape = (h, w)
        rec.log("world/camera/rgb", rr.Image(rgb).compress(jpeg_quality=self.jpeg_quality))
        if d is not None:
            rec.log("world/camera/depth", rr.DepthImage(d, meter=1000.0))

    def log_prompt(self, image: np.ndarray | VisualPrompt) -> None:
        """The visual prompt (its annotated image, or a `VisualPrompt`) as a JPEG."""
        self._check_open()
        arr = image.image if isinstance(image, VisualPrompt) else image
        rgb = _rgb(arr, "prompt image")
        self.rec.log("prompt", rr.Image(rgb).compress(jpeg_quality=self.jpeg_quality))

    def log_regions(self, mask_human: np.ndarray, mask_robot: np.ndarray,
                    pc_human: np.ndarray, pc_robot: np.ndarray) -> None:
        """Region masks as a segmentation image over the camera image (1 human, 2 robot; a
        pixel in both is the person's) and the region clouds (world frame)."""
        self._check_open()
        mh = _mask(mask_human, "mask_human")
        mr = _mask(mask_robot, "mask_robot")
        if mh.shape != mr.shape:
            raise ValueError(f"mask_human {mh.shape} and mask_robot {mr.shape} differ in shape")
        if self._camera_shape is not None and mh.shape != self._camera_shape:
            raise ValueError(f"masks are {mh.shape}, the camera image is {self._camera_shape}")
        ph = _points(pc_human, "pc_human")
        pr = _points(pc_robot, "pc_robot")
        seg = np.zeros(mh.shape, dtype=np.uint8)
        seg[mr] = 2
        seg[mh] = 1
        rec = self.rec
        rec.log("world/camera/regions", rr.SegmentationImage(seg, opacity=0.5))
        rec.log("world/regions/human", rr.Points3D(ph, colors=HUMAN_COLOR, radii=0.002))
        rec.log("world/regions/robot", rr.Points3D(pr, colors=ROBOT_COLOR, radii=0.002))

    def log_object(self, cloud_world: np.ndarray) -> None:
        """The object's point cloud (N, 3), world frame [m]."""
        self._check_open()
        cloud = _points(cloud_world, "cloud_world")
        self.rec.log("world/object", rr.Points3D(cloud, colors=OBJECT_COLOR, radii=0.0015))

    def log_grasps(self, candidates: Sequence[Grasp], human_idx: Sequence[int],
                   robot_idx: Sequence[int], chosen: Grasp | None,
                   rejected: Sequence[Grasp]) -> None:
        """Grasp candidates as gripper glyphs: G_human (indices into ``candidates``) orange,
        G_robot blue, the rest grey, grasps tried and given up red, the chosen one green and
        thicker. Every group is replaced (an empty group clears its glyphs)."""
        self._check_open()
        cand = _stack_poses(list(candidates), "candidates")
        hi = _indices(human_idx, len(cand), "human_idx")
        ri = _indices(robot_idx, len(cand), "robot_idx")
        rej = _stack_poses(list(rejected), "rejected")
        ch = _stack_poses([chosen], "chosen") if chosen is not None else np.zeros((0, 4, 4))
        rest = np.ones(len(cand), dtype=bool)
        rest[hi] = False
        rest[ri] = False
        groups = (
            ("candidates", cand[rest], CANDIDATE_COLOR, 0.0006),
            ("human", cand[hi], HUMAN_COLOR, 0.0008),
            ("robot", cand[ri], ROBOT_COLOR, 0.0008),
            ("rejected", rej, REJECTED_COLOR, 0.0012),
            ("chosen", ch, CHOSEN_COLOR, 0.0025),
        )
        for name, poses, color, radius in groups:
            self.rec.log(f"world/grasps/{name}",
                         rr.LineStrips3D(gripper_glyphs(poses), colors=color, radii=radius))

    def log_person(self, keypoints: HumanKeypoints | None) -> None:
        """The person's right arm (shoulder-elbow-wrist, plus the left shoulder and the head
        when known); None clears it (nobody tracked; logged once, not every tick)."""
        self._check_open()
        if keypoints is None:
            if self._person_shown:
                self.rec.log("world/person", rr.Clear(recursive=True))
                self._person_shown = False
            return
        names = ["shoulder", "elbow", "wrist"]
        pts = [_vector3(keypoints.shoulder, "keypoints.shoulder"),
               _vector3(keypoints.elbow, "keypoints.elbow"),
               _vector3(keypoints.wrist, "keypoints.wrist")]
        strips = [np.stack(pts)]
        if keypoints.left_shoulder is not None:
            ls = _vector3(keypoints.left_shoulder, "keypoints.left_shoulder")
            strips.append(np.stack([ls, pts[0]]))
            pts.append(ls)
            names.append("left shoulder")
        if keypoints.head is not None:
            pts.append(_vector3(keypoints.head, "keypoints.head"))
            names.append("head")
        rec = self.rec
        rec.log("world/person/arm", rr.LineStrips3D(strips, colors=PERSON_COLOR, radii=0.01))
        rec.log("world/person/keypoints", rr.Points3D(np.stack(pts), colors=PERSON_COLOR,
                                                      radii=0.02, labels=names))
        self._person_shown = True

    # ------------------------------------------------------------------ motion
    def _fk(self, q: object, name: str = "q") -> None:
        """Forward kinematics of every frame into the recorder's own data (cached per q)."""
        qa = as_vector(q, name, 7)
        key = qa.tobytes()
        if key == self._fk_key:
            return
        model = self.robot.pin_model
        pin.forwardKinematics(model, self._pin_data, self.robot.to_pin(qa))
        pin.updateFramePlacements(model, self._pin_data)
        self._tool = self._pin_data.oMf[self._tool_fid].translation.copy()
        self._fk_key = key

    def log_arm(self, q: np.ndarray, gripper_width: float | None = None) -> None:
        """The arm at joint angles ``q`` (7,) [rad], and the fingers at ``gripper_width`` (the
        opening between the pads, m, e.g. `GripperState.width`) when given."""
        self._check_open()
        self._fk(q)
        qa = np.asarray(q, dtype=np.float64)
        rec = self.rec
        oMf = self._pin_data.oMf
        if self._last_q is None or not np.array_equal(qa, self._last_q):
            for i, (child, parent_fid, child_fid) in enumerate(self._arm_joints):
                rel = oMf[parent_fid].actInv(oMf[child_fid])
                rec.log(JOINTS_ENTITY, rr.Transform3D(
                    translation=rel.translation,
                    quaternion=pin.Quaternion(rel.rotation).coeffs(),  # x, y, z, w
                    parent_frame=self._arm_parents[i], child_frame=child))
            self._last_q = qa.copy()
        if gripper_width is not None:
            width = check_finite("gripper_width", gripper_width)
            if not -1e-3 <= width <= 2.0 * FINGER_STROKE + 1e-3:
                raise ValueError(f"gripper_width must be in [0, {2.0 * FINGER_STROKE}] m, "
                                 f"got {width}")
            travel = min(max(width / 2.0, 0.0), FINGER_STROKE)
            if self._last_finger is None or abs(travel - self._last_finger) > 1e-6:
                for joint in self._fingers:
                    if joint is not None:
                        rec.log(JOINTS_ENTITY, joint.compute_transform(travel, clamp=False))
                self._last_finger = travel

    def _tool_path(self, positions: np.ndarray, max_points: int) -> np.ndarray:
        stride = max(1, math.ceil(len(positions) / max_points))
        idx = list(range(0, len(positions), stride))
        if idx[-1] != len(positions) - 1:
            idx.append(len(positions) - 1)
        model, data = self.robot.pin_model, self._pin_data
        out = np.empty((len(idx), 3))
        for k, i in enumerate(idx):
            pin.forwardKinematics(model, data, self.robot.to_pin(positions[i]))
            out[k] = pin.updateFramePlacement(model, data, self._tool_fid).translation
        self._fk_key = None  # the data no longer holds the last log_arm configuration
        return out

    def log_trajectory(self, name: str, traj: JointTrajectory, max_points: int = 500) -> None:
        """The planned tool path of ``traj`` (forward kinematics of the tool frame along its
        samples, at most ``max_points`` of them) under ``world/plans/<name>``; logging the same
        name again replaces it."""
        self._check_open()
        if not isinstance(name, str) or not _NAME.match(name):
            raise ValueError(f"trajectory name must be letters, digits, '_', '-' or '.', "
                             f"got {name!r}")
        if not isinstance(traj, JointTrajectory):
            raise ValueError(f"traj must be a JointTrajectory, got {type(traj).__name__}")
        positions = np.asarray(traj.positions, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 7 or len(positions) == 0:
            raise ValueError(f"traj.positions must have shape (K, 7), got {positions.shape}")
        if not np.all(np.isfinite(positions)):
            raise ValueError("traj.positions contains NaN or infinite values")
        path = self._tool_path(positions, max(2, int(max_points)))
        if len(path) == 1:
            path = np.vstack([path, path])
        color = self._plan_colors.setdefault(
            name, PLAN_COLORS[len(self._plan_colors) % len(PLAN_COLORS)])
        self.rec.log(f"world/plans/{name}",
                     rr.LineStrips3D([path], colors=color, radii=0.002, labels=[name]))

    def log_executed(self, q: np.ndarray) -> None:
        """Append the tool position at ``q`` to the executed path (when it moved at least
        ``executed_min_step``); the last ``executed_max_points`` points stay shown."""
        self._check_open()
        self._fk(q)
        assert self._tool is not None
        p = self._tool.copy()
        cur = self._exec_current
        if cur and float(np.linalg.norm(p - cur[-1])) < self.executed_min_step:
            return
        cur.append(p)
        entity = f"world/executed/seg{self._exec_index:04d}"
        if len(cur) >= 2:
            self.rec.log(entity, rr.LineStrips3D([np.stack(cur)], colors=EXECUTED_COLOR,
                                                 radii=0.0015))
        if len(cur) >= self.executed_segment:
            self._exec_closed.append((entity, len(cur)))
            self._exec_closed_points += len(cur)
            self._exec_index += 1
            self._exec_current = [p]  # the next segment starts where this one ends
            while self._exec_closed and self._exec_closed_points > self.executed_max_points:
                old, n = self._exec_closed.popleft()
                self._exec_closed_points -= n
                self.rec.log(old, rr.Clear(recursive=False))

    def log_wrench(self, force: np.ndarray, torque: np.ndarray) -> None:
        """Wrist force [N] and torque [N m] (world axes) as scalars, and the force as an arrow
        at the tool (where the last `log_arm` / `log_executed` put it)."""
        self._check_open()
        f = _vector3(force, "force")
        tq = _vector3(torque, "torque")
        rec = self.rec
        for kind, vec in (("force", f), ("torque", tq)):
            for axis, value in zip("xyz", vec, strict=True):
                rec.log(f"wrench/{kind}/{axis}", rr.Scalars(float(value)))
        if self._tool is not None:
            rec.log("world/wrench", rr.Arrows3D(vectors=[f * FORCE_SCALE], origins=[self._tool],
                                                colors=FORCE_COLOR, radii=0.003))

    # ------------------------------------------------------------------ behaviour tree
    def log_tree(self, shape: TreeShape, statuses: Mapping[str, object]) -> None:
        """The behaviour tree as a graph: nodes (ids = node paths, labels = names) placed by
        `tree_layout` and directed parent -> child edges, logged once per shape; node
        colours by status (RUNNING blue, SUCCESS green, FAILURE red, INVALID grey; a node
        missing from ``statuses`` is INVALID), logged when a status changed. Statuses may be
        strings or py_trees Status values."""
        self._check_open()
        if not isinstance(shape, TreeShape):
            raise ValueError(f"the tree must be a TreeShape, got {type(shape).__name__}")
        new_structure = shape is not self._tree_key and shape != self._tree_key
        if new_structure:
            pos = tree_layout(shape)
            paths = shape.paths
            index = {p: i for i, p in enumerate(paths)}
        else:
            paths, index = self._tree_paths, self._tree_index
        colors = np.empty((len(paths), 4), dtype=np.uint8)
        colors[:] = self._status_colors["INVALID"]
        if not isinstance(statuses, Mapping):
            raise ValueError(f"statuses must map node paths to statuses, got {statuses!r}")
        for path, status in statuses.items():
            value = getattr(status, "value", status)
            if not isinstance(value, str) or value not in STATUS_COLORS:
                raise ValueError(f"status of {path!r} must be one of {STATUSES}, got {status!r}")
            i = index.get(path)
            if i is None:
                raise ValueError(f"status given for {path!r}, which is not in the tree")
            colors[i] = self._status_colors[value]
        rec = self.rec
        if new_structure:
            edges = [(n.parent, n.path) for n in shape if n.parent is not None]
            rec.log("tree", rr.GraphNodes(
                paths, positions=[pos[p] for p in paths],
                labels=[n.name for n in shape], show_labels=True, colors=colors))
            rec.log("tree", rr.GraphEdges(edges, graph_type="directed"))
            self._tree_key, self._tree_paths, self._tree_index = shape, paths, index
        elif self._tree_colors_last is None or not np.array_equal(colors,
                                                                   self._tree_colors_last):
            rec.log("tree", rr.GraphNodes.from_fields(colors=colors))
        self._tree_colors_last = colors

    # ------------------------------------------------------------------ finish
    def close(self) -> None:
        """Flush and finish the file (and the viewer stream); later calls do nothing."""
        if self._closed:
            return
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
