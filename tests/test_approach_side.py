"""Approach side of a grasp against the person's region, and the tree's handover ranking.

World frame, m. In the ranking scenes the person's part is a bar along +x (x > 0) and the
robot's part a bar along -x (x < 0), both on the line y = z = 0.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from perception.approach_side import (
    MAX_POINTS,
    P_MIN,
    approach_side_first,
    approach_side_share,
    presentable_first,
    presentation_cosine,
)
from perception.exceptions import NoGraspError
from perception.grasp_choice import HandoverChoiceOptions, handover_ranking
from perception.handover_metric import handover_grasp_success
from perception.types import Grasp, GraspRanking, RegionCells, Regions

DOWN = np.array([0.0, 0.0, -1.0])
ALONG_Y = np.array([0.0, 1.0, 0.0])
ALONG_X = np.array([1.0, 0.0, 0.0])


def pose(point, approach, closing=ALONG_Y) -> np.ndarray:
    """T_world_grasp with origin ``point``, z along ``approach`` and x along ``closing``
    (made orthogonal to z)."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    x = np.asarray(closing, float) - np.dot(closing, z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = point
    return T


def grasp(point, approach=DOWN, closing=ALONG_Y, quality: float = 0.9) -> Grasp:
    return Grasp(T_world_grasp=pose(point, approach, closing), width=0.03, quality=quality)


def share(T: np.ndarray, cloud) -> float:
    return float(approach_side_share(T[None], np.asarray(cloud, float))[0])


def exact_share(T: np.ndarray, cloud: np.ndarray) -> float:
    return float(np.mean((cloud - T[:3, 3]) @ T[:3, 2] > 0.0))


# ---------------------------------------------------------------- approach_side_share


def test_straight_down_counts_the_points_below():
    T = pose([0.0, 0.0, 0.5], DOWN)
    below = np.array([[0.0, 0.0, 0.4], [0.3, -0.2, 0.0], [-1.0, 1.0, 0.49]])
    above = below + [0.0, 0.0, 0.7]
    assert share(T, below) == 1.0
    assert share(T, above) == 0.0
    assert share(T, np.vstack([below, above[:1]])) == 0.75


def test_points_on_the_plane_do_not_count():
    T = pose([0.1, -0.2, 0.5], DOWN)
    level = np.array([[0.1, -0.2, 0.5], [0.4, 0.3, 0.5], [-0.7, 0.0, 0.5]])
    assert share(T, level) == 0.0
    assert share(T, np.vstack([level, [[0.0, 0.0, 0.1]]])) == 0.25
    # the same along +x: the plane x = 0.25
    T = pose([0.25, 0.0, 0.0], ALONG_X, closing=ALONG_Y)
    assert share(T, [[0.25, 1.0, -1.0], [0.25, 0.0, 0.0], [0.5, 0.0, 0.0]]) == pytest.approx(1 / 3)


def test_tilted_approach():
    # Approach 45 degrees down and along +x: the plane through the origin is z = x, and a point
    # counts when (x - T) . (1, 0, -1) > 0, i.e. below that plane (z < x).
    T = pose(np.zeros(3), [1.0, 0.0, -1.0])
    cloud = np.array([
        [0.2, 0.0, 0.0],    # below z = x: counts
        [0.0, 0.3, -0.1],   # below: counts
        [-0.2, 0.0, 0.0],   # above: does not count
        [0.1, 0.0, 0.3],    # above
        [0.3, -0.2, 0.25],  # below (0.25 < 0.3)
    ])
    assert share(T, cloud) == pytest.approx(0.6)
    # the opposite approach counts exactly the other points (none lies on the plane)
    assert share(pose(np.zeros(3), [-1.0, 0.0, 1.0]), cloud) == pytest.approx(0.4)
    # several poses at once, one share each; straight down through the origin only
    # (0, 0.3, -0.1) lies below, (0.2, 0, 0) and (-0.2, 0, 0) are on the plane
    poses = np.stack([T, pose(np.zeros(3), DOWN), pose([0.0, 0.0, 1.0], DOWN)])
    np.testing.assert_allclose(approach_side_share(poses, cloud), [0.6, 0.2, 1.0])


