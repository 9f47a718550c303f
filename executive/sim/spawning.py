"""Spawning objects in pybullet and letting them come to rest.

Library objects (`spawn_object`) are written to URDF, dropped 2 mm onto the support in their
designed resting pose and must stay in it; objects of an external set (`spawn_external`) are
stepped until they rest the way they really rest (`settle_until_rest`). Both get the same
friction on every link and come back as a `SpawnedObject` whose link labels say which part a
person holds.
"""

from __future__ import annotations

import math
import tempfile
import uuid
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from executive.sim.bullet import pybullet as p
from executive.sim.object_sets import ExternalObject, HumanBox
from executive.sim.parts import ObjectModel, Part, object_urdf

__all__ = [
    "SpawnedObject",
    "base_link_pose",
    "human_link_indices",
    "human_region_centroid",
    "robot_link_indices",
    "settle_until_rest",
    "spawn_external",
    "spawn_object",
]

# Friction set on every link after loading (the URDF <contact> tags are not applied reliably).
LATERAL_FRICTION = 1.0
SPINNING_FRICTION = 0.005  # m: torsion per newton of normal force
# m: rolling resistance torque per newton of normal force. Zero, though Bullet's cylinders gain
# speed as they roll on a level box and 0.001 m would stop them: see docs/calibration.md for
# what that changed. The table resists rolling from the object's first lift on instead
# (`executive.sim.platform.ROLLING_AFTER_LIFT`).
ROLLING_FRICTION = 0.0

SPAWN_CLEARANCE = 0.002  # m, drop height above the support so the object starts out of contact
SETTLED_SPEED = 0.01  # m/s, fastest link speed that still counts as at rest
TIP_TOLERANCE = math.radians(5.0)  # rad, tilt from the designed resting pose that counts as tipped
SLIDE_TOLERANCE = 0.02  # m, horizontal drift while settling that counts as unexpected
FALL_TOLERANCE = 0.01  # m, lowest point below the support that counts as fallen off
# External objects rest the way they really rest (`settle_until_rest`): stepped until still,
# within a bound, and kept in the pose they came to rest in.
REST_SPEED = 0.005  # m/s, fastest link speed that counts as still
REST_SPIN = 0.05  # rad/s, fastest turning that counts as still
REST_HOLD = 0.25  # s, how long it must stay still to have come to rest
REST_SLOW_SHARE = 0.75  # of the steps in that time slow enough: one-step solver jitter passes
# a body that moved less than this share of the rest speeds over the whole hold has not moved,
# whatever its per-step velocities say: a flat paddle's contacts kicked 27 % of its steps
# while it moved 0.01 mm/s, and it was refused as "still moving at 0 mm/s"
REST_STILL_SHARE = 0.1
NUDGE_SAME = math.radians(0.5)  # rad, back within this of where it first rested after a nudge
_NUDGE_AXIS = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)  # horizontal; nudged at REST_SPIN
REST_BOUND = 3.0  # s, simulated time it may take
EXPLODE_SPEED = 5.0  # m/s, a link faster than this after a 2 mm drop means the physics blew up
SUPPORT_MATCH = 0.005  # m, a fixed box whose top is this close to the support height is the table


@dataclass
class SpawnedObject:
    """An object loaded into a pybullet client.

    Attributes
    ----------
    body_id
        pybullet body unique id.
    model
        The object's model.
    link_labels
        pybullet link index (-1 = base) -> ``"human"`` / ``"robot"``.
    """

    body_id: int
    model: ObjectModel | None
    link_labels: Mapping[int, str] = field(default_factory=dict)
    name: str = ""
    human_box: HumanBox | None = None
    """The part a person holds as a box in the base link frame (objects of an external set
    whose handle is no link of its own); None when the links' labels say it."""
    settle_time: float | None = None
    """External objects: simulated time (s) from the drop until it came to rest."""
    settled_tilt: float | None = None
    """External objects: how far (rad) its vertical axis turned from ``resting_rpy`` while
    it came to rest."""

    def __post_init__(self) -> None:
        if not self.name and self.model is not None:
            self.name = self.model.name


