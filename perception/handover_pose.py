"""The handover pose: the paper's ergonomic position, the object's orientation and the tool pose.

Position: the cheapest posture of the person's arm (``perception.ergonomics``) whose hand point
the robot can serve. Orientation: the held object is turned so that the direction from the centre
of PC_robot to the centre of PC_human points towards the person, and among the rotations about
that direction we prefer the one whose approach axis (gripper towards object) points most towards
the person too, i.e. the gripper stays on the robot's side of the object and leaves the person's
hand room, as far as reachability allows.

The held object's weight must not turn it out of the fingers (beyond the paper). Two pads
resist a turn about their closing axis only with torsional friction, which a pinch on a small or
round part hardly has; a turn about an axis across the pads meets their normal forces, over a
contact that may be short. So when the object's estimated weight, with its lever the whole
distance from the grasp to the centre of mass, could turn it with more than
``max_twist_torque`` (a light or short object is served as the paper has it):

- the far end is first presented dipped below the horizontal by ``dips_deg`` (largest first,
  then level): the lever shrinks with the cosine, and a long object's far end keeps clear of
  the person's torso;
- each direction first admits only rotations whose weight torque about the closing axis
  (`closing_axis_lever` times the weight) stays under ``max_twist_torque``; among rotations
  that leave the person about as much room (approach alignments within ``roll_tie`` of the
  best) the least twisted comes first;
- each (dip, twist limit) pair searches the postures by cost in turn, so a dipped, untwisted
  hold at a costlier posture comes before a level or twisted one at the cheapest: keeping
  hold of the object comes before the person's effort. Only when no posture can be served
  with the limit is it dropped, and the target says so (``details["twist_limited"]``, with
  ``details["dip_deg"]``).

A 0.5 kg bottle held by its cap 11 cm above its centre of mass, laid level with the closing axis
horizontal, twisted out of the fingers in the carry; level with the closing axis vertical it
still slipped; dipped 30 degrees with the closing axis vertical it was handed over.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from perception.ergonomics import (
    ArmModelOptions,
    PostureGrid,
    best_feasible_posture,
    evaluate_postures,
)
from perception.exceptions import NoFeasibleHandoverError
from perception.types import GRAVITY, FloatArray, HandoverTarget, HumanKeypoints


@dataclass(frozen=True)
class HandoverPoseOptions:
    """Distances in metres."""

    n_rolls: int = 12  # rotations about the handover direction tried, evenly spaced
    table_clearance: float = 0.05  # the held object's lowest point stays this far above the table
    body_clearance: float = 0.20  # ... and this far in front of the shoulder, along the plane
    max_checks: int = 300
    roll_tie: float = 0.1  # approach alignments (cosines) this close leave the same room
    max_twist_torque: float = 0.25  # weight torque about the closing axis, N m (calibration.md)
    dips_deg: tuple[float, ...] = (30.0,)  # far-end dips tried first for a heavy lever, deg
    # the last relaxation: the cheapest postures' hand points moved this far towards the
    # robot (the person leans in), each over this many postures
    nearer_m: tuple[float, ...] = (0.05, 0.10, 0.15)
    nearer_checks: int = 40
    # distinct tool poses asked of IK over the whole search, and how many of them are kept for
    # the nearer hand points (shared evenly between them): a failed IK query costs 10-20 ms,
    # so this bounds the search to about a second where nothing can be served
    max_ik: int = 60
    nearer_ik: int = 21
    arm: ArmModelOptions = ArmModelOptions()

    def __post_init__(self) -> None:
        if self.n_rolls < 1 or self.max_checks < 1:
            raise ValueError("n_rolls and max_checks must be >= 1")
        if not (np.isfinite(self.roll_tie) and 0.0 <= self.roll_tie <= 2.0):
            raise ValueError(f"roll_tie must be in [0, 2], got {self.roll_tie!r}")
        if not (np.isfinite(self.max_twist_torque) and self.max_twist_torque > 0.0):
            raise ValueError(f"max_twist_torque must be finite and > 0 N m, got "
                             f"{self.max_twist_torque!r}")
        if not all(np.isfinite(d) and 0.0 < d < 90.0 for d in self.dips_deg):
            raise ValueError(f"dips_deg must lie in (0, 90) deg, got {self.dips_deg!r}")
        if not all(np.isfinite(d) and 0.0 < d <= 0.5 for d in self.nearer_m):
            raise ValueError(f"nearer_m must lie in (0, 0.5] m, got {self.nearer_m!r}")
        if self.nearer_checks < 1:
            raise ValueError("nearer_checks must be >= 1")
        if not 0 <= self.nearer_ik < self.max_ik:
            raise ValueError(f"need 0 <= nearer_ik < max_ik, got {self.nearer_ik!r} and "
                             f"{self.max_ik!r}")


def clear_of(T_world_tool: FloatArray, refused_world: FloatArray, clearance: float) -> bool:
    """Whether a tool pose keeps ``clearance`` (m) from every refused tool position.

    Parameters
    ----------
    T_world_tool : (4, 4) the candidate tool pose, world frame.
    refused_world : (K, 3) positions of refused tool poses, world frame, m (K may be 0).
    clearance : m, >= 0.
    """
    refused = np.asarray(refused_world, float).reshape(-1, 3)
    if not (np.isfinite(clearance) and clearance >= 0.0):
        raise ValueError(f"clearance must be finite and >= 0 m, got {clearance!r}")
    if not len(refused):
        return True
    d = np.linalg.norm(refused - np.asarray(T_world_tool, float)[:3, 3], axis=1)
    return bool(d.min() >= clearance)


def _unit(v: FloatArray, what: str) -> FloatArray:
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-6:
        raise ValueError(f"{what} is degenerate (norm {n:.2e})")
    return v / n


def handover_direction(keypoints: HumanKeypoints, hand_point: FloatArray,
                       dip_deg: float = 0.0) -> FloatArray:
    """Unit direction from the hand point towards the person's shoulder: horizontal, or
    ``dip_deg`` below it."""
    d = keypoints.shoulder - hand_point
    d = _unit(np.array([d[0], d[1], 0.0]), "direction from the hand point to the shoulder")
    dip = np.radians(dip_deg)
    return np.array([d[0] * np.cos(dip), d[1] * np.cos(dip), -np.sin(dip)])


def closing_axis_lever(R_world_tool: FloatArray, com_tool: FloatArray) -> float:
    """Lever of the held object's weight about the closing axis (tool x) through the tool
    point, m: the weight's torque about that axis over the weight, with the centre of mass at
    ``com_tool`` (tool frame, m) and gravity along -z world."""
    R = np.asarray(R_world_tool, float)
    r = R @ np.asarray(com_tool, float)
    return abs(float(np.cross(r, [0.0, 0.0, -1.0]) @ R[:, 0]))


def tool_orientations(
    v_tool: FloatArray, direction: FloatArray, n_rolls: int,
    com_tool: FloatArray | None = None, tie: float = 0.1,
) -> list[FloatArray]:
    """Rotations R_world_tool that map ``v_tool`` (tool frame) onto ``direction`` (world),
    ordered by how far their approach axis points along ``direction`` (best first). With
    ``com_tool`` (the held object's centre of mass, tool frame, m), those within ``tie`` of the
    best alignment come first, least `closing_axis_lever` first."""
    v = _unit(v_tool, "object direction in the tool frame")
    d = _unit(direction, "handover direction")
    if float(v @ d) < -1.0 + 1e-9:  # opposite: align_vectors' rotation is arbitrary there
        perp = np.cross(v, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(v, [0.0, 1.0, 0.0])
        flip = Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp))
        # within the band, -v is up to ~4.5e-5 rad off d: turn it the rest of the way
        fix, _ = Rotation.align_vectors(d[None, :], flip.apply(v)[None, :])
        base = fix * flip
    else:
        base, _ = Rotation.align_vectors(d[None, :], v[None, :])
    out = []
    for k in range(n_rolls):
        roll = Rotation.from_rotvec(d * (2 * np.pi * k / n_rolls))
        out.append((roll * base).as_matrix())
    out.sort(key=lambda R: -float(R[:, 2] @ d))
    if com_tool is not None:
        best = float(out[0][:, 2] @ d)
        near = [R for R in out if float(R[:, 2] @ d) >= best - tie]
        near.sort(key=lambda R: closing_axis_lever(R, com_tool))  # stable: alignment next
        out = near + out[len(near):]
    return out


def tool_pose(R_world_tool: FloatArray, c_human_tool: FloatArray, hand_point: FloatArray
              ) -> FloatArray:
    """Tool pose that puts the person's region centre (given in the tool frame) at the hand."""
    T = np.eye(4)
    T[:3, :3] = R_world_tool
    T[:3, 3] = hand_point - R_world_tool @ c_human_tool
    return T


def compute_handover_target(
    keypoints: HumanKeypoints,
    robot_base: FloatArray,
    c_human_tool: FloatArray,
    c_robot_tool: FloatArray,
    reach: Callable[[FloatArray], FloatArray | None],
    table_top: float,
    object_points_tool: FloatArray | None = None,
    options: HandoverPoseOptions | None = None,
    mass: float | None = None,
) -> HandoverTarget:
    """Search the person's postures by cost and return the first the robot can serve.

    Parameters
    ----------
    keypoints : the person's shoulder, elbow and wrist, world frame.
    robot_base : (3,) the robot's base point, world frame, m.
    c_human_tool, c_robot_tool : (3,) centres of PC_human and PC_robot in the tool frame of the
        grasp that holds the object, m.
    reach : IK of a tool pose; returns the joint vector or None when unreachable. It must be a
        function of the pose alone: each distinct pose is asked once, and a later pass that
        meets the same pose again reuses the answer.
    table_top : world z of the table surface, m.
    object_points_tool : (N, 3) the held object's cloud in the tool frame, m; without it the
        object is taken as the two region centres only. Its centroid stands for the centre of
        mass.
    mass : the held object's estimated mass, kg; without it the weight's twist is not limited.

    Raises
    ------
    NoFeasibleHandoverError
        When no posture within the budget gives a reachable, clear hand point.
    """
    opts = options or HandoverPoseOptions()
    grid = evaluate_postures(keypoints, np.asarray(robot_base, float), opts.arm)
    v_tool = np.asarray(c_human_tool, float) - np.asarray(c_robot_tool, float)
    found: dict[str, object] = {}
    shoulder = keypoints.shoulder
    if object_points_tool is None:
        pts = np.vstack([c_human_tool, c_robot_tool]).astype(float)
    else:
        pts = np.asarray(object_points_tool, float)
    floor = table_top + opts.table_clearance
    com_tool = pts.mean(axis=0)
    if mass is not None and not (np.isfinite(mass) and mass >= 0.0):
        raise ValueError(f"mass must be finite and >= 0 kg, got {mass!r}")
    # the weight's torque about the grasp at worst (its lever the whole distance to the centre
    # of mass) decides whether it can turn the object in the fingers at all; a light or short
    # object is served as the paper has it
    max_lever = np.inf if not mass else opts.max_twist_torque / (mass * GRAVITY)
    heavy = float(np.linalg.norm(com_tool)) > max_lever
    if heavy:
        dips = (*sorted(opts.dips_deg, reverse=True), 0.0)
        passes = [(dip, max_lever) for dip in dips] + [(dip, np.inf) for dip in dips]
    else:
        passes = [(0.0, np.inf)]
    twist_com = com_tool if heavy else None
    # the unlimited passes meet again every pose the limited ones tried: IK is the cost
    answers: dict[bytes, FloatArray | None] = {}
    ik_limit = [opts.max_ik - opts.nearer_ik]  # raised to max_ik for the nearer hand points

    def reach_once(T: FloatArray) -> FloatArray | None:
        key = np.ascontiguousarray(T, dtype=float).tobytes()
        if key not in answers:
            if len(answers) >= ik_limit[0]:
                raise _OutOfBudget
            answers[key] = reach(T)
        return answers[key]

    def feasible_with(dip: float, limit: float) -> Callable[[FloatArray], bool]:
        def feasible(hand: FloatArray) -> bool:
            if hand[2] < floor or float((hand - shoulder) @ grid.u) < opts.body_clearance:
                return False
            d = handover_direction(keypoints, hand, dip)
            orientations = tool_orientations(v_tool, d, opts.n_rolls, twist_com, opts.roll_tie)
            for R in orientations:
                lever = closing_axis_lever(R, com_tool)
                if lever > limit:
                    continue
                T = tool_pose(R, c_human_tool, hand)
                if float((pts @ R.T)[:, 2].min()) + T[2, 3] < floor:
                    continue
                q = reach_once(T)
                if q is not None:
                    found.update(T=T, q=q, alignment=float(R[:, 2] @ d), lever=lever, dip=dip,
                                 limited=bool(np.isfinite(limit)) or not heavy,
                                 best_alignment=float(orientations[0][:, 2] @ d))
                    return True
            return False
        return feasible

    # a pass per (dip, twist limit), each over the postures by cost: holding the object
    # comes before the person's effort; then the cheapest postures with the hand nearer the
    # robot
    # postures whose hand is below the floor or behind the body are never asked about: they
    # would spend the budget of checks on places no tool pose is tried at
    servable = _servable(grid, floor, shoulder, opts.body_clearance)
    attempts = [(servable, dip, limit, opts.max_checks, 0.0) for dip, limit in passes]
    attempts += [(_servable(_shifted(grid, shift), floor, shoulder, opts.body_clearance),
                  0.0, np.inf, opts.nearer_checks, shift) for shift in opts.nearer_m]
    errors: list[str] = []
    idx, used, nearer = -1, grid, 0.0
    out_of_budget = False
    for attempt in attempts:
        used, dip, limit, checks, nearer = attempt
        if nearer:
            share = opts.nearer_ik // len(opts.nearer_m)
            ik_limit[0] = min(opts.max_ik, len(answers) + share)
        elif out_of_budget:
            continue
        if not len(used.cost):
            errors.append(f"no posture puts the hand {opts.table_clearance:.2f} m above the "
                          f"table and {opts.body_clearance:.2f} m in front of the shoulder")
            continue
        try:
            idx = best_feasible_posture(used, feasible_with(dip, limit), max_checks=checks)
            break
        except NoFeasibleHandoverError as exc:
            errors.append(str(exc))
        except _OutOfBudget:
            out_of_budget = True
            errors.append(f"no feasible hand point within {ik_limit[0]} IK queries")
    else:
        raise NoFeasibleHandoverError(errors[0] + f"; nor with the hand up to "
                                      f"{max(opts.nearer_m):.2f} m nearer the robot")
    if "T" not in found:  # pragma: no cover - best_feasible_posture raises first
        raise NoFeasibleHandoverError("no feasible posture")
    relaxed = [name for name, on in (
        ("posture", float(used.cost[idx]) > float(grid.cost.min())),
        ("roll", float(found["alignment"]) < float(found["best_alignment"])  # type: ignore[arg-type]
         - opts.roll_tie),
        ("twist", not found["limited"]),
        ("nearer", nearer > 0.0)) if on]
    return HandoverTarget(
        hand_point=used.hand_points[idx].copy(),
        T_world_tool=np.asarray(found["T"]),
        q_robot=np.asarray(found["q"]),
        posture=(float(used.theta1[idx]), float(used.theta2[idx])),
        cost=float(used.cost[idx]),
        details={
            "approach_alignment": float(found["alignment"]),  # type: ignore[arg-type]
            "closing_axis_lever_m": float(found["lever"]),  # type: ignore[arg-type]
            "twist_limited": bool(found["limited"]),
            "dip_deg": float(found["dip"]),  # type: ignore[arg-type]
            "unconstrained_cost": float(grid.cost.min()),
            # what was given up against the ergonomic optimum, in the order it is given up
            "relaxed": ", ".join(relaxed) or "none",
            "nearer_m": nearer,
            "ik_queries": float(len(answers)),  # distinct poses IK was asked for
        },
    )


class _OutOfBudget(Exception):
    """The search asked IK for as many distinct poses as it may."""


def _servable(grid: PostureGrid, floor: float, shoulder: FloatArray,
              body_clearance: float) -> PostureGrid:
    """The postures of ``grid`` whose hand is at least at ``floor`` (world z, m) and
    ``body_clearance`` (m) in front of the shoulder along the task plane, in grid order."""
    keep = ((grid.hand_points[:, 2] >= floor)
            & ((grid.hand_points - shoulder) @ grid.u >= body_clearance))
    return replace(grid, theta1=grid.theta1[keep], theta2=grid.theta2[keep],
                   torque_cost=grid.torque_cost[keep],
                   displacement_cost=grid.displacement_cost[keep], cost=grid.cost[keep],
                   hand_points=grid.hand_points[keep], elbow_points=grid.elbow_points[keep])


def _shifted(grid: PostureGrid, shift: float) -> PostureGrid:
    """``grid`` with every hand point ``shift`` metres further along the task plane's axis
    towards the robot (the person leans in); the costs are the postures' own."""
    return replace(grid, hand_points=grid.hand_points + shift * grid.u)