def test_the_share_of_a_half_turned_approach_splits_a_bar():
    # Straight down onto the middle of a bar of points just below the grasp: all beyond;
    # sideways between its 101st and 102nd points: the last 100 of them.
    xs = np.linspace(0.05, 0.25, 201)
    bar = np.column_stack([xs, np.zeros_like(xs), np.full_like(xs, -0.01)])
    assert share(pose([0.15, 0.0, 0.0], DOWN), bar) == 1.0
    assert share(pose([0.1505, 0.0, 0.0], ALONG_X, closing=ALONG_Y), bar) == pytest.approx(
        100 / 201)


def _poses_from(quats: list[list[float]], points: list[list[float]]) -> np.ndarray:
    mats = Rotation.from_quat(np.asarray(quats)).as_matrix()
    poses = np.tile(np.eye(4), (len(mats), 1, 1))
    poses[:, :3, :3] = mats
    poses[:, :3, 3] = points
    return poses


unit = st.floats(-1.0, 1.0, allow_nan=False)
coord = st.floats(-0.5, 0.5, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    quats=st.lists(st.lists(unit, min_size=4, max_size=4), min_size=1, max_size=4),
    points=st.lists(st.lists(coord, min_size=3, max_size=3), min_size=4, max_size=4),
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 300),
)
def test_agrees_with_the_metric_drawing_every_point(quats, points, seed, n):
    assume(all(np.linalg.norm(q) > 0.1 for q in quats))
    poses = _poses_from(quats, points[: len(quats)])
    cloud = np.random.default_rng(seed).uniform(-0.5, 0.5, (n, 3))
    # Points within 1e-9 m of a plane may fall either way by rounding: keep them off.
    side = np.einsum("nkj,kj->nk", cloud[:, None, :] - poses[:, :3, 3], poses[:, :3, 2])
    cloud = cloud[np.all(np.abs(side) > 1e-9, axis=1)]
    assume(len(cloud) > 0)
    got = approach_side_share(poses, cloud)
    assert got.shape == (len(poses),)
    for k, T in enumerate(poses):
        # n == len(cloud), drawn without replacement: the metric uses every point once
        expected = handover_grasp_success(T, cloud, n=len(cloud), rng=seed).p
        assert got[k] == pytest.approx(expected, abs=1e-12)


def test_agrees_with_the_metric_on_a_cloud_of_max_points():
    rng = np.random.default_rng(3)
    cloud = rng.normal(0.0, 0.1, (MAX_POINTS, 3))
    poses = np.stack([pose(rng.normal(0.0, 0.05, 3), rng.normal(size=3)) for _ in range(8)])
    got = approach_side_share(poses, cloud)
    for k, T in enumerate(poses):
        assert got[k] == pytest.approx(handover_grasp_success(T, cloud, n=len(cloud)).p,
                                       abs=1e-12)


def _scan_cloud(rows: int, cols: int) -> np.ndarray:
    """A lying bar's top face seen by a depth camera, in scan order (row by row), 1 cm wavy."""
    u, v = np.meshgrid(np.linspace(-0.02, 0.02, cols), np.linspace(0.0, 0.3, rows))
    return np.column_stack([u.ravel(), v.ravel(), 0.01 * np.sin(40.0 * v.ravel())])