def _link_names(client: int, body_id: int) -> dict[int, str]:
    """pybullet link index (-1 = base) -> URDF link name (matched by name, not file order)."""
    names = {-1: p.getBodyInfo(body_id, physicsClientId=client)[0].decode()}
    for j in range(p.getNumJoints(body_id, physicsClientId=client)):
        names[j] = p.getJointInfo(body_id, j, physicsClientId=client)[12].decode()
    return names


def _set_friction(client: int, body_id: int) -> None:
    """The library's friction on every link (the URDF <contact> tags are not applied
    reliably)."""
    for link in _link_ids(client, body_id):
        p.changeDynamics(body_id, link, lateralFriction=LATERAL_FRICTION,
                         spinningFriction=SPINNING_FRICTION, rollingFriction=ROLLING_FRICTION,
                         frictionAnchor=1, physicsClientId=client)


def _step_for(client: int, seconds: float) -> None:
    """Step the client's simulation for ``seconds`` at its own time step."""
    dt = float(p.getPhysicsEngineParameters(physicsClientId=client)["fixedTimeStep"])
    for _ in range(int(math.ceil(seconds / dt - 1e-9))):
        p.stepSimulation(physicsClientId=client)


def _link_ids(client: int, body_id: int) -> list[int]:
    return [-1, *range(p.getNumJoints(body_id, physicsClientId=client))]


def _max_link_speed(client: int, body_id: int) -> float:
    speeds = [float(np.linalg.norm(p.getBaseVelocity(body_id, physicsClientId=client)[0]))]
    n = p.getNumJoints(body_id, physicsClientId=client)
    if n:
        states = p.getLinkStates(body_id, list(range(n)), computeLinkVelocity=1,
                                 computeForwardKinematics=1, physicsClientId=client)
        speeds += [float(np.linalg.norm(state[6])) for state in states]
    return max(speeds)


def _object_frame_tilt(client: int, body_id: int, base: Part) -> float:
    """Angle (rad) between the object frame's z axis and world z.

    pybullet reports the base's inertial frame, which is the object frame rotated by the
    base part's rpy; undo that rotation first.
    """
    _, q_com = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
    r_com = np.array(p.getMatrixFromQuaternion(q_com)).reshape(3, 3)
    r_inertial = np.array(
        p.getMatrixFromQuaternion(p.getQuaternionFromEuler(base.rpy))).reshape(3, 3)
    r_object = r_com @ r_inertial.T
    return float(math.acos(float(np.clip(r_object[2, 2], -1.0, 1.0))))


