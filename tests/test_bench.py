"""The ablation and perf benchmarks: options, planning, viewpoints, the methods' choices,
the summary, the timing helpers and the ``handover bench`` / ``handover objects`` commands."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from executive.bench import perf
from executive.bench.ablation import (
    METHODS,
    PAPER,
    VIEW_TARGET,
    AblationError,
    AblationOptions,
    PhysicalResult,
    TrialResult,
    TrialSpec,
    choose,
    lan_box_choice,
    paper_order_holds,
    plan,
    run_trial,
    summarise,
    trial_seed,
    viewpoint,
)
from executive.bench.perf import figure, timed
from executive.sim.object_library import CATEGORIES, instances_of
from executive.sim.object_sets import ObjectSetError
from perception.types import Grasp

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "objects"
SEED_MAX = 2**31 - 1


# --- seeds -------------------------------------------------------------------------------------

@settings(max_examples=100, deadline=None)
@given(base=st.integers(0, SEED_MAX), category=st.text(min_size=1, max_size=20),
       instance=st.integers(0, 100), trial=st.integers(0, 1000))
def test_trial_seed_is_deterministic_and_in_range(base: int, category: str, instance: int,
                                                  trial: int) -> None:
    seed = trial_seed(base, category, instance, trial)
    assert isinstance(seed, int) and 0 <= seed < SEED_MAX
    assert trial_seed(base, category, instance, trial) == seed
    # a seed for numpy and for the CLI's --seed range
    np.random.default_rng(seed)


def test_trial_seeds_differ_across_category_instance_trial_and_base() -> None:
    seeds = {(c, i, t): trial_seed(0, c, i, t)
             for c in CATEGORIES for i in range(3) for t in range(10)}
    assert len(set(seeds.values())) == len(seeds)
    assert trial_seed(0, "mug", 0, 0) != trial_seed(1, "mug", 0, 0)
    assert trial_seed(0, "mug", 0, 1) != trial_seed(0, "mug", 1, 0)
    assert trial_seed(7, "mug", 0, 0) == trial_seed(7, "mug", 0, 0)
    assert 0 <= trial_seed(SEED_MAX - 1, "kettle", 99, 999) < SEED_MAX


# --- options and plan -------------------------------------------------------------------------

@pytest.mark.parametrize(("kwargs", "message"), [
    ({"trials": 0}, "trials must be a positive integer"),
    ({"trials": -3}, "trials must be a positive integer"),
    ({"trials": True}, "trials must be a positive integer"),
    ({"trials": 2.0}, "trials must be a positive integer"),
    ({"instances": 0}, "instances must be a positive integer"),
    ({"workers": 0}, "workers must be a positive integer"),
    ({"workers": -1}, "workers must be a positive integer"),
    ({"trials": 2, "physical": 3}, r"physical must be an integer in 0\.\.trials \(2\)"),
    ({"physical": -1}, "physical must be an integer"),
    ({"physical": True}, "physical must be an integer"),
    ({"grounder": "nope"}, "unknown grounder 'nope'"),
    ({"grasps": "nope"}, "unknown grasp back end 'nope'"),
    ({"grounder": "vlm"}, "grounder 'vlm' needs a VLM base URL"),
    ({"grounder": "vlm", "vlm": {"base_url": ""}}, "needs a VLM base URL"),
    ({"tree": ("lean_grasps", "nope")}, "unknown tree switch\\(es\\) nope; known: "),
    ({"tree": ("grid",)}, "unknown tree switch"),  # a number, not a switch
    ({"tree": ("no-nope",)}, "unknown tree switch\\(es\\) no-nope"),
])
def test_ablation_options_refusals(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(AblationError, match=message):
        AblationOptions(**kwargs)


def test_ablation_tree_switches_reach_the_tree_and_its_resume_check() -> None:
    from executive.bench.ablation import check_resumable, config_json, options_from_config

    opts = AblationOptions(tree=("no-lean_grasps", "thin_part_grasps"))
    tree = opts.tree_config()
    assert not tree.lean_grasps and tree.thin_part_grasps and tree.approach_side_first
    assert AblationOptions().tree_config().lean_grasps  # the defaults
    off = AblationOptions(tree=("no-releasable_first", "widen_ranking")).tree_config()
    assert not off.releasable_first and off.widen_ranking
    config = config_json(opts)
    assert config["tree"] == ["no-lean_grasps", "thin_part_grasps"]
    assert options_from_config(config) == opts
    check_resumable(opts, config)
    with pytest.raises(AblationError, match="lean_grasps off"):
        check_resumable(AblationOptions(), config)
    # a results file from before the switches: run with the four zero-shot ones off, and the
    # two that came later
    old = {k: v for k, v in config_json(AblationOptions()).items()
           if k not in ("tree", "tree_switches")}
    later = ("no-presentable_first", "no-complete_cut_view")
    all_off = ("no-approach_side_first", "no-lean_grasps", "no-thin_part_grasps",
               "no-widen_ranking", *later)
    check_resumable(AblationOptions(tree=all_off), old)
    with pytest.raises(AblationError, match="other tree switches: approach_side_first off"):
        check_resumable(AblationOptions(), old)
    # ... and one from before they were on by default, with two turned on
    old["tree"] = ["lean_grasps", "thin_part_grasps"]
    check_resumable(AblationOptions(tree=("no-approach_side_first", "no-widen_ranking",
                                          *later)), old)
    with pytest.raises(AblationError, match="widen_ranking off"):
        check_resumable(AblationOptions(), old)


def test_ablation_quality_floor_reaches_the_tree_and_its_resume_check() -> None:
    from executive.bench.ablation import check_resumable, config_json, options_from_config

    assert AblationOptions().tree_config().min_grasp_quality == 0.4  # the configuration's
    opts = AblationOptions(min_quality=0.0)
    assert opts.tree_config().min_grasp_quality == 0.0
    config = config_json(opts)
    assert options_from_config(config) == opts
    check_resumable(opts, config)
    with pytest.raises(AblationError, match="min_quality"):
        check_resumable(AblationOptions(), config)
    before = {k: v for k, v in config_json(AblationOptions()).items() if k != "min_quality"}
    check_resumable(AblationOptions(), before)  # a header from before the option
    with pytest.raises(AblationError, match="min_quality"):
        AblationOptions(min_quality=1.5)


def test_ablation_options_accepted() -> None:
    opts = AblationOptions(trials=3, physical=3, grounder="vlm",
                           vlm={"base_url": "http://127.0.0.1:9/v1"}, grasps="cgn")
    assert opts.physical == opts.trials == 3
    assert AblationOptions(physical=0).physical == 0
    assert issubclass(AblationError, ValueError)


def test_plan_counts_and_order() -> None:
    opts = AblationOptions(trials=3, instances=2, categories=("mug", "Frying pan"), seed=5)
    specs = plan(opts)
    assert len(specs) == 2 * 2 * 3
    assert [(s.category, s.instance, s.trial) for s in specs[:4]] == [
        ("mug", 0, 0), ("mug", 0, 1), ("mug", 0, 2), ("mug", 1, 0)]
    assert {s.category for s in specs} == {"mug", "frying_pan"}
    assert all(s.seed == trial_seed(5, s.category, s.instance, s.trial) for s in specs)
    assert all(s.options is opts for s in specs)
    # instances are capped at what each category has
    many = plan(AblationOptions(trials=2, instances=50, categories=("mug", "knife")))
    assert len(many) == (instances_of("mug") + instances_of("knife")) * 2
    every = plan(AblationOptions(trials=1, instances=1))
    assert [s.category for s in every] == list(CATEGORIES)


def test_plan_refuses_unknown_categories() -> None:
    with pytest.raises(AblationError, match=r"unknown categories \['teapot'\]; known: mug"):
        plan(AblationOptions(categories=("mug", "teapot")))


def test_plan_with_an_object_set() -> None:
    opts = AblationOptions(trials=4, instances=2, objects_dir=EXAMPLES)
    specs = plan(opts)
    assert [s.category for s in specs[::4]] == ["spatula", "hammer", "mug"]
    assert len(specs) == 3 * 1 * 4  # one instance of each in the set
    assert plan(AblationOptions(trials=1, objects_dir=EXAMPLES,
                                categories=("Hammer",)))[0].category == "hammer"
    with pytest.raises(AblationError, match=r"unknown categories \['knife'\]; known: spatula, "
                                            r"hammer, mug"):
        plan(AblationOptions(objects_dir=EXAMPLES, categories=("knife",)))
    with pytest.raises(ObjectSetError, match="is not a folder"):
        plan(AblationOptions(objects_dir=ROOT / "no_such_set"))


# --- viewpoints --------------------------------------------------------------------------------

@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, SEED_MAX - 1))
def test_viewpoint_looks_at_the_object_area(seed: int) -> None:
    from motion.robot import RobotModel

    robot = RobotModel()
    q, drawn = viewpoint(seed)
    q2, drawn2 = viewpoint(seed)
    np.testing.assert_array_equal(q, q2)
    assert drawn == drawn2
    if "fallback" in drawn:  # every draw unreachable: the observation pose
        np.testing.assert_array_equal(q, robot.observe)
        return
    assert q.shape == (7,)
    T = robot.fk(q, "camera_color_frame")
    eye, z = T[:3, 3], T[:3, 2]
    t = -eye[2] / z[2]  # along the optical axis to the table plane (z = 0)
    target = eye + t * z
    assert 0.42 - 2e-3 <= t <= 0.56 + 2e-3
    assert abs(t - drawn["distance_m"]) < 3e-3
    assert np.all(np.abs(target[:2] - VIEW_TARGET[:2]) <= 0.02 + 3e-3), target
    elevation = math.asin(-z[2])
    assert abs(elevation - drawn["elevation_rad"]) < 0.02
    assert math.radians(62.0) - 0.02 <= elevation <= math.radians(85.0) + 0.02
    azimuth = math.atan2(z[1], z[0])  # the camera faces +x, turned by the azimuth
    assert abs(azimuth - drawn["azimuth_rad"]) < 0.05
    assert abs(drawn["roll_rad"]) <= math.radians(25.0)


def test_viewpoints_differ_across_seeds() -> None:
    views = [viewpoint(s) for s in range(4)]
    for a in range(4):
        for b in range(a + 1, 4):
            assert np.max(np.abs(views[a][0] - views[b][0])) > 0.01
            assert views[a][1] != views[b][1]


# --- the methods -------------------------------------------------------------------------------

# A camera 1 m above the world origin looking straight down: image x along world x, image y
# along world -y. A world point (X, Y, 0) is at pixel u = 100 X + 50, v = 40 - 100 Y.
K_SYN = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 40.0], [0.0, 0.0, 1.0]])
T_CAM = np.eye(4)
T_CAM[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
T_CAM[:3, 3] = [0.0, 0.0, 1.0]
MASK = np.zeros((80, 100), dtype=bool)
MASK[30:50, 40:60] = True  # rows 30..49, cols 40..59: X and Y in [-0.1, 0.1] on the table


def grasp_at(x: float, y: float, z: float, approach: tuple[float, float, float] = (0, 0, -1)
             ) -> Grasp:
    T = np.eye(4)
    zaxis = np.asarray(approach, dtype=float) / np.linalg.norm(approach)
    helper = np.array([1.0, 0.0, 0.0]) if abs(zaxis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    xaxis = np.cross(helper, zaxis)
    xaxis /= np.linalg.norm(xaxis)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = xaxis, np.cross(zaxis, xaxis), zaxis, (x, y, z)
    return Grasp(T_world_grasp=T, width=0.02, quality=0.5)


def _project(point: np.ndarray, depth: float | None = None) -> tuple[float, float, float]:
    """(u, v, depth) by the pinhole model, whatever the sign of the depth (or at ``depth``)."""
    T = np.linalg.inv(T_CAM)
    cam = T[:3, :3] @ point + T[:3, 3]
    z = cam[2] if depth is None else depth
    return K_SYN[0, 0] * cam[0] / z + K_SYN[0, 2], K_SYN[1, 1] * cam[1] / z + K_SYN[1, 2], cam[2]


def _in_box(u: float, v: float) -> bool:
    return 40 <= u <= 60 and 30 <= v <= 50


def test_lan_box_choice_only_takes_grasps_inside_the_box() -> None:
    inside = [grasp_at(-0.08, 0.05, 0.0), grasp_at(0.0, 0.0, 0.02), grasp_at(0.09, -0.09, 0.0)]
    outside = [grasp_at(0.3, 0.1, 0.0), grasp_at(-0.05, 0.2, 0.0), grasp_at(0.0, -0.35, 0.0)]
    # above the camera: projected with their negative depth, or with any placeholder depth of
    # one, they land inside the box all the same
    behind = [grasp_at(0.02, -0.03, 2.0), grasp_at(-0.03, 0.02, 1.5)]
    for g in inside:
        u, v, depth = _project(g.T_world_grasp[:3, 3])
        assert depth > 0 and _in_box(u, v)
    for g in behind:
        u, v, depth = _project(g.T_world_grasp[:3, 3])
        assert depth < 0 and _in_box(u, v)
        assert _in_box(*_project(g.T_world_grasp[:3, 3], depth=1.0)[:2])
    for g in outside:
        u, v, depth = _project(g.T_world_grasp[:3, 3])
        assert depth > 0 and not _in_box(u, v)
    grasps = [outside[0], behind[0], inside[0], outside[1], inside[1], behind[1], inside[2],
              outside[2]]
    chosen = [lan_box_choice(grasps, MASK, T_CAM, K_SYN, np.random.default_rng(s))
              for s in range(200)]
    ids = {id(g) for g in chosen}
    assert ids == {id(g) for g in inside}  # only those, and each of them sometimes
    again = [lan_box_choice(grasps, MASK, T_CAM, K_SYN, np.random.default_rng(s))
             for s in range(200)]
    assert [id(g) for g in again] == [id(g) for g in chosen]


def test_lan_box_choice_none() -> None:
    rng = np.random.default_rng(0)
    others = [grasp_at(0.3, 0.1, 0.0), grasp_at(0.02, -0.03, 2.0)]
    assert lan_box_choice(others, MASK, T_CAM, K_SYN, rng) is None
    assert lan_box_choice([grasp_at(0.0, 0.0, 0.0)], np.zeros_like(MASK), T_CAM, K_SYN,
                          rng) is None
    assert lan_box_choice([], MASK, T_CAM, K_SYN, rng) is None


def _bar(x0: float, x1: float) -> np.ndarray:
    xs = np.linspace(x0, x1, 41)
    return np.column_stack([xs, np.zeros_like(xs), np.full_like(xs, 0.02)])


# The robot's part a bar at x in [-0.15, -0.05], the person's at x in [0.05, 0.15].
REGIONS = SimpleNamespace(pc_robot=_bar(-0.15, -0.05), pc_human=_bar(0.05, 0.15),
                          mask_robot=MASK)
FRAME = SimpleNamespace(T_world_camera=T_CAM, intrinsics=SimpleNamespace(K=K_SYN))
ROBOT_GRASPS = [grasp_at(x, 0.0, 0.02) for x in (-0.06, -0.08, -0.10, -0.12, -0.14)]
HUMAN_GRASPS = [grasp_at(x, 0.0, 0.02) for x in (0.06, 0.10, 0.14)]
FAR_GRASP = grasp_at(0.5, 0.5, 0.5)  # in neither region


def test_choose_per_method() -> None:
    grasps = [*HUMAN_GRASPS[:2], *ROBOT_GRASPS, FAR_GRASP, HUMAN_GRASPS[2]]
    robot_ids = {id(g) for g in ROBOT_GRASPS}
    b1: set[int] = set()
    a1: set[int] = set()
    for seed in range(30):
        a3 = choose("A3", grasps, REGIONS, FRAME, seed)
        # the paper's score (same approach everywhere: distance only) picks the farthest
        assert a3 is ROBOT_GRASPS[-1]
        assert choose("B2", grasps, REGIONS, FRAME, seed) is a3
        # outside G_human, the grasp in no region is the farthest of all
        assert choose("A2", grasps, REGIONS, FRAME, seed) is FAR_GRASP
        pick = choose("B1", grasps, REGIONS, FRAME, seed)
        assert pick is not None and id(pick) in robot_ids
        assert choose("B1", grasps, REGIONS, FRAME, seed) is pick
        b1.add(id(pick))
        one = choose("A1", grasps, REGIONS, FRAME, seed)
        assert one is not None
        a1.add(id(one))
    assert len(b1) >= 3  # uniformly random in G_robot
    assert a1 == {id(FAR_GRASP), id(ROBOT_GRASPS[-1])}  # the best-spread pair, by a coin


def test_choose_lan_is_the_box_choice_with_its_seeded_rng() -> None:
    grasps = [grasp_at(0.3, 0.1, 0.0), grasp_at(-0.08, 0.05, 0.0), grasp_at(0.0, 0.0, 0.02)]
    for seed in range(10):
        expected = lan_box_choice(grasps, MASK, T_CAM, K_SYN,
                                  np.random.default_rng([seed, METHODS.index("LAN")]))
        assert choose("LAN", grasps, REGIONS, FRAME, seed) is expected
        assert expected is not grasps[0]


def test_choose_none_without_candidates_in_the_region() -> None:
    no_robot = [*HUMAN_GRASPS, FAR_GRASP]
    for method in ("A3", "B1", "B2"):
        assert choose(method, no_robot, REGIONS, FRAME, 0) is None
    assert choose("A2", no_robot, REGIONS, FRAME, 0) is FAR_GRASP
    assert choose("A2", HUMAN_GRASPS, REGIONS, FRAME, 0) is None
    for method in METHODS:
        assert choose(method, [], REGIONS, FRAME, 0) is None


# --- the summary -------------------------------------------------------------------------------

def _trial(category: str, trial: int, wins: set[str], surface: set[str], *,
           error: str | None = None, any_passes: bool = True, n: int = 10) -> TrialResult:
    return TrialResult(
        category=category, instance=0, trial=trial, seed=trial,
        success={m: m in wins for m in METHODS},
        success_surface={m: m in surface for m in METHODS},
        p={m: (0.9 if m in wins else 0.1) for m in METHODS}, n_candidates=n,
        any_passes=any_passes, backend="" if error else "sampler",
        grounder="" if error else "oracle", error=error)


def _physical(category: str, trial: int, success: bool, outcome: str,
              dropped: bool) -> PhysicalResult:
    return PhysicalResult(category, 0, trial, trial, success=success, outcome=outcome,
                          reason="" if success else "the person never took it",
                          dropped=dropped, sim_s=20.0, wall_s=5.0)


def _report(trials: list[TrialResult] | None = None,
            physical: list[PhysicalResult] | None = None) -> dict[str, Any]:
    opts = AblationOptions(trials=3, instances=1, objects_dir=EXAMPLES,
                           vlm={"base_url": "http://127.0.0.1:9/v1", "api_key": "s3cret"})
    trials = trials if trials is not None else [
        _trial("mug", 0, {"A2", "A3", "B1", "B2"}, {"A3", "B2"}, n=8),
        _trial("mug", 1, {"A3", "B2", "LAN"}, {"A3"}, n=12),
        _trial("knife", 0, set(), set(), error="RuntimeError: nothing seen", any_passes=False,
               n=0),
    ]
    physical = physical if physical is not None else [
        _physical("mug", 0, True, "success", False),
        _physical("knife", 0, False, "failure", True),
        _physical("knife", 1, False, "failure", False),
    ]
    return summarise(opts, trials, physical, wall_s=12.5)


def test_summarise_rates_and_counts() -> None:
    report = _report()
    rows = {row["method"]: row for row in report["rows"]}
    assert [row["method"] for row in report["rows"]] == list(METHODS)
    assert rows["A3"]["success_rate"] == pytest.approx(2 / 3) and rows["A3"]["successes"] == 2
    assert rows["A1"]["success_rate"] == 0.0 and rows["LAN"]["successes"] == 1
    assert rows["A2"]["success_rate"] == pytest.approx(1 / 3)
    assert all(row["n"] == 3 for row in rows.values())
    assert rows["A3"]["success_rate_surface"] == pytest.approx(2 / 3)
    assert rows["B2"]["success_rate_surface"] == pytest.approx(1 / 3)
    assert rows["A3"]["paper"] == PAPER["A3"] == 0.843 and rows["LAN"]["paper"] is None
    assert rows["A3"]["per_category"] == {
        "mug": {"success_rate": 1.0, "successes": 2, "n": 2},
        "knife": {"success_rate": 0.0, "successes": 0, "n": 1}}
    assert rows["B1"]["per_category"]["mug"] == {"success_rate": 0.5, "successes": 1, "n": 2}
    assert report["best_choice_rate"] == pytest.approx(2 / 3)
    assert report["failed_trials"] == 1
    assert report["backends"] == {"sampler": 2} and report["grounders"] == {"oracle": 2}
    assert report["median_candidates"] == 8.0
    assert report["wall_s"] == 12.5
    assert [t["category"] for t in report["trials"]] == ["mug", "mug", "knife"]
    assert report["trials"][2]["error"] == "RuntimeError: nothing seen"


def test_summarise_physical() -> None:
    phys = _report()["physical"]
    assert phys["success_rate"] == pytest.approx(1 / 3)
    assert phys["successes"] == 1 and phys["n"] == 3 and phys["dropped"] == 1
    assert phys["outcomes"] == {"success": 1, "failure": 2}
    assert phys["per_category"] == {
        "mug": {"success_rate": 1.0, "successes": 1, "n": 1},
        "knife": {"success_rate": 0.0, "successes": 0, "n": 2}}
    assert [e["trial"] for e in phys["episodes"]] == [0, 0, 1]
    assert phys["episodes"][1]["dropped"] is True


def test_summarise_is_json_with_the_required_shape() -> None:
    report = json.loads(json.dumps(_report()))
    assert {"config", "rows", "physical"} <= set(report)
    for row in report["rows"]:
        assert {"method", "success_rate", "n", "per_category"} <= set(row)
        assert isinstance(row["success_rate"], float) and isinstance(row["n"], int)
    assert {"success_rate", "n"} <= set(report["physical"])
    config = report["config"]
    assert config["objects_dir"] == str(EXAMPLES) and config["trials"] == 3
    assert config["vlm"] == {"base_url": "http://127.0.0.1:9/v1"}  # no API key in the file
    assert "s3cret" not in json.dumps(report)


def test_summarise_empty() -> None:
    report = _report(trials=[], physical=[])
    assert all(row["success_rate"] == 0.0 and row["n"] == 0 for row in report["rows"])
    assert report["physical"]["success_rate"] == 0.0 and report["physical"]["n"] == 0
    assert report["median_candidates"] == 0.0 and report["best_choice_rate"] == 0.0
    json.dumps(report)


def _rates(**rates: float) -> dict[str, Any]:
    return {"rows": [{"method": m, "success_rate": r} for m, r in rates.items()]}


def test_paper_order_holds() -> None:
    assert paper_order_holds(_rates(A1=0.3, A2=0.8, A3=0.84, B1=0.6, B2=0.84, LAN=0.5)) == {
        "A1 < A2": True, "A2 <= A3": True, "B1 < B2": True}
    assert paper_order_holds(_rates(A1=0.3, A2=0.8, A3=0.8, B1=0.6, B2=0.84, LAN=0.0))[
        "A2 <= A3"] is True
    assert paper_order_holds(_rates(A1=0.8, A2=0.8, A3=0.7, B1=0.9, B2=0.84, LAN=0.0)) == {
        "A1 < A2": False, "A2 <= A3": False, "B1 < B2": False}
    # the hand-built trials: A1 0/3, A2 1/3, A3 2/3, B1 1/3, B2 2/3
    assert paper_order_holds(_report()) == {"A1 < A2": True, "A2 <= A3": True,
                                            "B1 < B2": True}


# --- timing helpers ----------------------------------------------------------------------------

def test_figure_of_known_samples() -> None:
    f = figure(list(range(1, 21)), episodes=2)
    assert f == {"median_s": 10.5, "p95_s": pytest.approx(19.05), "n": 20, "episodes": 2}
    g = figure(np.array([0.002, 0.001, 0.003]))
    assert g["median_s"] == 0.002 and g["p95_s"] == pytest.approx(0.0029) and g["n"] == 3
    assert figure([4.0]) == {"median_s": 4.0, "p95_s": 4.0, "n": 1}
    json.dumps(f)


def test_timed_counts_only_the_measured_calls(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = [0.0]
    monkeypatch.setattr(perf, "time", SimpleNamespace(perf_counter=lambda: clock[0]))
    durations = iter([100.0, 50.0, 1.0, 2.0, 3.0])
    calls = []

    def fn() -> None:
        calls.append(1)
        clock[0] += next(durations)

    samples = timed(fn, repeats=3, warmup=2)
    assert samples == [1.0, 2.0, 3.0] and len(calls) == 5
    f = figure(samples)
    assert f["median_s"] == 2.0 and f["p95_s"] == pytest.approx(2.9)
    clock[0] = 0.0
    durations = iter([0.5])
    assert timed(fn, repeats=1, warmup=0) == [0.5]


# --- one real trial ----------------------------------------------------------------------------

@pytest.mark.integration
def test_run_trial_on_the_library_mug() -> None:
    opts = AblationOptions(trials=1, instances=1, physical=0, grounder="oracle")
    spec = TrialSpec("mug", 0, 0, trial_seed(0, "mug", 0, 0), opts)
    result = run_trial(spec)
    assert result.error is None
    assert set(result.success) == set(result.success_surface) == set(result.p) == set(METHODS)
    assert result.n_candidates > 0 and result.backend == "sampler"
    assert result.grounder == "oracle"
    assert set(result.viewpoint) == {"distance_m", "elevation_rad", "azimuth_rad", "roll_rad"}
    for method in METHODS:
        p = result.p[method]
        assert p is None or 0.0 <= p <= 1.0
        if p is None:
            assert result.success[method] is False
        # the paper's metric: success needs p > 0.8
        assert not result.success[method] or (p is not None and p > 0.8)
    assert result.success["A3"] == result.success["B2"] and result.p["A3"] == result.p["B2"]
    assert result.any_passes or not any(result.success.values())
    assert result.wall_s > 0.0


# --- the commands ------------------------------------------------------------------------------

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@pytest.fixture
def cli(monkeypatch: pytest.MonkeyPatch) -> Any:
    """Invoke ``handover`` in-process with wide consoles; returns (exit code, plain output)."""
    from rich.console import Console
    from typer.testing import CliRunner

    from executive import cli as main_cli
    from executive.bench import cli as bench_cli

    monkeypatch.setenv("COLUMNS", "300")  # typer's error panels
    for module in (main_cli, bench_cli):
        monkeypatch.setattr(module, "out", Console(width=300))
        monkeypatch.setattr(module, "err", Console(width=300, stderr=True))
    runner = CliRunner()

    def invoke(*args: str) -> tuple[int, str, Any]:
        result = runner.invoke(main_cli.app, list(args))
        return result.exit_code, _ANSI.sub("", result.output), result.exception

    return invoke


@pytest.mark.integration
def test_bench_ablation_command(cli: Any, tmp_path: Path) -> None:
    out = tmp_path / "out.json"
    code, output, exc = cli("bench", "ablation", "--trials", "1", "--instances", "1",
                            "--categories", "mug,knife", "--physical", "0", "--workers", "1",
                            "--json", str(out))
    assert code == 0, output
    assert exc is None
    assert "handover-grasp success, 2 trials (oracle grounder, sampler grasps)" in output
    assert re.search(r"A3\s+│\s+both regions \(the method\)\s+│\s+\d/2\s+│.*│\s+84\.3%", output)
    assert "paper's ordering: A1 < A2" in output
    assert "per category" in output and "knife" in output
    report = json.loads(out.read_text())
    assert [row["method"] for row in report["rows"]] == list(METHODS)
    for row in report["rows"]:
        assert row["n"] == 2 and 0.0 <= row["success_rate"] <= 1.0
        assert set(row["per_category"]) == {"mug", "knife"}
    # no physical session ran: no rate (not 0), and every rate has its interval
    assert report["physical"]["n"] == 0 and report["physical"]["success_rate"] is None
    assert all(len(row["success_rate_ci"]) == 2 for row in report["rows"])
    assert report["version"]["version"]
    assert report["config"]["categories"] == ["mug", "knife"]
    assert report["config"]["workers"] == 1


@pytest.mark.parametrize(("args", "message"), [
    (("--grounder", "nope"), "unknown grounder 'nope'"),
    (("--categories", "nope"), "unknown categories ['nope']"),
    (("--objects", "/nonexistent"), "object set /nonexistent is not a folder"),
    (("--json", "/no/such/folder/out.json"), "folder /no/such/folder does not exist"),
    (("--grounder", "vlm"), "needs a VLM base URL"),
    (("--trials", "0"), "trials"),
])
def test_bench_ablation_bad_inputs(cli: Any, monkeypatch: pytest.MonkeyPatch,
                                   args: tuple[str, ...], message: str) -> None:
    from executive.bench import ablation

    def never(*a: Any, **k: Any) -> Any:
        raise AssertionError("no trial may run on bad input")

    monkeypatch.setattr(ablation, "run_ablation", never)
    monkeypatch.delenv("HANDOVER_VLM_BASE_URL", raising=False)
    code, output, exc = cli("bench", "ablation", "--trials", "1", "--physical", "0",
                            "--workers", "1", *args)
    assert code == 2, output
    assert isinstance(exc, SystemExit)
    assert message in output, output
    assert "Traceback" not in output


@pytest.mark.integration
def test_objects_check_lists_the_example_set(cli: Any) -> None:
    code, output, _ = cli("objects", "--objects", str(EXAMPLES), "--check")
    assert code == 0, output
    lines = [ln for ln in output.splitlines() if " instance 0: " in ln]
    assert [ln.split()[0] for ln in lines] == ["spatula", "hammer", "mug"]
    assert "long_spatula (long_spatula.urdf), a person holds box at [-0.065, 0.0, 0.011] m" \
        in output
    assert "red_cup (red_cup.urdf), a person holds handle - a red cup" in output
    assert "all 3 objects load and settle in pybullet" in output


def test_objects_with_a_broken_set(cli: Any, tmp_path: Path) -> None:
    folder = tmp_path / "broken"
    shutil.copytree(EXAMPLES, folder)
    (folder / "mallet.json").write_text('{"category": "hammer", "human": {"links": ["hilt"]}}')
    code, output, exc = cli("objects", "--objects", str(folder))
    assert code == 2 and isinstance(exc, SystemExit), output
    assert "mallet.json" in output and "human.links ['hilt'] are not links of mallet.urdf" \
        in output
    assert "Traceback" not in output


def test_objects_check_prints_the_tilt_an_object_settles_at(cli: Any, tmp_path: Path) -> None:
    folder = tmp_path / "tips"
    shutil.copytree(EXAMPLES, folder)
    spec = json.loads((folder / "mallet.json").read_text())
    (folder / "mallet.json").write_text(json.dumps({**spec, "resting_rpy": [0.9, 0.0, 0.0]}))
    (folder / "spare.urdf").write_text((folder / "mallet.urdf").read_text())
    code, output, _ = cli("objects", "--objects", str(folder), "--check")
    assert code == 0, output  # it tips over onto its side: information, not a failure
    assert "spare.urdf has no JSON description and is not used" in output
    row = next(ln for ln in output.splitlines() if ln.strip("│ ").startswith("mallet "))
    tilt = float(row.split("│")[3])
    assert 30.0 < tilt < 90.0, row
    assert "all 3 objects load and settle in pybullet" in output


def test_bench_runs_as_a_module() -> None:
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "bench", "--help"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "ablation" in proc.stdout and "perf" in proc.stdout


PERF_FIGURES = ("tree_tick", "grounding_postprocess", "grasps_sampler", "grasps_sampler_tree",
                "selection_500x500",
                "ik_ours", "ik_pybullet", "toppra", "ruckig_update", "decision_latency",
                "episode_wall", "handover_pose_search")


@pytest.mark.integration
def test_bench_perf_quick(cli: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # Contact-GraspNet, when installed, takes longer than everything else together
    monkeypatch.setattr(perf, "importlib",
                        SimpleNamespace(util=SimpleNamespace(find_spec=lambda name: None)))
    out = tmp_path / "perf.json"
    code, output, _ = cli("bench", "perf", "--quick", "--json", str(out))
    assert code == 0, output
    assert "timings on this machine" in output and "ik_ours" in output
    report = json.loads(out.read_text())
    figures = report["figures"]
    for name in PERF_FIGURES:
        f = figures[name]
        assert f["n"] >= 1, name
        assert 0.0 < f["median_s"] <= f["p95_s"], (name, f)
    assert 0.0 <= figures["ik_ours"]["success_rate"] <= 1.0
    assert figures["ik_ours"]["success_rate"] >= 0.9 and figures["ik_ours"]["n"] == 50
    assert figures["selection_500x500"]["n"] == 3 and figures["ruckig_update"]["n"] == 200
    assert figures["episode_wall"]["outcomes"] == ["mug: success"]
    assert "grasps_cgn" not in figures and "grasps_cgn" in report["notes"]
    assert report["options"] == {"repeats": 3, "ik_targets": 50, "episodes": ["mug"]}


# --- the VLM grounder in the ablation ----------------------------------------------------------

def _vlm_spec(server: Any, trial: int = 0) -> TrialSpec:
    vlm = {"base_url": server.base_url, "attempts": 2, "timeout": 5.0, "http_retries": 0,
           "backoff_base": 0.0}
    options = AblationOptions(trials=1, instances=1, grounder="vlm", physical=0, vlm=vlm)
    return TrialSpec("mug", 0, trial, trial_seed(0, "mug", 0, trial), options)


@pytest.mark.integration
def test_trial_with_the_vlm_uses_its_cells(vlm_server: Any) -> None:
    from tests.vlm_server import reply

    # the top rows for the person, the rest for the robot: both sides cover the mug
    vlm_server.set_script([reply("human: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10], "
                               "robot: [16, 17, 18, 19, 20, 21, 22, 23, 24, 25]")])
    result = run_trial(_vlm_spec(vlm_server))
    assert result.error is None, result.error
    assert result.grounder == "vlm"
    assert len(vlm_server.requests) == 1
    assert set(result.success) == set(METHODS)


@pytest.mark.integration
def test_trial_falls_back_to_the_geometric_grounder_when_the_vlm_fails(vlm_server: Any) -> None:
    from tests.vlm_server import status

    vlm_server.set_script([status(500)])
    result = run_trial(_vlm_spec(vlm_server))
    assert result.error is None, result.error
    assert result.grounder == "geometric"
    assert len(vlm_server.requests) == 2  # one question per attempt, no HTTP retries


@pytest.mark.integration
def test_a_physical_session_is_judged_on_the_five_criteria() -> None:
    """The mug's whole handover: planned, the tool at the handover pose within a millimetre
    (position control), a few millimetres of slip in the fingers, the executed grasp passing
    the paper's metric on the handle's true surface, and nothing unsafe."""
    from executive.bench.ablation import TrialSpec, run_physical, trial_seed

    opts = AblationOptions(trials=1, instances=1, physical=1, grounder="geometric",
                           categories=("mug",))
    result = run_physical(TrialSpec("mug", 0, 0, trial_seed(0, "mug", 0, 0), opts))
    assert result.success, result.reason
    c = result.criteria
    assert c is not None
    assert all(c[name] for name in ("plan", "reach", "stability", "affordance", "safe")), c
    assert c["reach_error_m"] < 0.001 and 0.0 < c["slip_m"] < 0.01
    assert c["affordance_p"] > 0.8
