"""Collision checking of arm configurations and paths: Pinocchio's geometry model with coal.

The arm's collision shapes come from the URDF, with the fingers fully open (the widest the
gripper gets). The world is a set of named obstacles, all in the world (base_link) frame:

- the table, a slab under its top;
- point clouds (the object before it is grasped, other objects seen by the camera) as coal
  octrees of occupied voxels;
- the person, as a torso box, a head sphere and capsules along the arm's keypoints.

A grasped object is attached to the last joint as the convex hull of its points and moves with
the arm (the hull fills a mug's handle: conservative, and its distances cost microseconds
where an octree's cost milliseconds). Checks are boolean
collisions with a security margin (about 15 us per configuration); distances, used for the
speed-and-separation zone, are computed to the person's primitive shapes only.

One module over 500 lines: one collision scene (arm, table, obstacles, held object,
person), whose shapes and queries share the same Pinocchio geometry data.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from motion.exceptions import PlanningError
from motion.robot import FINGER_JOINTS, FINGER_STROKE, URDF_PATH, RobotModel
from motion.trajectory import JointTrajectory
from perception.types import FloatArray, HumanKeypoints
from perception.validation import check_float

TABLE = "table"
HELD = "held object"
MIN_HELD_POINTS = 4  # fewest points a held object's hull is built from
PERSON_HAND = "person hand"
PERSON_PARTS = ("person torso", "person head", "person upper arm", "person forearm", PERSON_HAND)
PERSON_BODY = ("person torso", "person head", "person upper arm")
"""The parts of the person the arm must keep its distance from (all but the receiving arm)."""
FINGERS = ("finger_left_link", "finger_right_link")
GRIPPER = ("gripper_base_link", *FINGERS)
# Links bolted to the table: they touch it by design.
_MOUNTED = ("base_link", "shoulder_link")
# Links the held object can swing into (the wrist links hold it, so they are left out).
_HELD_SELF = ("base_link", "shoulder_link", "half_arm_1_link", "half_arm_2_link", "forearm_link")


@dataclass(frozen=True)
class CollisionOptions:
    """Options of `CollisionScene`.

    Attributes
    ----------
    margin
        Clearance demanded between the arm and every obstacle [m].
    held_margin
        Clearance demanded between the held object and every obstacle [m].
    body_margin
        Clearance demanded between the arm or the held object and the person's torso, head
        and upper arm [m]: at least the minimum separation the arm keeps at run time, or a
        plan could take it where it must stop.
    self_margin
        Clearance demanded between the held object and the arm's own upper links [m].
    octree_resolution
        Voxel side of point-cloud obstacles and of the held object [m].
    path_step
        Largest change of any joint between two checked configurations of a path [rad];
        0.02 rad moves a point 1 m from the axis by 2 cm.
    table_extent
        Side of the square slab standing for the table [m].
    """

    margin: float = 0.01
    held_margin: float = 0.02
    body_margin: float = 0.07
    self_margin: float = 0.005
    octree_resolution: float = 0.005
    path_step: float = 0.02
    table_extent: float = 3.0

    def __post_init__(self) -> None:
        for name in ("margin", "held_margin", "body_margin", "self_margin"):
            check_float("CollisionOptions", name, getattr(self, name), 0.0)
        for name in ("octree_resolution", "path_step", "table_extent"):
            check_float("CollisionOptions", name, getattr(self, name), 0.0, low_open=True)


@dataclass(frozen=True)
class Contact:
    """A robot part (a link name or ``"held object"``) closer than the margin to an obstacle."""

    robot_part: str
    obstacle: str
    index: int
    """Index of the configuration along the checked path (0 for a single configuration)."""
    q: FloatArray

    def __str__(self) -> str:
        return f"{self.robot_part} against {self.obstacle}"


class CollisionError(PlanningError):
    """A planned path collides; ``contact`` names the offending pair and where."""

    def __init__(self, what: str, contact: Contact, n_configurations: int) -> None:
        self.contact = contact
        super().__init__(
            f"{what} collides: {contact} at configuration {contact.index + 1}/"
            f"{n_configurations}"
        )


Ignore = Iterable[tuple[str, str]]
"""Pairs ``(robot part, obstacle)`` left out of a check; ``"*"`` matches any name."""


def _link_of(geometry_name: str) -> str:
    # Pinocchio names URDF collision elements <link>_<k>
    return geometry_name.rsplit("_", 1)[0]


def _octree(points: FloatArray, resolution: float, name: str) -> coal.OcTree:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"{name}: expected an (N, 3) point cloud with N >= 1, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{name}: the point cloud holds NaN or infinite coordinates")
    return coal.makeOctree(np.ascontiguousarray(pts), resolution)


def _convex_hull(points: FloatArray) -> coal.Convex:
    vertices = coal.StdVec_Vec3s()
    for p in points:
        vertices.append(p)
    return coal.Convex.convexHull(vertices, False, None)


def _inside(geometry: coal.CollisionGeometry, local: FloatArray, pad: float) -> np.ndarray:
    """Which points (in the shape's own frame) lie inside the shape grown by ``pad``."""
    if isinstance(geometry, coal.Box):
        half = np.asarray(geometry.halfSide) + pad
        return np.all(np.abs(local) <= half, axis=1)
    if isinstance(geometry, coal.Cylinder):
        radial = np.hypot(local[:, 0], local[:, 1])
        return (radial <= geometry.radius + pad) & (np.abs(local[:, 2]) <=
                                                    geometry.halfLength + pad)
    if isinstance(geometry, coal.Sphere):
        return np.linalg.norm(local, axis=1) <= geometry.radius + pad
    raise ValueError(f"no inside test for {type(geometry).__name__}")


def _segment_placement(a: FloatArray, b: FloatArray) -> tuple[pin.SE3, float]:
    """Placement of a shape whose z axis runs from a to b, centred between them; its length."""
    d = np.asarray(b, float) - np.asarray(a, float)
    length = float(np.linalg.norm(d))
    z = d / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return pin.SE3(R, (np.asarray(a, float) + np.asarray(b, float)) / 2.0), length


@dataclass(frozen=True)
class PersonShape:
    """Sizes of the person's collision model [m]."""

    upper_arm_radius: float = 0.05
    forearm_radius: float = 0.045
    hand_radius: float = 0.06
    head_radius: float = 0.12
    torso_depth: float = 0.26
    torso_height: float = 0.70
    shoulder_width: float = 0.38
    """Used when the pose estimate has no left shoulder."""


def person_shapes(
    keypoints: HumanKeypoints, shape: PersonShape | None = None
) -> dict[str, tuple[coal.CollisionGeometry, pin.SE3]]:
    """The person's primitive shapes and their poses in the world frame, by part name.

    The torso is a box hanging from the shoulder line. Without a left shoulder in the estimate,
    the shoulder line is taken as horizontal and square to the direction from the right
    shoulder to the robot's base (the person faces the robot, as in a handover).
    """
    s = shape or PersonShape()
    rs = np.asarray(keypoints.shoulder, float)
    el = np.asarray(keypoints.elbow, float)
    wr = np.asarray(keypoints.wrist, float)
    for name, v in (("shoulder", rs), ("elbow", el), ("wrist", wr)):
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"person keypoint {name} must be 3 finite coordinates, got {v!r}")
    ls = getattr(keypoints, "left_shoulder", None)
    if ls is not None:
        ls = np.asarray(ls, float)
        across = ls - rs
        across[2] = 0.0
        width = float(np.linalg.norm(across)) + 0.1
    else:
        facing = -rs.copy()
        facing[2] = 0.0
        facing /= max(np.linalg.norm(facing), 1e-9)
        right = np.cross(facing, np.array([0.0, 0.0, 1.0]))  # the person's right
        across = -right
        width = s.shoulder_width + 0.1
        ls = rs + across * s.shoulder_width
    across = across / max(np.linalg.norm(across), 1e-9)
    mid = (rs + ls) / 2.0
    up = np.array([0.0, 0.0, 1.0])
    forward = np.cross(up, across)
    R = np.column_stack([across, forward, up])
    torso_centre = mid - up * (s.torso_height / 2.0 - 0.05)
    # the torso lies behind the shoulder joints, away from the robot
    to_robot = -mid.copy()
    to_robot[2] = 0.0
    if np.dot(forward, to_robot) > 0:
        forward = -forward
    torso_centre = torso_centre + forward * (s.torso_depth / 2.0 - 0.05)
    shapes: dict[str, tuple[coal.CollisionGeometry, pin.SE3]] = {
        "person torso": (coal.Box(width, s.torso_depth, s.torso_height),
                         pin.SE3(R, torso_centre)),
    }
    head = getattr(keypoints, "head", None)
    head_c = np.asarray(head, float) if head is not None else mid + up * 0.25
    shapes["person head"] = (coal.Sphere(s.head_radius), pin.SE3(np.eye(3), head_c))
    M, length = _segment_placement(rs, el)
    shapes["person upper arm"] = (coal.Capsule(s.upper_arm_radius, max(length, 1e-3)), M)
    M, length = _segment_placement(el, wr)
    shapes["person forearm"] = (coal.Capsule(s.forearm_radius, max(length, 1e-3)), M)
    shapes[PERSON_HAND] = (coal.Sphere(s.hand_radius), pin.SE3(np.eye(3), wr))
    return shapes