def spawn_object(client: int, model: ObjectModel, position_xy: tuple[float, float], yaw: float,
                 support_z: float, urdf_dir: Path, settle_s: float = 1.0) -> SpawnedObject:
    """Load ``model`` resting on a horizontal support and let it settle.

    The URDF is written to a unique file under ``urdf_dir`` (pybullet caches URDFs by path),
    loaded with ``URDF_USE_INERTIA_FROM_FILE`` and a free base, its object frame placed at
    ``(x, y, support_z + 2 mm)`` with the given yaw, friction applied to every link
    (lateral 1.0, spinning 0.005 m, rolling 0, friction anchor on), and the simulation is
    stepped with the client's own time step for ``settle_s``. The client must already have
    gravity and the support; every other body in it is stepped too.

    Parameters
    ----------
    client
        pybullet physics client id.
    model
        Object to load.
    position_xy
        World (x, y) of the object frame origin, m.
    yaw
        Rotation about world z, rad.
    support_z
        Height of the supporting surface, m.
    urdf_dir
        Folder for the generated URDF (created if missing).
    settle_s
        Simulated settling time, s.

    Returns
    -------
    SpawnedObject

    Raises
    ------
    RuntimeError
        If after settling the object still moves (> 1 cm/s), has fallen below the support,
        has tilted more than 5 degrees from its designed resting pose or slid more than 2 cm.
        The body is removed from the simulation before raising.
    """
    if settle_s < 0.0:
        raise ValueError(f"settle_s must be >= 0, got {settle_s}")
    urdf_dir = Path(urdf_dir)
    urdf_dir.mkdir(parents=True, exist_ok=True)
    path = urdf_dir / f"{model.name}_{uuid.uuid4().hex}.urdf"
    path.write_text(object_urdf(model))

    start = (float(position_xy[0]), float(position_xy[1]), float(support_z) + SPAWN_CLEARANCE)
    # Implicit cylinders: the default convex-hull cylinders sink ~1 mm and tilt the object.
    flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER
    body_id = p.loadURDF(str(path), basePosition=start,
                         baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, float(yaw))),
                         useFixedBase=False, flags=flags, physicsClientId=client)
    link_labels = {link: model.part(name).label
                   for link, name in _link_names(client, body_id).items()}
    _set_friction(client, body_id)
    spawned = SpawnedObject(body_id, model, link_labels)

    com0 = np.array(p.getBasePositionAndOrientation(body_id, physicsClientId=client)[0])
    _step_for(client, settle_s)

    speed = _max_link_speed(client, body_id)
    tilt = _object_frame_tilt(client, body_id, model.parts[0])
    com = np.array(p.getBasePositionAndOrientation(body_id, physicsClientId=client)[0])
    lowest = min(p.getAABB(body_id, link, physicsClientId=client)[0][2]
                 for link in _link_ids(client, body_id))
    slide = float(np.linalg.norm(com[:2] - com0[:2]))
    _check_settled(client, body_id, model.name, lowest - support_z, tilt, slide, speed,
                   settle_s, "its resting pose")
    return spawned


def _check_settled(client: int, body_id: int, name: str, drop: float, tilt: float,
                   slide: float, speed: float, settle_s: float, rest: str) -> None:
    """Remove the body and raise RuntimeError if it fell (``drop``: lowest point above the
    support, m), tipped (rad), slid (m) or still moves (m/s) after settling."""
    problem = None
    if drop < -FALL_TOLERANCE:
        problem = f"fell off the support (lowest point {drop:+.3f} m)"
    elif tilt > TIP_TOLERANCE:
        problem = f"tipped {math.degrees(tilt):.1f} deg from {rest}"
    elif slide > SLIDE_TOLERANCE:
        problem = f"slid {slide * 1000.0:.0f} mm while settling"
    elif speed > SETTLED_SPEED:
        problem = f"still moving at {speed:.3f} m/s after {settle_s} s"
    if problem is not None:
        p.removeBody(body_id, physicsClientId=client)
        raise RuntimeError(f"{name} did not settle: {problem}")