def test_a_large_cloud_keeps_the_share_to_two_percent():
    # More than MAX_POINTS points, whether in scan order (a narrow bar: 40 points a row) or in a
    # random order; planes across the bar and nearly along its rows.
    rng = np.random.default_rng(7)
    scan = _scan_cloud(rows=-(-4 * MAX_POINTS // 40) + 1, cols=40)
    shuffled = rng.permutation(scan)
    assert len(scan) > MAX_POINTS
    poses = [pose([u, 0.15, 0.0], [1.0, 0.0, t], closing=ALONG_Y)
             for u in np.linspace(-0.015, 0.015, 7) for t in (0.0, 0.05, -0.3)]
    poses += [pose(scan[i], rng.normal(size=3)) for i in rng.integers(0, len(scan), 20)]
    poses_arr = np.stack(poses)
    for cloud in (scan, shuffled):
        got = approach_side_share(poses_arr, cloud)
        expected = [exact_share(T, cloud) for T in poses_arr]
        np.testing.assert_allclose(got, expected, atol=0.02)


@pytest.mark.parametrize(("poses", "cloud", "name"), [
    (np.eye(4), np.zeros((3, 3)), "poses_world"),
    (np.zeros((2, 3, 4)), np.zeros((3, 3)), "poses_world"),
    (np.zeros((2, 4, 4, 1)), np.zeros((3, 3)), "poses_world"),
    (np.eye(4)[None], np.zeros((3, 2)), "pc_human"),
    (np.eye(4)[None], np.zeros(3), "pc_human"),
    (np.eye(4)[None], np.zeros((0, 3)), "pc_human"),
])
def test_bad_shapes_name_the_argument(poses, cloud, name):
    with pytest.raises(ValueError, match=name):
        approach_side_share(poses, cloud)


# ---------------------------------------------------------------- approach_side_first

HANDLE = np.column_stack([np.linspace(0.05, 0.25, 21), np.zeros(21), np.zeros(21)])


def side_grasp(front: bool, tag: int = 0) -> Grasp:
    """A grasp at x = -0.1 approaching along +x (p = 1 on HANDLE) or along -x (p = 0)."""
    approach = ALONG_X if front else -ALONG_X
    return Grasp(T_world_grasp=pose([-0.1, 0.01 * tag, 0.0], approach), width=0.03,
                 quality=0.5)


def ranking_of(grasps: list[Grasp], ranked_indices: tuple[int, ...] | None = None
               ) -> GraspRanking:
    n = len(grasps)
    return GraspRanking(
        grasps=list(grasps), scores=np.arange(n, 0, -1, dtype=float), n_candidates=2 * n + 1,
        n_human=1, n_robot=n,
        ranked_indices=tuple(range(2 * n, 0, -2)) if ranked_indices is None else ranked_indices)


def test_stable_partition_by_side():
    fronts = [False, True, False, True, True]
    grasps = [side_grasp(f, i) for i, f in enumerate(fronts)]
    ranking = ranking_of(grasps)  # ranked_indices (10, 8, 6, 4, 2), scores 5..1
    out, moved = approach_side_first(ranking, HANDLE)
    assert moved == 2
    assert [id(g) for g in out.grasps] == [id(grasps[i]) for i in (1, 3, 4, 0, 2)]
    assert out.ranked_indices == (8, 4, 2, 10, 6)
    assert list(out.scores) == [4.0, 2.0, 1.0, 5.0, 3.0]
    # the input ranking is left as it was; the other fields are carried over
    assert ranking.ranked_indices == (10, 8, 6, 4, 2) and ranking.grasps == grasps
    assert (out.n_candidates, out.n_human, out.n_robot, out.mode) == (11, 1, 5, "A3")


@settings(max_examples=80, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=12))
def test_partition_keeps_grasps_scores_and_indices_together(fronts):
    grasps = [side_grasp(f, i) for i, f in enumerate(fronts)]
    ranking = ranking_of(grasps)
    out, moved = approach_side_first(ranking, HANDLE)
    if all(fronts) or not any(fronts):
        assert out is ranking and moved == 0
        return
    assert moved == fronts.count(False)
    order = [i for i, f in enumerate(fronts) if f] + [i for i, f in enumerate(fronts) if not f]
    assert [id(g) for g in out.grasps] == [id(grasps[i]) for i in order]
    assert list(out.scores) == [ranking.scores[i] for i in order]
    assert out.ranked_indices == tuple(ranking.ranked_indices[i] for i in order)
    # each grasp still sits with its own score and index
    for g, s, idx in zip(out.grasps, out.scores, out.ranked_indices, strict=True):
        k = next(i for i, h in enumerate(grasps) if h is g)
        assert s == ranking.scores[k] and idx == ranking.ranked_indices[k]


def test_the_threshold_is_p_min_and_a_share_at_it_is_behind():
    # 4 of 5 points beyond: p = 0.8, not more than P_MIN: moved behind a p = 1 grasp
    cloud = np.vstack([HANDLE[:4], [[-0.2, 0.0, 0.0]]])
    at_min = Grasp(T_world_grasp=pose([-0.1, 0.0, 0.0], ALONG_X), width=0.03)
    full = Grasp(T_world_grasp=pose([-0.3, 0.0, 0.0], ALONG_X), width=0.03)
    assert share(at_min.T_world_grasp, cloud) == pytest.approx(P_MIN)
    out, moved = approach_side_first(ranking_of([at_min, full]), cloud)
    assert moved == 1 and out.grasps[0] is full and out.grasps[1] is at_min
    out, moved = approach_side_first(ranking_of([at_min, full]), cloud, p_min=0.75)
    assert moved == 0 and out.grasps[0] is at_min


@pytest.mark.parametrize("fronts", [[True, True, True], [False, False], [True], [False]])
def test_no_change_when_none_or_all_are_behind(fronts):
    ranking = ranking_of([side_grasp(f, i) for i, f in enumerate(fronts)])
    out, moved = approach_side_first(ranking, HANDLE)
    assert out is ranking and moved == 0


def test_no_change_on_an_empty_ranking_or_an_empty_region():
    empty = GraspRanking(grasps=[], scores=np.zeros(0), n_candidates=3, n_human=3, n_robot=0)
    out, moved = approach_side_first(empty, HANDLE)
    assert out is empty and moved == 0
    ranking = ranking_of([side_grasp(False), side_grasp(True)])
    out, moved = approach_side_first(ranking, np.zeros((0, 3)))
    assert out is ranking and moved == 0
    assert [id(g) for g in out.grasps] == [id(g) for g in ranking.grasps]


def test_indices_of_another_length_are_left_alone():
    ranking = ranking_of([side_grasp(False), side_grasp(True)], ranked_indices=())
    out, moved = approach_side_first(ranking, HANDLE)
    assert moved == 1 and out.ranked_indices == ()
    assert list(out.scores) == [1.0, 2.0]


# ---------------------------------------------------------------- handover_ranking

XS = np.linspace(0.05, 0.25, 21)
PC_HUMAN = np.column_stack([XS, np.zeros(21), np.zeros(21)])
PC_ROBOT = np.column_stack([-XS, np.zeros(21), np.zeros(21)])
HUMAN_GRASPS = [grasp([0.15, 0.0, 0.0]), grasp([0.2, 0.0, 0.0])]


def regions(pc_human: np.ndarray = PC_HUMAN, pc_robot: np.ndarray = PC_ROBOT) -> Regions:
    mask = np.zeros((3, 3), dtype=bool)
    return Regions(cells=RegionCells(human=(3,), robot=(1,), grounder="test"),
                   mask_human=mask, mask_robot=mask.copy(), pc_human=pc_human,
                   pc_robot=pc_robot)


def check_indices(ranking: GraspRanking, ranked_from: list[Grasp]) -> None:
    assert len(ranking.ranked_indices) == len(ranking.grasps)
    for k, g in enumerate(ranking.grasps):
        assert g is ranked_from[ranking.ranked_indices[k]]


def rank(grasps: list[Grasp], **options) -> tuple[GraspRanking, list[Grasp]]:
    note = options.pop("source_note", None)
    ranking, ranked_from = handover_ranking(grasps, regions(), seed=0,
                                            options=HandoverChoiceOptions(**options),
                                            source_note=note)
    check_indices(ranking, ranked_from)
    return ranking, ranked_from


def test_low_quality_candidates_are_left_out():
    best_but_poor = grasp([-0.22, 0.0, 0.0], quality=0.1)  # farthest from the person's part
    good = grasp([-0.15, 0.0, 0.0], quality=0.9)
    fair = grasp([-0.08, 0.0, 0.0], quality=0.5)
    grasps = [*HUMAN_GRASPS, fair, best_but_poor, good]
    ranking, ranked_from = rank(grasps)
    assert [id(g) for g in ranking.grasps] == [id(good), id(fair)]
    assert all(g is not best_but_poor for g in ranked_from) and len(ranked_from) == 4
    assert ranking.n_candidates == 4 and ranking.fallback is None
    # without the floor the farthest grasp is the paper's choice
    ranking, ranked_from = rank(grasps, min_quality=0.0)
    assert [id(g) for g in ranking.grasps] == [id(best_but_poor), id(good), id(fair)]
    assert ranked_from == grasps and ranking.fallback is None


def test_no_good_robot_grasp_ranks_them_all_and_says_so():
    poor = [grasp([-0.1, 0.0, 0.0], quality=0.1), grasp([-0.2, 0.0, 0.0], quality=0.3)]
    grasps = [HUMAN_GRASPS[0], poor[0], HUMAN_GRASPS[1], poor[1]]
    ranking, ranked_from = rank(grasps)
    assert [id(g) for g in ranked_from] == [id(g) for g in grasps]
    assert [id(g) for g in ranking.grasps] == [id(poor[1]), id(poor[0])]
    assert ranking.ranked_indices == (3, 1) and ranking.n_candidates == 4
    assert ranking.fallback is not None
    assert "no robot-region grasp of quality >= 0.40" in ranking.fallback
    assert "all ranked" in ranking.fallback
    # every candidate below the floor: the same fallback
    all_poor = [grasp(g.T_world_grasp[:3, 3], quality=0.0) for g in grasps]
    ranking, ranked_from = rank(all_poor)
    assert len(ranked_from) == 4 and len(ranking.grasps) == 2
    assert "all ranked" in (ranking.fallback or "")


def side_scene() -> tuple[list[Grasp], Grasp, Grasp]:
    # Both come down at 30 degrees from the vertical (the same angle to G_human's approaches),
    # so the distance term decides: the one farther from the person's part is A3's best, and it
    # comes from the person's side (tilted towards -x): the handle lies behind its plane.
    persons_side = grasp([-0.2, 0.0, 0.0], [-0.5, 0.0, -np.sqrt(0.75)])
    far_side = grasp([-0.1, 0.0, 0.0], [0.5, 0.0, -np.sqrt(0.75)])
    assert share(persons_side.T_world_grasp, PC_HUMAN) == 0.0
    assert share(far_side.T_world_grasp, PC_HUMAN) == 1.0
    return [*HUMAN_GRASPS, far_side, persons_side], persons_side, far_side


def test_approach_side_changes_the_first_grasp():
    grasps, persons_side, far_side = side_scene()
    ranking, _ = rank(grasps, approach_side=False)
    assert [id(g) for g in ranking.grasps] == [id(persons_side), id(far_side)]
    assert ranking.scores[0] > ranking.scores[1] and ranking.fallback is None
    ranking, ranked_from = rank(grasps, approach_side=True)
    assert [id(g) for g in ranking.grasps] == [id(far_side), id(persons_side)]
    assert ranking.ranked_indices == (2, 3) and ranked_from == grasps
    assert ranking.scores[0] < ranking.scores[1]  # the paper's score stays with its grasp
    assert ranking.fallback == "1 grasps approaching from the person's side ranked behind"


def test_the_approach_side_uses_the_person_region_handed_in():
    grasps, persons_side, far_side = side_scene()
    # The scene mirrored in the plane x = 0: the person's part now lies at x < 0.
    mirrored = regions(pc_human=PC_ROBOT.copy(), pc_robot=PC_HUMAN.copy())
    flip = np.array([-1.0, 1.0, 1.0])
    flipped = [grasp(g.T_world_grasp[:3, 3] * flip, g.T_world_grasp[:3, 2] * flip)
               for g in grasps]
    ranking, _ = handover_ranking(flipped, mirrored, 0, HandoverChoiceOptions(approach_side=True))
    assert ranking.grasps[0] is flipped[2]  # the mirrored far-side grasp


def test_releasable_moves_a_blocked_grasp_last():
    # The best grasp closes along the robot-to-person direction (+x): a pull jams it.
    blocked = grasp([-0.2, 0.0, 0.0], DOWN, closing=ALONG_X)
    free = grasp([-0.1, 0.0, 0.0], DOWN, closing=ALONG_Y)
    grasps = [*HUMAN_GRASPS, free, blocked]
    ranking, _ = rank(grasps, releasable=False)
    assert [id(g) for g in ranking.grasps] == [id(blocked), id(free)]
    assert ranking.fallback is None
    ranking, _ = rank(grasps, releasable=True)
    assert [id(g) for g in ranking.grasps] == [id(free), id(blocked)]
    assert ranking.ranked_indices == (2, 3)
    assert ranking.fallback == "1 grasps a pull would jam against a finger or the palm ranked last"


def test_source_note_leads_the_notes():
    grasps, persons_side, far_side = side_scene()
    blocked = grasp([-0.15, 0.0, 0.0], [0.5, 0.0, -np.sqrt(0.75)], closing=ALONG_X)
    note = "sampler: 5 candidates"
    ranking, _ = rank([*grasps, blocked], approach_side=True, source_note=note)
    notes = (ranking.fallback or "").split("; ")
    assert notes == [note, "1 grasps approaching from the person's side ranked behind",
                     "1 grasps a pull would jam against a finger or the palm ranked last"]
    assert ranking.grasps[-1] is blocked and ranking.grasps[0] is far_side
    ranking, _ = rank(grasps, source_note=note)
    assert ranking.fallback == note
    poor = [g if i < 2 else Grasp(g.T_world_grasp, g.width, 0.0) for i, g in enumerate(grasps)]
    ranking, _ = rank(poor, source_note=note)
    notes = (ranking.fallback or "").split("; ")
    assert notes[0] == note and "all ranked" in notes[1]
    # no note: no fallback
    assert rank(grasps, source_note="")[0].fallback is None


def test_source_note_comes_before_the_tree_notes_after_the_rankers_own():
    # No grasp in G_human: rank_grasps notes its own fallback, the source follows it.
    grasps, persons_side, far_side = side_scene()
    note = "sampler: 2 candidates"
    ranking, _ = rank(grasps[2:], approach_side=True, source_note=note)
    notes = (ranking.fallback or "").split("; ")
    assert note in notes and notes.index(note) == len(notes) - 2
    assert notes[-1] == "1 grasps approaching from the person's side ranked behind"
    assert ranking.grasps[0] is far_side


def test_no_robot_region_grasp_raises():
    with pytest.raises(NoGraspError):
        rank(list(HUMAN_GRASPS))
    # far from both bars: in neither region
    stray = [grasp([0.0, 0.5, 0.0]), grasp([-0.15, 0.0, 0.3], quality=0.1)]
    with pytest.raises(NoGraspError):
        rank([*HUMAN_GRASPS, *stray])
    with pytest.raises(NoGraspError):
        rank([])


def test_widened_ranks_grasps_outside_both_regions_after_the_robot_regions():
    robot = grasp([-0.15, 0.0, 0.0])
    stray = grasp([0.0, 0.5, 0.0])  # in neither region, far from the person's part
    ranking, ranked_from = rank([*HUMAN_GRASPS, stray, robot], widen=True)
    assert [id(g) for g in ranking.grasps] == [id(robot), id(stray)]
    assert ranking.mode == "A3" and ranking.robot_indices == (3,)
    assert "1 grasps outside both regions ranked after the robot region's" in ranking.fallback
    # with no robot-region grasp at all: the others, where plain A3 has nothing
    ranking, _ = rank([*HUMAN_GRASPS, stray], widen=True)
    assert ranking.grasps == [stray] and ranking.robot_indices == ()
    assert "no robot-region grasp: the 1 grasps outside the person's region ranked" in \
        ranking.fallback
    with pytest.raises(NoGraspError):
        rank([*HUMAN_GRASPS, stray])
    with pytest.raises(NoGraspError):  # only the person's grasps: nothing either way
        rank(list(HUMAN_GRASPS), widen=True)
    # the widened grasps still go behind when they approach from the person's side: straight
    # down level with the person's bar leaves none of it beyond (share 0), leaning towards it
    # all of it
    towards = grasp([0.0, 0.3, 0.0], [0.0, -0.7, -0.7])
    assert share(stray.T_world_grasp, PC_HUMAN) == 0.0
    assert share(towards.T_world_grasp, PC_HUMAN) == 1.0
    ranking, _ = rank([*HUMAN_GRASPS, stray, towards], widen=True, approach_side=True)
    assert [id(g) for g in ranking.grasps] == [id(towards), id(stray)]


@pytest.mark.parametrize("options", [
    {}, {"approach_side": True}, {"releasable": False}, {"min_quality": 0.0},
    {"approach_side": True, "min_quality": 0.95}, {"widen": True},
    {"widen": True, "approach_side": True, "min_quality": 0.0},
])
def test_ranked_from_is_what_the_indices_refer_to(options):
    rng = np.random.default_rng(5)
    grasps = [*HUMAN_GRASPS]
    for _ in range(12):
        x = rng.uniform(-0.24, -0.06)
        grasps.append(Grasp(T_world_grasp=pose([x, 0.0, 0.0], rng.normal(size=3),
                                               closing=rng.normal(size=3)),
                            width=0.03, quality=float(rng.uniform(0.0, 1.0))))
    ranking, ranked_from = rank(grasps, **options)
    assert len(ranking.grasps) > 0
    assert {id(g) for g in ranking.grasps} <= {id(g) for g in ranked_from}
    floor = options.get("min_quality", 0.4)
    if len(ranked_from) < len(grasps):
        assert all(g.quality >= floor for g in ranked_from)



def test_the_presentation_cosine_is_the_approach_against_robot_to_person():
    poses = np.stack([pose([-0.1, 0.0, 0.0], ALONG_X), pose([-0.1, 0.0, 0.0], -ALONG_X),
                      pose([-0.1, 0.0, 0.0], DOWN),
                      pose([-0.1, 0.0, 0.0], [0.5, 0.0, -np.sqrt(0.75)])])
    np.testing.assert_allclose(presentation_cosine(poses, PC_HUMAN, PC_ROBOT),
                               [1.0, -1.0, 0.0, 0.5], atol=1e-12)
    np.testing.assert_array_equal(presentation_cosine(poses, np.zeros((0, 3)), PC_ROBOT),
                                  np.zeros(4))
    np.testing.assert_array_equal(presentation_cosine(poses, PC_ROBOT, PC_ROBOT), np.zeros(4))
    with pytest.raises(ValueError, match="poses_world"):
        presentation_cosine(np.eye(4), PC_HUMAN, PC_ROBOT)


def test_a_grasp_presented_facing_the_robot_is_moved_behind_though_its_side_passes():
    # above and past the end of the person's part, leaning back towards the robot: the
    # person's part lies beyond its plane (p = 1), yet the handover would turn the part to the
    # person with the gripper facing back at the robot (a lying screwdriver at seed 5)
    facing_back = Grasp(T_world_grasp=pose([0.3, 0.0, 0.05], [-0.45, 0.0, -0.89]), width=0.03)
    leaning_on = Grasp(T_world_grasp=pose([-0.1, 0.0, 0.05], [0.45, 0.0, -0.89]), width=0.03)
    assert share(facing_back.T_world_grasp, PC_HUMAN) == 1.0
    out, moved = presentable_first(ranking_of([facing_back, leaning_on]), PC_HUMAN, PC_ROBOT)
    assert moved == 1 and out.grasps == [leaning_on, facing_back]
    # none or all facing back: left as it is
    ranking = ranking_of([facing_back])
    assert presentable_first(ranking, PC_HUMAN, PC_ROBOT) == (ranking, 0)
    empty = ranking_of([])
    assert presentable_first(empty, PC_HUMAN, PC_ROBOT) == (empty, 0)


def test_the_tree_ranking_notes_the_grasps_it_moved_for_the_presentation():
    back = grasp([-0.2, 0.0, 0.0], [-0.5, 0.0, -np.sqrt(0.75)])
    on = grasp([-0.1, 0.0, 0.0], [0.5, 0.0, -np.sqrt(0.75)])
    ranking, _ = rank([*HUMAN_GRASPS, on, back], presentable=False)
    assert ranking.grasps[0] is back
    ranking, _ = rank([*HUMAN_GRASPS, on, back], presentable=True)
    assert [id(g) for g in ranking.grasps] == [id(on), id(back)]
    assert "1 grasps the handover would present facing the robot ranked behind" in \
        (ranking.fallback or "")


# ---------------------------------------------------------------- keeping clear of the person

NEAR_ROBOT = np.column_stack([np.linspace(-0.25, 0.02, 28), np.zeros(28), np.zeros(28)])


def clear_rank(grasps: list[Grasp], **options) -> tuple[GraspRanking, list[Grasp]]:
    ranking, ranked_from = handover_ranking(grasps, regions(pc_robot=NEAR_ROBOT), seed=0,
                                            options=HandoverChoiceOptions(**options))
    check_indices(ranking, ranked_from)
    return ranking, ranked_from


def near_scene() -> tuple[list[Grasp], Grasp, Grasp]:
    # tilted away from G_human's straight-down approaches, the grasp 0.04 m from the person's
    # points (outside the 0.02 m region test) scores first; the clear one 0.10 m away does not
    tilted = [np.sin(np.radians(60.0)), 0.0, -np.cos(np.radians(60.0))]
    near = grasp([0.01, 0.0, 0.0], tilted)
    clear = grasp([-0.05, 0.0, 0.0])
    return [*HUMAN_GRASPS, clear, near], near, clear


def test_a_grasp_at_the_persons_region_ranks_behind_one_clear_of_it():
    grasps, near, clear = near_scene()
    ranking, _ = clear_rank(grasps)
    assert ranking.grasps[0] is near  # the paper's score alone
    ranking, _ = clear_rank(grasps, clear_margin=0.03)
    assert [id(g) for g in ranking.grasps] == [id(clear), id(near)]
    assert "1 grasps within 0.05 m of the person's region ranked behind" in (
        ranking.fallback or "")
    ranking, _ = clear_rank(grasps, clear_margin=0.01)  # 0.03 m away counts as clear
    assert ranking.grasps[0] is near


def test_a_clear_grasp_below_the_floor_is_ranked_when_no_good_one_is_clear():
    grasps, near, clear = near_scene()
    poor_clear = grasp(clear.T_world_grasp[:3, 3], quality=0.2)
    grasps = [*HUMAN_GRASPS, poor_clear, near]
    ranking, ranked_from = clear_rank(grasps)
    assert [id(g) for g in ranking.grasps] == [id(near)]  # the floor leaves it out
    ranking, ranked_from = clear_rank(grasps, clear_margin=0.03, clear_min_quality=0.1)
    assert ranking.grasps[0] is poor_clear and ranked_from == grasps
    assert "no grasp of quality >= 0.40 keeps 0.05 m from the person's region" in (
        ranking.fallback or "")
    # below that second floor too: the near one stays the only choice
    ranking, _ = clear_rank(grasps, clear_margin=0.03, clear_min_quality=0.3)
    assert [id(g) for g in ranking.grasps] == [id(near)]


def test_the_tree_switch_sets_the_margin() -> None:
    from executive.config import CLEAR_MARGIN, SessionConfig, TreeConfig

    assert SessionConfig().choice_options().clear_margin is None
    on = SessionConfig(tree=TreeConfig(keep_clear_first=True)).choice_options()
    assert on.clear_margin == CLEAR_MARGIN and on.clear_min_quality == 0.0