class CollisionScene:
    """The arm's collision model and the obstacles around it.

    Parameters
    ----------
    model
        The robot; configurations are its 7 joint angles [rad].
    options
        Margins and resolutions; defaults to `CollisionOptions()`.

    Notes
    -----
    Not thread-safe (one Pinocchio data object is shared by all queries).
    """

    def __init__(self, model: RobotModel, options: CollisionOptions | None = None) -> None:
        self.model = model
        self.options = options or CollisionOptions()
        full = pin.buildModelFromUrdf(str(URDF_PATH))
        geom = pin.buildGeomFromUrdf(full, str(URDF_PATH), pin.COLLISION)
        q_ref = pin.neutral(full)
        for name in FINGER_JOINTS:  # lock the fingers open: the gripper's widest envelope
            q_ref[full.joints[full.getJointId(name)].idx_q] = FINGER_STROKE
        lock = [full.getJointId(name) for name in FINGER_JOINTS]
        self._pm, self._arm_geom = pin.buildReducedModel(full, geom, lock, q_ref)
        if self._pm.nq != model.pin_model.nq:
            raise ValueError("the collision model and the kinematic model disagree on joints")
        self._pd = self._pm.createData()
        self._last_joint = self._pm.getJointId("joint_7")
        self._T_joint7_tool = self._frame_in_joint7("tool_frame")
        self._finger_sweep = self._fingers_swept()
        self._obstacles: dict[str, tuple[coal.CollisionGeometry, pin.SE3]] = {}
        self._clouds: dict[str, FloatArray] = {}
        self._held: coal.CollisionGeometry | None = None
        self._held_points: FloatArray = np.zeros((0, 3))
        self._active_cache: dict[tuple[tuple[str, str], ...], np.ndarray] = {}
        self._dirty = True
        self._build()

    def _fingers_swept(self) -> tuple[coal.Box, pin.SE3]:
        """The box the two fingers sweep between fully open and closed, on joint 7: the
        collision shapes have them open, and a wrist camera sees closed fingers in between."""
        corners = []
        frame: pin.SE3 | None = None
        for g in self._arm_geom.geometryObjects:
            if _link_of(g.name) not in FINGERS:
                continue
            if not isinstance(g.geometry, coal.Box) or g.parentJoint != self._last_joint:
                raise ValueError(f"{g.name}: expected a box on joint_7 for a finger")
            frame = g.placement if frame is None else frame
            half = np.asarray(g.geometry.halfSide)
            signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)
            corners.append((signs * half) @ g.placement.rotation.T + g.placement.translation)
        if frame is None or len(corners) != 2:
            raise ValueError("the gripper model must have two box fingers on joint_7")
        # the corners in the first finger's axes (both fingers share them), then their box
        local = (np.vstack(corners) - frame.translation) @ frame.rotation
        lo, hi = local.min(axis=0), local.max(axis=0)
        centre = pin.SE3(frame.rotation, frame.translation + frame.rotation @ ((lo + hi) / 2))
        return coal.Box(*(hi - lo)), centre

    def _frame_in_joint7(self, frame: str) -> pin.SE3:
        f = self._pm.frames[self._pm.getFrameId(frame)]
        if f.parentJoint != self._last_joint:
            raise ValueError(f"{frame} is not carried by joint_7")
        return f.placement

    # ------------------------------------------------------------------ the world
    @property
    def obstacles(self) -> tuple[str, ...]:
        """Names of the obstacles in the scene."""
        return tuple(self._obstacles)

    @property
    def holding(self) -> bool:
        return self._held is not None

    def set_table(self, top_z: float, centre_xy: Sequence[float] = (0.0, 0.0)) -> None:
        """The table: a slab whose top is at world z ``top_z`` [m]."""
        if not np.isfinite(top_z):
            raise ValueError(f"table top must be a finite height, got {top_z}")
        e = self.options.table_extent
        centre = np.array([float(centre_xy[0]), float(centre_xy[1]), top_z - 0.05])
        self._set(TABLE, coal.Box(e, e, 0.1), pin.SE3(np.eye(3), centre))

    def set_cloud(self, name: str, points_world: FloatArray) -> None:
        """A point-cloud obstacle (world frame, m), replacing one of the same name."""
        if name in (HELD, TABLE, *PERSON_PARTS):
            raise ValueError(f"{name!r} is reserved for another kind of obstacle")
        tree = _octree(points_world, self.options.octree_resolution, name)
        self._set(name, tree, pin.SE3.Identity())
        self._clouds[name] = np.array(points_world, dtype=float)

    def set_person(self, keypoints: HumanKeypoints, shape: PersonShape | None = None) -> None:
        """The person's body from tracked keypoints (world frame)."""
        for name, (geometry, placement) in person_shapes(keypoints, shape).items():
            self._set(name, geometry, placement)

    def remove(self, *names: str) -> None:
        """Remove obstacles by name; unknown names are ignored (removal is idempotent)."""
        for name in names:
            self._clouds.pop(name, None)
            if self._obstacles.pop(name, None) is not None:
                self._dirty = True

    def clear(self) -> None:
        """Remove every obstacle and the held object."""
        self._obstacles.clear()
        self._clouds.clear()
        self._held = None
        self._dirty = True

    def remove_person(self) -> None:
        self.remove(*PERSON_PARTS)

    def attach(self, points_tool: FloatArray) -> None:
        """Carry an object with the gripper: its points in the tool frame [m]."""
        pts = np.asarray(points_tool, float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < MIN_HELD_POINTS:
            raise ValueError(f"held object: expected (N >= {MIN_HELD_POINTS}, 3) points, got "
                             f"{pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("held object: the points hold NaN or infinite coordinates")
        M = self._T_joint7_tool
        self._held = _convex_hull(pts @ M.rotation.T + M.translation)
        self._held_points = pts.copy()
        self._dirty = True

    @property
    def held_points(self) -> FloatArray | None:
        """Points of the held object in the tool frame [m], or None.

        Read once: a leaf's job may be inside `carrying` on another thread (on a wall-clock
        platform), so the points are taken only with a held object to match."""
        points = self._held_points
        if self._held is None or len(points) < MIN_HELD_POINTS:
            return None
        return points.copy()

    def pick(self, name: str, T_world_tool: FloatArray) -> None:
        """The cloud obstacle ``name`` is now in the gripper at tool pose ``T_world_tool``."""
        if name not in self._clouds:
            raise KeyError(f"no point-cloud obstacle named {name!r}; have {self.obstacles}")
        T = np.asarray(T_world_tool, float)
        T_tool_world = np.linalg.inv(T)
        pts = self._clouds[name] @ T_tool_world[:3, :3].T + T_tool_world[:3, 3]
        self.remove(name)
        self.attach(pts)

    @contextmanager
    def carrying(self, name: str, T_world_tool: FloatArray) -> Iterator[CollisionScene]:
        """`pick` for the duration of a ``with`` block (to check a lift before grasping)."""
        cloud = self._clouds[name] if name in self._clouds else None
        if cloud is None:
            raise KeyError(f"no point-cloud obstacle named {name!r}; have {self.obstacles}")
        saved_held, saved_points = self._held, self._held_points
        self.pick(name, T_world_tool)
        try:
            yield self
        finally:
            self._held, self._held_points = saved_held, saved_points
            self._dirty = True
            self.set_cloud(name, cloud)

    def detach(self) -> None:
        self._held = None
        self._dirty = True

    def _set(self, name: str, geometry: coal.CollisionGeometry, placement: pin.SE3) -> None:
        self._obstacles[name] = (geometry, placement)
        self._dirty = True

    def _build(self) -> None:
        gm = self._arm_geom.copy()
        self._robot_parts: list[str] = [_link_of(g.name) for g in gm.geometryObjects]
        n_arm = len(self._robot_parts)
        held_id = -1
        if self._held is not None:
            held_id = gm.addGeometryObject(
                pin.GeometryObject(HELD, self._last_joint, pin.SE3.Identity(), self._held))
            self._robot_parts.append(HELD)
        names: list[str] = []
        obstacle_ids: list[int] = []
        for name, (geometry, placement) in self._obstacles.items():
            obstacle_ids.append(gm.addGeometryObject(pin.GeometryObject(name, 0, placement,
                                                                        geometry)))
            names.append(name)
        pairs: list[tuple[str, str, float]] = []
        for i in range(n_arm):
            for oid, name in zip(obstacle_ids, names, strict=True):
                if name == TABLE and self._robot_parts[i] in _MOUNTED:
                    continue
                gm.addCollisionPair(pin.CollisionPair(i, oid))
                margin = self.options.body_margin if name in PERSON_BODY else self.options.margin
                pairs.append((self._robot_parts[i], name, margin))
        if held_id >= 0:
            for oid, name in zip(obstacle_ids, names, strict=True):
                gm.addCollisionPair(pin.CollisionPair(held_id, oid))
                margin = (self.options.body_margin if name in PERSON_BODY
                          else self.options.held_margin)
                pairs.append((HELD, name, margin))
            for i in range(n_arm):
                if self._robot_parts[i] in _HELD_SELF:
                    gm.addCollisionPair(pin.CollisionPair(i, held_id))
                    pairs.append((HELD, self._robot_parts[i], self.options.self_margin))
        self._gm = gm
        self._gd = pin.GeometryData(gm)
        for req, (_, _, margin) in zip(self._gd.collisionRequests, pairs, strict=True):
            req.security_margin = margin
            req.num_max_contacts = 1
        self._pairs = pairs
        self._active_cache.clear()
        self._applied: np.ndarray | None = None
        self._dirty = False

    def outside_robot(self, points_world: FloatArray, q: FloatArray,
                      padding: float = 0.02) -> FloatArray:
        """The points (world frame, m) that lie outside every arm shape, grown by ``padding``,
        at ``q``, and outside the box the fingers sweep from open to closed: a wrist camera
        sees the gripper, which is no obstacle to itself, at any finger width."""
        pts = np.asarray(points_world, float).reshape(-1, 3)
        if len(pts) == 0:
            return pts
        gd = pin.GeometryData(self._arm_geom)
        pin.updateGeometryPlacements(self._pm, self._pd, self._arm_geom, gd,
                                     self.model.to_pin(q))
        keep = np.ones(len(pts), dtype=bool)
        for g, M in zip(self._arm_geom.geometryObjects, gd.oMg, strict=True):
            local = (pts - M.translation) @ M.rotation
            keep &= ~_inside(g.geometry, local, padding)
        # the fingers at whatever width they are (closed on nothing after a drop, say)
        box, on_joint = self._finger_sweep
        M = self._pd.oMi[self._last_joint] * on_joint
        keep &= ~_inside(box, (pts - M.translation) @ M.rotation, padding)
        return pts[keep]

    # ------------------------------------------------------------------ queries
    def _active(self, ignore: Ignore) -> np.ndarray:
        rules = tuple(ignore)
        cached = self._active_cache.get(rules)
        if cached is not None:
            return cached
        active = np.ones(len(self._pairs), dtype=bool)
        for k, (part, obstacle, _) in enumerate(self._pairs):
            for a, b in rules:
                if a in ("*", part) and b in ("*", obstacle):
                    active[k] = False
                    break
        self._active_cache[rules] = active
        return active

    def _place(self, q: FloatArray) -> None:
        pin.updateGeometryPlacements(self._pm, self._pd, self._gm, self._gd,
                                     self.model.to_pin(q))

    def _first_hit(self, active: np.ndarray) -> int | None:
        if self._applied is not active:
            for i, on in enumerate(active):
                if on:
                    self._gd.activateCollisionPair(i)
                else:
                    self._gd.deactivateCollisionPair(i)
            self._applied = active
        if not pin.computeCollisions(self._gm, self._gd, True):
            return None
        for k in map(int, np.flatnonzero(active)):
            if self._gd.collisionResults[k].isCollision():
                return k
        return None

    def first_contact(self, q: FloatArray, ignore: Ignore = ()) -> Contact | None:
        """The first pair closer than its margin at ``q``, or None when the configuration is
        free."""
        if self._dirty:
            self._build()
        q = np.asarray(q, float)
        self._place(q)
        k = self._first_hit(self._active(ignore))
        if k is None:
            return None
        part, obstacle, _ = self._pairs[k]
        return Contact(part, obstacle, 0, q.copy())

    def check_path(self, path: FloatArray, what: str = "path", ignore: Ignore = (),
                   escape: bool = False) -> None:
        """Check joint waypoints (K, 7) [rad] and the straight joint segments between them.

        Configurations are checked every ``options.path_step`` of joint motion: straight
        joint segments between the waypoints kept are subdivided to it, and waypoints closer
        than it (the samples of a trajectory) are skipped. ``Contact.index`` counts checked
        configurations. With ``escape``, pairs already within their margin at the start are
        let be until they first come clear, and checked from there on: a move out of a tight
        spot (a retreat) is allowed, going back into it is not.

        Raises
        ------
        CollisionError
            Naming the first pair in contact and where along the path.
        ValueError
            On a malformed path.
        """
        P = np.asarray(path, float)
        if P.ndim != 2 or P.shape[1] != 7 or len(P) == 0 or not np.all(np.isfinite(P)):
            raise ValueError(f"{what}: expected finite (K, 7) joint waypoints, got {P.shape}")
        if self._dirty:
            self._build()
        active = self._active(ignore)
        step = self.options.path_step
        # a sampled trajectory is far denser than needed: keep a configuration whenever a
        # joint has moved a step since the last one kept (straight segments in between)
        keep = [0]
        for i in range(1, len(P) - 1):
            if np.max(np.abs(P[i] - P[keep[-1]])) >= step:
                keep.append(i)
        if len(P) > 1:
            keep.append(len(P) - 1)
        P = P[keep]
        dense = [P[:1]]
        for a, b in zip(P[:-1], P[1:], strict=True):
            n = max(1, int(np.ceil(np.max(np.abs(b - a)) / self.options.path_step)))
            s = np.linspace(0.0, 1.0, n + 1)[1:, None]
            dense.append(a + s * (b - a))
        Q = np.vstack(dense)
        stuck: set[int] = set()
        if escape:
            self._place(Q[0])
            mask = active.copy()
            while (k := self._first_hit(mask)) is not None:
                stuck.add(k)
                mask = mask.copy()
                mask[k] = False
        for i, q in enumerate(Q):
            self._place(q)
            if stuck:
                mask = active.copy()
                mask[list(stuck)] = False
                for k in list(stuck):  # still within the margin?
                    if not pin.computeCollision(self._gm, self._gd, k):
                        stuck.discard(k)
                k = self._first_hit(mask)
            else:
                k = self._first_hit(active)
            if k is not None:
                part, obstacle, _ = self._pairs[k]
                raise CollisionError(what, Contact(part, obstacle, i, q.copy()), len(Q))

    def check_trajectory(self, trajectory: JointTrajectory, what: str = "trajectory",
                         ignore: Ignore = (), escape: bool = False) -> None:
        """`check_path` over the samples of a trajectory."""
        self.check_path(trajectory.positions, what, ignore, escape)

    def distance(self, q: FloatArray, obstacles: Iterable[str],
                 parts: Iterable[str] | None = None) -> tuple[float, str, str]:
        """Smallest distance [m] from the arm (and held object) to the named primitive
        obstacles at ``q``, with the robot part and obstacle that realise it.

        Point-cloud obstacles are refused (octree distances cost milliseconds). Returns
        ``(inf, "", "")`` when none of the named obstacles is in the scene.
        """
        if self._dirty:
            self._build()
        wanted = set(obstacles)
        for name in wanted & set(self._obstacles):
            if isinstance(self._obstacles[name][0], coal.OcTree):
                raise ValueError(f"distance to the point cloud {name!r} is not supported")
        allowed = None if parts is None else set(parts)
        self._place(np.asarray(q, float))
        best = (np.inf, "", "")
        for k, (part, obstacle, _) in enumerate(self._pairs):
            if obstacle not in wanted or (allowed is not None and part not in allowed):
                continue
            d = pin.computeDistance(self._gm, self._gd, k).min_distance
            if d < best[0]:
                best = (float(d), part, obstacle)
        return best

