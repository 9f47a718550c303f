"""The handover ranking as the tree uses it: the paper's selection rule on the candidates
worth trying, then the tree's preferences, each a stable reordering.

1. Candidates below a quality floor are left out (the paper's score ignores grasp quality),
   unless that leaves no grasp in the robot's region; then all are ranked.
2. `perception.grasp_selection.rank_grasps` in the configured mode (the paper's A3 by default);
   optionally widened (A3 only): after G_robot, every other grasp outside G_human in the
   same score's order (the paper's A2 set), so a part the coarse grounding named neither the
   person's nor the robot's still offers its grasps.
3. Optionally, grasps that approach from the person's side are moved behind the others, and
   then those the handover pose would present with the gripper facing back at the robot
   (`perception.approach_side`).
4. Optionally, grasps whose open fingers a person's pull would jam against are moved last
   (`perception.release_exit`).
5. With the object's estimated load, every grasp gets the pad force it needs, and grasps that
   need more than the gripper has are moved last (`perception.grasp_load`).
6. Grasps near a grasp that closed on nothing, or whose approach was blocked, on an earlier look
   are dropped (`near_twins`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from perception.approach_side import approach_side_first, presentable_first
from perception.exceptions import NoGraspError
from perception.grasp_load import LoadOptions, holdable_first
from perception.grasp_selection import GraspSelectionOptions, SelectionMode, rank_grasps
from perception.release_exit import releasable_first
from perception.types import FloatArray, Grasp, GraspRanking, LoadEstimate, Regions

REGION_EPS = GraspSelectionOptions().eps
"""The region test's distance (the paper's eps, 0.02 m)."""


@dataclass(frozen=True)
class HandoverChoiceOptions:
    """Attributes
    ----------
    mode : the selection rule (paper's "A3" by default; see `rank_grasps`)
    min_quality : quality floor in [0, 1] of the candidates ranked first
    approach_side : move grasps approaching from the person's side behind the others
    presentable : move grasps whose approach points back against the robot-to-person
        direction of the object behind the others
    widen : (mode A3) rank the grasps outside both regions after G_robot's, as A2 would
    releasable : move grasps a pull would jam in the open fingers last
    load : the gripper and friction model for grip forces; None: no forces, no reordering
    command_forces : with ``load``, command each grasp's needed force; off, only rank last
        the grasps that need more than ``load.max_force``, the force the gripper closes
        with when none is asked for
    clear_margin : when set, grasps whose point lies within the region test's 0.02 m plus
        this margin of PC_human rank after the others, m: the person's part may reach that far
        beyond the grounded region (the geometric grounder's cells stop 0.03 m short of the
        robot's part). When no candidate above ``min_quality`` keeps that clear, those of
        quality >= ``clear_min_quality`` are ranked too. None: no such preference
    clear_min_quality : the quality floor in [0, 1] of that second ranking
    twin_distance : a grasp whose point is this close to a missed one's, m, ...
    twin_angle_deg : ... with approach and closing axes this close (the closing axis either
        way), deg, is its near twin
    """

    mode: SelectionMode = "A3"
    min_quality: float = 0.4
    approach_side: bool = False
    presentable: bool = False
    widen: bool = False
    releasable: bool = True
    load: LoadOptions | None = None
    command_forces: bool = True
    clear_margin: float | None = None
    clear_min_quality: float = 0.0
    twin_distance: float = 0.02
    twin_angle_deg: float = 30.0


def handover_ranking(grasps: Sequence[Grasp], regions: Regions, seed: int,
                     options: HandoverChoiceOptions | None = None,
                     source_note: str | None = None,
                     load: LoadEstimate | None = None,
                     missed: Sequence[FloatArray] = ()) -> tuple[GraspRanking, list[Grasp]]:
    """Rank ``grasps`` (world frame) for the handover with ``regions``' clouds;
    ``source_note`` (where the candidates came from) leads the ranking's notes; with ``load``
    (the object's estimated mass and centre of mass) and ``options.load``, grip forces too;
    the near twins of the ``missed`` grasp poses (world frame) are left out.

    Returns
    -------
    (ranking, ranked_from) : the ranking, its ``fallback`` noting every departure from the
        plain rule, and the candidate list its indices refer to.

    Raises
    ------
    NoGraspError
        When no candidate lies in the robot's region (in the modes that need it), or every
        one that does is a near twin of a missed grasp.
    """
    opts = options or HandoverChoiceOptions()
    good = [g for g in grasps if g.quality >= opts.min_quality]
    notes: list[str] = [source_note] if source_note else []
    ranked_from = good
    widen = opts.widen and opts.mode in ("A3", "B2")

    def rank(candidates: list[Grasp]) -> GraspRanking:
        if not widen:
            return rank_grasps(candidates, regions.pc_human, regions.pc_robot, mode=opts.mode,
                               rng=seed)
        wide = rank_grasps(candidates, regions.pc_human, regions.pc_robot, mode="A2", rng=seed)
        robot = set(wide.robot_indices)
        outside = np.array([i not in robot for i in wide.ranked_indices], dtype=bool)
        if outside.all() and wide.grasps:
            notes.append(f"no robot-region grasp: the {len(wide.grasps)} grasps outside the "
                         "person's region ranked")
        elif outside.any():
            notes.append(f"{int(outside.sum())} grasps outside both regions ranked after the "
                         "robot region's")
        ranked = wide.moved_behind(outside)
        # A3's reading of the fields: G_robot ranked, best first
        return replace(ranked, mode=opts.mode, robot_indices=tuple(
            i for i in ranked.ranked_indices if i in robot))

    try:
        ranking = rank(good)
    except NoGraspError as exc:
        if len(good) == len(grasps):
            raise
        low = (f"no robot-region grasp of quality >= {opts.min_quality:.2f} ({exc}): all "
               "ranked")
        ranked_from = list(grasps)
        ranking = rank(ranked_from)
        notes.append(low)
    reach = None if opts.clear_margin is None or len(regions.pc_human) == 0 else \
        REGION_EPS + opts.clear_margin
    if reach is not None and not clear_of(ranking.grasps, regions.pc_human, reach).any():
        lower = [g for g in grasps if g.quality >= opts.clear_min_quality]
        if len(lower) > len(ranked_from):
            try:
                wider = rank(lower)
            except NoGraspError:
                wider = None
            if wider is not None and clear_of(wider.grasps, regions.pc_human, reach).any():
                ranking, ranked_from = wider, lower
                notes.append(f"no grasp of quality >= {opts.min_quality:.2f} keeps "
                             f"{reach:.2f} m from the person's region: those of quality >= "
                             f"{opts.clear_min_quality:.2f} ranked")
    if opts.approach_side:
        ranking, moved = approach_side_first(ranking, regions.pc_human)
        if moved:
            notes.append(f"{moved} grasps approaching from the person's side ranked behind")
    if opts.presentable:
        ranking, moved = presentable_first(ranking, regions.pc_human, regions.pc_robot)
        if moved:
            notes.append(f"{moved} grasps the handover would present facing the robot ranked "
                         "behind")
    if opts.releasable:
        ranking, moved = releasable_first(ranking, regions.pc_human, regions.pc_robot)
        if moved:
            notes.append(f"{moved} grasps a pull would jam against a finger or the palm ranked "
                         "last")
    if load is not None and opts.load is not None:
        ranking, moved = holdable_first(ranking, load, opts.load, opts.command_forces)
        if moved:
            notes.append(f"{moved} grasps that need more than {opts.load.max_force:.0f} N to "
                         f"hold {load.mass:.2f} kg ranked last")
    if reach is not None and ranking.grasps:
        near = ~clear_of(ranking.grasps, regions.pc_human, reach)
        if near.any() and not near.all():
            ranking = ranking.moved_behind(near)
            notes.append(f"{int(near.sum())} grasps within {reach:.2f} m of the person's "
                         "region ranked behind")
    if missed:
        twins = near_twins(ranking.grasps, missed, opts.twin_distance, opts.twin_angle_deg)
        if twins.all():
            raise NoGraspError(f"all {len(twins)} ranked grasps are near twins of "
                               f"{len(missed)} that failed earlier (closed on nothing, or an "
                               "approach blocked)")
        if twins.any():
            ranking = ranking.kept(~twins)
            notes.append(f"{int(twins.sum())} near twins of grasps that failed earlier "
                         "left out")
    for note in notes:
        ranking.fallback = f"{ranking.fallback}; {note}" if ranking.fallback else note
    return ranking, ranked_from


def clear_of(grasps: Sequence[Grasp], cloud: FloatArray, reach: float) -> np.ndarray:
    """Which of ``grasps`` (world frame) have their point at least ``reach`` m from every
    point of ``cloud`` ((N, 3), world frame); all of them for an empty cloud."""
    if not grasps:
        return np.zeros(0, dtype=bool)
    pts = np.asarray(cloud, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return np.ones(len(grasps), dtype=bool)
    T = np.stack([np.asarray(g.T_world_grasp, float)[:3, 3] for g in grasps])
    return np.asarray(cKDTree(pts).query(T, k=1)[0] >= reach)


def near_twins(grasps: Sequence[Grasp], missed: Sequence[FloatArray], distance: float = 0.02,
               angle_deg: float = 30.0) -> np.ndarray:
    """Which of ``grasps`` are near twins of a ``missed`` pose (4x4, world frame): grasp
    points within ``distance`` m, approach axes within ``angle_deg`` and closing axes within
    ``angle_deg`` either way (a grasp turned half a turn about its approach is the same one).
    Returns one flag per grasp."""
    if not grasps or not missed:
        return np.zeros(len(grasps), dtype=bool)
    T = np.stack([np.asarray(g.T_world_grasp, float) for g in grasps])
    M = np.stack([np.asarray(m, float) for m in missed])
    if M.shape[1:] != (4, 4) or not np.isfinite(M).all():
        raise ValueError("missed grasps must be finite 4x4 poses")
    cos = math.cos(math.radians(angle_deg))
    close = np.linalg.norm(T[:, None, :3, 3] - M[None, :, :3, 3], axis=2) <= distance
    approach = np.einsum("gi,mi->gm", T[:, :3, 2], M[:, :3, 2]) >= cos
    closing = np.abs(np.einsum("gi,mi->gm", T[:, :3, 0], M[:, :3, 0])) >= cos
    return np.asarray((close & approach & closing).any(axis=1))