def _absolute_mesh_urdf(urdf: Path, folder: Path) -> Path:
    """A copy of ``urdf`` in ``folder`` with every file it names made absolute: pybullet looks
    for a relative mesh in the process's working directory before the URDF's own folder, so a
    relative name could load a file from outside the object set."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(urdf)
    for element in tree.getroot().iter():
        name = element.get("filename")
        if name is not None and not Path(name).is_absolute():
            element.set("filename", str((urdf.parent / name).resolve()))
    out = folder / urdf.name
    tree.write(out)
    return out


def _supports(client: int, support_z: float, skip: int) -> list[tuple[float, ...]]:
    """(x_min, x_max, y_min, y_max) of each fixed, single-link body whose top is at
    ``support_z``: the table(s) an object rests on."""
    rects: list[tuple[float, ...]] = []
    for k in range(p.getNumBodies(physicsClientId=client)):
        body = p.getBodyUniqueId(k, physicsClientId=client)
        if body == skip or p.getNumJoints(body, physicsClientId=client) != 0:
            continue
        if p.getDynamicsInfo(body, -1, physicsClientId=client)[0] != 0.0:
            continue
        lo, hi = p.getAABB(body, -1, physicsClientId=client)
        if abs(hi[2] - support_z) <= SUPPORT_MATCH:
            rects.append((float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])))
    return rects


def _rested(window: deque[tuple[np.ndarray, tuple[float, ...], float]], dt: float) -> bool:
    """Whether the body rested over ``window`` (per step: link centres, base quaternion, and
    its motion: the larger of speed / REST_SPEED and spin / REST_SPIN).

    At rest: on average slower than the rest speeds from the first entry to the last, slow
    (motion < 1) at three steps in four, and slow and not speeding up at the end (the median
    motion of the last quarter at most 0.5, and at most the whole window's + 0.1; the first
    quarter may still hold the landing). A contact's solver jitter kicks the
    velocity of a body that does not move for one step in several: it does not count, nor,
    on a body that moved less than a tenth of the rest speeds over the window
    (`REST_STILL_SHARE`), does it matter how many steps it kicks or how hard its readings
    jitter at the end. A tool balanced where it was dropped starts to tip over slowly and
    ever faster: that does (and the nudge after a first rest makes it move).
    """
    span = (len(window) - 1) * dt
    coms0, q0, _ = window[0]
    coms1, q1, _ = window[-1]
    moved = float(np.max(np.linalg.norm(coms1 - coms0, axis=1)))
    turned = 2.0 * math.acos(min(1.0, abs(float(np.dot(q0, q1)))))
    motion = np.array([m for _, _, m in list(window)[1:]])
    quarter = max(1, len(motion) // 4)
    still = (moved < REST_STILL_SHARE * REST_SPEED * span
             and turned < REST_STILL_SHARE * REST_SPIN * span)
    return bool(moved < REST_SPEED * span and turned < REST_SPIN * span
                and (still or (np.mean(motion < 1.0) >= REST_SLOW_SHARE
                               and np.median(motion[-quarter:])
                               <= min(0.5, np.median(motion) + 0.1))))


def settle_until_rest(client: int, body_id: int, name: str, support_z: float,
                      max_settle_s: float = REST_BOUND) -> tuple[float, float]:
    """Step the client until ``body_id`` comes to rest; it stays in the pose it rests in.

    At rest: every link slower than 5 mm/s and the body turning slower than 0.05 rad/s for
    0.25 s: on average over that time (each link's displacement, the base's rotation), at
    three steps in four (a contact's one-step solver jitter, which kicks the velocity of a
    body that does not move, passes) and not speeding up (a tool balanced where it was
    dropped, slowly starting to tip over, has not come to rest). Once it rests it is nudged
    (0.05 rad/s about a horizontal axis) and stepped until it rests again, so a tool the
    symmetric drop left balanced (an unstable rest pybullet can hold for a second) tips over
    now rather than during the session. The table is every fixed
    single-link body whose top is within 5 mm of ``support_z``; with none found only the fall
    below it is checked.

    Returns
    -------
    (settle_time, tilt)
        When it came to rest (the last step it moved faster than the rest speeds, s after
        the drop; before the nudge when the nudge left it where it was) and how far its
        vertical axis turned meanwhile (rad).

    Raises
    ------
    RuntimeError
        One line naming the object, after removing it from the simulation, when it does not
        come to rest within ``max_settle_s``, leaves the table (its centre of mass more than
        1 cm below the table top, or beyond the table's edges) or explodes
        (a link faster than 5 m/s, or a pose or velocity that is not finite).
    """
    if not max_settle_s > 0.0:
        raise ValueError(f"max_settle_s must be > 0, got {max_settle_s}")
    dt = float(p.getPhysicsEngineParameters(physicsClientId=client)["fixedTimeStep"])
    links = _link_ids(client, body_id)
    masses = np.array([p.getDynamicsInfo(body_id, li, physicsClientId=client)[0]
                       for li in links])
    supports = _supports(client, support_z, body_id)
    _, orn0 = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
    r0 = np.array(p.getMatrixFromQuaternion(orn0)).reshape(3, 3)

    def refuse(problem: str) -> None:
        p.removeBody(body_id, physicsClientId=client)
        raise RuntimeError(f"{name} {problem}")

    hold = max(1, int(math.ceil(REST_HOLD / dt - 1e-9)))
    window: deque[tuple[np.ndarray, tuple[float, ...], float]] = deque(maxlen=hold + 1)
    speed = spin = last_moving = 0.0
    first_rest: tuple[float, np.ndarray] | None = None
    for step in range(1, int(math.ceil(max_settle_s / dt - 1e-9)) + 1):
        p.stepSimulation(physicsClientId=client)
        t = step * dt
        pos, orn = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
        lin, ang = p.getBaseVelocity(body_id, physicsClientId=client)
        coms, speeds = [np.asarray(pos, dtype=float)], [float(np.linalg.norm(lin))]
        if len(links) > 1:
            for state in p.getLinkStates(body_id, links[1:], computeLinkVelocity=1,
                                         computeForwardKinematics=1, physicsClientId=client):
                coms.append(np.asarray(state[0], dtype=float))
                speeds.append(float(np.linalg.norm(state[6])))
        spin = float(np.linalg.norm(ang))
        speed = max(speeds)
        if not (np.all(np.isfinite(coms)) and np.all(np.isfinite(orn)) and math.isfinite(speed)
                and math.isfinite(spin)):
            refuse(f"explodes: its pose or velocity is not finite after {t:.2f} s")
        if speed > EXPLODE_SPEED:
            refuse(f"explodes: a link moved at {speed:.1f} m/s (over {EXPLODE_SPEED:g} m/s) "
                   f"after {t:.2f} s")
        # the centre of mass, not the AABB: a compound (convex-decomposed) link's AABB is its
        # local box turned, which dips below the table when a tilted tool rests on it
        com = (masses[:, None] * np.asarray(coms)).sum(axis=0) / masses.sum()
        if com[2] < support_z - FALL_TOLERANCE:
            refuse(f"left the table: its centre of mass fell {(support_z - com[2]) * 1000:.0f} "
                   f"mm below the table top after {t:.2f} s")
        if supports and not any(x0 <= com[0] <= x1 and y0 <= com[1] <= y1
                                for x0, x1, y0, y1 in supports):
            refuse(f"left the table: its centre of mass went over the edge at "
                   f"({com[0]:.3f}, {com[1]:.3f}) m after {t:.2f} s")
        motion = max(speed / REST_SPEED, spin / REST_SPIN)
        last_moving = last_moving if motion < 1.0 else t
        window.append((np.asarray(coms), tuple(orn), motion))
        if len(window) > hold and _rested(window, dt):
            r1 = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            if first_rest is None:
                # nudge it and let it rest again: a tool balanced where it was dropped (an
                # unstable rest the symmetric drop can hold for a second) tips over now,
                # not later in the session
                first_rest = (last_moving, r1)
                lin_now, ang_now = p.getBaseVelocity(body_id, physicsClientId=client)
                p.resetBaseVelocity(body_id, lin_now,
                                    np.asarray(ang_now) + REST_SPIN * _NUDGE_AXIS,
                                    physicsClientId=client)
                window.clear()
                continue
            tilt = math.acos(float(np.clip((r1 @ r0.T)[2, 2], -1.0, 1.0)))
            back = math.acos(float(np.clip((np.trace(r1 @ first_rest[1].T) - 1.0) / 2.0,
                                           -1.0, 1.0)))
            # back where the nudge found it: it had come to rest then
            return (first_rest[0] if back < NUDGE_SAME else last_moving), tilt
    refuse(f"did not come to rest within {max_settle_s:g} s (still moving at "
           f"{speed * 1000:.0f} mm/s, turning at {spin:.2f} rad/s)")
    raise AssertionError("unreachable")  # refuse raised


def spawn_external(client: int, obj: ExternalObject, position_xy: tuple[float, float],
                   yaw: float, support_z: float,
                   max_settle_s: float = REST_BOUND) -> SpawnedObject:
    """Load an object of an external set onto a horizontal support and let it come to rest.

    The base link is turned to the object's ``resting_rpy`` and then by ``yaw`` about world z,
    placed at (x, y) with its lowest point 2 mm above ``support_z``, given the library's
    friction, and stepped until it rests (`settle_until_rest`, at most ``max_settle_s``): a
    tool whose natural rest is tilted, or whose heavy head creeps for a while, is kept in the
    pose it comes to rest in. ``settle_time`` and ``settled_tilt`` say how it went.

    Raises
    ------
    RuntimeError
        When pybullet cannot load the URDF, or the object never comes to rest within the
        bound, leaves the table or explodes (it is removed first; one line naming it).
    """
    q_rest = p.getQuaternionFromEuler(obj.resting_rpy)
    q_yaw = p.getQuaternionFromEuler((0.0, 0.0, float(yaw)))
    _, orientation = p.multiplyTransforms((0, 0, 0), q_yaw, (0, 0, 0), q_rest)
    try:
        with tempfile.TemporaryDirectory(prefix="handover-urdf-") as tmp:
            body_id = p.loadURDF(str(_absolute_mesh_urdf(Path(obj.urdf), Path(tmp))),
                                 basePosition=(0.0, 0.0, 0.0),
                                 baseOrientation=orientation, useFixedBase=False,
                                 flags=p.URDF_USE_INERTIA_FROM_FILE
                                 | p.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=client)
    except p.error as exc:
        raise RuntimeError(f"{obj.name}: pybullet could not load {obj.urdf} ({exc})") from None
    links = _link_ids(client, body_id)
    lowest = min(p.getAABB(body_id, li, physicsClientId=client)[0][2] for li in links)
    pos, orn = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
    start = (float(position_xy[0]) + pos[0], float(position_xy[1]) + pos[1],
             pos[2] - lowest + float(support_z) + SPAWN_CLEARANCE)
    p.resetBasePositionAndOrientation(body_id, start, orn, physicsClientId=client)
    labels = {li: ("human" if name in obj.human_links else "robot")
              for li, name in _link_names(client, body_id).items()}
    _set_friction(client, body_id)
    settle_time, tilt = settle_until_rest(client, body_id, obj.name, float(support_z),
                                          max_settle_s)
    return SpawnedObject(body_id, None, labels, name=obj.name, human_box=obj.human_box,
                         settle_time=settle_time, settled_tilt=tilt)


def base_link_pose(client: int, spawned: SpawnedObject) -> np.ndarray:
    """T_world_base: the (4, 4) pose of the object's URDF base link frame, m.

    pybullet reports the base's inertial frame; the link frame is that less the inertial
    offset the URDF gives.
    """
    pos, orn = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=client)
    info = p.getDynamicsInfo(spawned.body_id, -1, physicsClientId=client)
    inv_pos, inv_orn = p.invertTransform(info[3], info[4])
    link_pos, link_orn = p.multiplyTransforms(pos, orn, inv_pos, inv_orn)
    T = np.eye(4)
    T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(link_orn)).reshape(3, 3)
    T[:3, 3] = link_pos
    return T


def human_link_indices(spawned: SpawnedObject) -> tuple[int, ...]:
    """pybullet link indices (-1 = base) of the human-labelled parts, sorted."""
    return tuple(sorted(k for k, label in spawned.link_labels.items() if label == "human"))


def robot_link_indices(spawned: SpawnedObject) -> tuple[int, ...]:
    """pybullet link indices (-1 = base) of the robot-labelled parts, sorted."""
    return tuple(sorted(k for k, label in spawned.link_labels.items() if label == "robot"))


def human_region_centroid(client: int, spawned: SpawnedObject) -> np.ndarray:
    """World-frame centre (m, shape (3,)) of the part a person holds: the mass-weighted centre
    of the human-labelled links, or the centre of the human box."""
    if spawned.human_box is not None:
        T = base_link_pose(client, spawned)
        return T[:3, :3] @ np.asarray(spawned.human_box.center) + T[:3, 3]
    total = 0.0
    acc = np.zeros(3)
    for link in human_link_indices(spawned):
        mass = float(p.getDynamicsInfo(spawned.body_id, link, physicsClientId=client)[0])
        if link == -1:
            pos = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=client)[0]
        else:
            pos = p.getLinkState(spawned.body_id, link, computeForwardKinematics=True,
                                 physicsClientId=client)[0]
        acc += mass * np.asarray(pos, dtype=float)
        total += mass
    if total <= 0.0:
        raise ValueError(f"{spawned.name} has no human-labelled links")
    return acc / total
