"""Timing figures of every stage, on this machine: median and 95th percentile.

Each figure is measured in one process, one after the other, so their ratios are comparable
within a run; absolute figures move with the machine's load (the load average is reported).

* ``tree_tick``: one ``tree.tick()`` of the full handover tree during whole simulated
  episodes (the leaves' heavy work runs in jobs the tick only starts); ``tree_tick_with_jobs``
  the tick plus waiting for the jobs it started, as the lock-stepped simulation does.
* ``grounding_postprocess``: the numbered grid drawn over the detector's box, the region masks
  and the region clouds from a grounder's cells.
* ``grasps_sampler``, ``grasps_cgn`` (when Contact-GraspNet is installed): candidates for one
  observation; ``grasps_sampler_tree``: the sampler as the tree asks it by default, thin parts
  pinched and approaches leaning towards the person's region.
* ``selection_2000x2000``: the paper's score and ranking with 2,000 robot-region grasps
  against 2,000 person's-region grasps.
* ``ik_ours``, ``ik_pybullet``, ``ik_pybullet_null_space``: one solve per target, 1,000
  reachable targets (forward kinematics of random in-limit configurations), with the success
  rate at 1 mm / 0.01 rad; pybullet's ``calculateInverseKinematics`` gets 100 iterations from
  the observation pose, plain and with its null-space options (limits, ranges, rest pose).
* ``toppra``: a time-optimal trajectory through 2-4 random waypoints.
* ``ruckig_update``: one update of the streaming retargeter, the goal moving every cycle.
* ``handover_pose_search``: the search for the person's least-effort hand point and a
  reachable tool pose, on an episode's own inputs.
* ``decision_latency``: wall time from the start of a session (the operator's request) to the
  first motion command that moves the arm: perceive, ground, propose, rank and plan;
  ``decision_latency_sim`` the same in simulated time, which in lock-step stands still while a
  leaf's job computes, so it counts the tree's ticks (waiting for a still arm, one tick per
  step).
* ``episode_wall``: one whole cooperative episode's wall time, with its simulated time and the
  ratio (``sim_per_wall`` > 1: faster than real time).
"""

from __future__ import annotations

import importlib.util
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from executive.sim import quiet_stdout

POS_TOL, ROT_TOL = 1e-3, 1e-2  # m, rad: an IK answer counts as solved within these


@dataclass(frozen=True)
class PerfOptions:
    """How much to measure.

    Attributes
    ----------
    repeats : samples of each short figure
    ik_targets : IK targets (each solved once by each solver)
    episodes : objects of the cooperative episodes (seed 0) for the tree, latency and episode
    seed : seed of the random targets and waypoints
    """

    repeats: int = 20
    ik_targets: int = 1000
    episodes: tuple[str, ...] = ("mug", "knife", "hammer", "flashlight", "bottle")
    seed: int = 1
    ruckig_cycles: int = 2000
    selection_size: int = 2000
    cgn: bool = True  # time Contact-GraspNet when it is installed
    notes: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.repeats < 3 or self.ik_targets < 10 or not self.episodes:
            raise ValueError("perf needs repeats >= 3, ik_targets >= 10 and an episode")

    @classmethod
    def quick(cls) -> PerfOptions:
        """A smoke run: few samples, 50 IK targets, one episode, no Contact-GraspNet."""
        return cls(repeats=3, ik_targets=50, episodes=("mug",), ruckig_cycles=200,
                   selection_size=500, cgn=False)


def figure(samples: list[float] | np.ndarray, **extra: Any) -> dict[str, Any]:
    """``{"median_s", "p95_s", "n", ...extra}`` of samples in seconds."""
    x = np.asarray(samples, dtype=float)
    return {"median_s": float(np.median(x)), "p95_s": float(np.percentile(x, 95)),
            "n": int(x.size), **extra}


def timed(fn: Callable[[], object], repeats: int, warmup: int = 1) -> list[float]:
    """Wall times of ``repeats`` calls of ``fn`` after ``warmup`` unmeasured ones, s."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


# --- episodes: the tree, the latency, the whole episode and the handover-pose search -----------

def _measure_episode(name: str, repeats: int) -> dict[str, Any]:
    """One cooperative episode of ``name`` (seed 0) with its tree ticks, platform steps and
    first motion command timed; then the handover-pose search re-run on its inputs."""
    from behaviours.compute_handover_pose import ComputeHandoverPose
    from executive.config import SessionConfig
    from executive.sim.session import simulated_session

    session = simulated_session(SessionConfig(object=name, seed=0, grounder="geometric"))
    platform = session.platform
    ticks: list[float] = []
    ticks_jobs: list[float] = []
    first: list[tuple[float, float]] = []
    step_s = [0.0]
    tree_tick, step, tick_once = session.tree.tick, platform.step, session.tick_once
    execute = platform.execute

    def timed_tick(*a: Any, **k: Any) -> None:
        t0 = time.perf_counter()
        tree_tick(*a, **k)
        ticks.append(time.perf_counter() - t0)

    def timed_step(dt: float) -> None:
        t0 = time.perf_counter()
        step(dt)
        step_s[0] = time.perf_counter() - t0

    def timed_once() -> bool:
        t0 = time.perf_counter()
        running = bool(tick_once())
        ticks_jobs.append(time.perf_counter() - t0 - step_s[0])
        step_s[0] = 0.0
        return running

    def first_execute(traj: Any) -> None:
        # a move to where the arm already is (the observation pose) is no decision
        moves = float(np.max(np.abs(traj.positions[-1] - traj.positions[0]))) > 0.01
        if not first and moves:
            first.append((time.perf_counter(), platform.now()))
        execute(traj)

    session.tree.tick = timed_tick  # type: ignore[method-assign]
    platform.step = timed_step  # type: ignore[method-assign]
    session.tick_once = timed_once  # type: ignore[method-assign]
    platform.execute = first_execute  # type: ignore[method-assign,assignment]
    try:
        w0, s0 = time.perf_counter(), platform.now()
        result = session.run()
        pose: list[float] = []
        leaf = next((n for n in session.root.iterate() if isinstance(n, ComputeHandoverPose)),
                    None)
        if leaf is not None and result.outcome == "success":
            pose = timed(leaf.job(), repeats)
    finally:
        platform.close()
    return {"ticks": ticks, "ticks_jobs": ticks_jobs, "outcome": f"{name}: {result.outcome}",
            "wall": result.wall_time, "sim": result.sim_time, "pose": pose,
            "latency": (first[0][0] - w0, first[0][1] - s0) if first else None}


def _episode_figures(opts: PerfOptions, figures: dict[str, Any]) -> None:
    runs = [_measure_episode(name, max(3, opts.repeats // 4)) for name in opts.episodes]
    figures["tree_tick"] = figure([t for r in runs for t in r["ticks"]], episodes=len(runs))
    figures["tree_tick_with_jobs"] = figure([t for r in runs for t in r["ticks_jobs"]],
                                            episodes=len(runs))
    latency = [r["latency"] for r in runs if r["latency"] is not None]
    if latency:
        figures["decision_latency"] = figure([w for w, _ in latency], episodes=len(latency))
        figures["decision_latency_sim"] = figure([s for _, s in latency], episodes=len(latency))
    walls, sims = np.array([r["wall"] for r in runs]), np.array([r["sim"] for r in runs])
    figures["episode_wall"] = figure(walls, sim_median_s=float(np.median(sims)),
                                     sim_per_wall=float(np.median(sims / walls)),
                                     outcomes=[r["outcome"] for r in runs])
    pose = [t for r in runs for t in r["pose"]]
    if pose:
        figures["handover_pose_search"] = figure(pose)


# --- perception ----------------------------------------------------------------------------------

def _perception_figures(opts: PerfOptions, figures: dict[str, Any]) -> None:
    from executive.sim.snapshot import observe_scene
    from perception.grasp_proposals import lean_point, propose_grasps
    from perception.grounding import OracleGrounder, region_masks
    from perception.visual_prompt import draw_visual_prompt

    obs = observe_scene("mug", 0, 0)
    prompt = draw_visual_prompt(obs.frame.rgb, obs.bbox, 5)
    cells = OracleGrounder().ground(prompt, obs)

    def post() -> None:
        region_masks(draw_visual_prompt(obs.frame.rgb, obs.bbox, 5), obs, cells)

    figures["grounding_postprocess"] = figure(timed(post, opts.repeats))
    counts: list[int] = []

    def sampler() -> None:
        counts.append(len(propose_grasps(obs, "sampler", 0).grasps))

    figures["grasps_sampler"] = figure(timed(sampler, opts.repeats),
                                       median_grasps=float(np.median(counts)))
    # as the tree asks by default: thin parts pinched, approaches leaning to the person's part
    lean = lean_point(region_masks(prompt, obs, cells).pc_human)
    counts.clear()

    def sampler_tree() -> None:
        counts.append(len(propose_grasps(obs, "sampler", 0, lean_towards=lean,
                                         thin_parts=True).grasps))

    figures["grasps_sampler_tree"] = figure(timed(sampler_tree, opts.repeats),
                                            median_grasps=float(np.median(counts)))
    if not opts.cgn:
        opts.notes["grasps_cgn"] = "not timed in a quick run"
    elif all(importlib.util.find_spec(m) is not None
             for m in ("torch", "torch_geometric", "cgn_pytorch")):
        counts.clear()

        def cgn() -> None:
            counts.append(len(propose_grasps(obs, "cgn", 0).grasps))

        figures["grasps_cgn"] = figure(timed(cgn, max(3, opts.repeats // 4)),
                                       median_grasps=float(np.median(counts)))
    else:
        opts.notes["grasps_cgn"] = "Contact-GraspNet is not installed (the cgn extra)"


def _selection_figure(opts: PerfOptions, figures: dict[str, Any]) -> None:
    from scipy.spatial.transform import Rotation

    from perception.grasp_selection import rank_grasps
    from perception.types import Grasp

    rng = np.random.default_rng(opts.seed)
    n = opts.selection_size
    # robot grasps on a bar at x < 0, person's grasps on a bar at x > 0.05 (3 cm apart at least)
    T = np.tile(np.eye(4), (2 * n, 1, 1))
    T[:, :3, :3] = Rotation.random(2 * n, random_state=rng).as_matrix()
    T[:n, :3, 3] = rng.uniform([-0.15, -0.01, 0.0], [-0.02, 0.01, 0.02], (n, 3))
    T[n:, :3, 3] = rng.uniform([0.03, -0.01, 0.0], [0.15, 0.01, 0.02], (n, 3))
    grasps = [Grasp(T_world_grasp=t, width=0.03, quality=1.0) for t in T]
    pc_robot = T[:n, :3, 3] + rng.normal(0.0, 0.002, (n, 3))
    pc_human = T[n:, :3, 3] + rng.normal(0.0, 0.002, (n, 3))

    def rank() -> None:
        ranking = rank_grasps(grasps, pc_human, pc_robot, mode="A3")
        assert len(ranking.grasps) == n

    figures[f"selection_{n}x{n}"] = figure(timed(rank, max(3, opts.repeats // 2)))


# --- motion --------------------------------------------------------------------------------------

def pybullet_ik(model: Any) -> tuple[Callable[[np.ndarray, bool], np.ndarray],
                                      Callable[[], None]]:
    """pybullet's ``calculateInverseKinematics`` on our arm from the observation pose with 100
    iterations, plain or with its null-space options (limits, ranges, rest pose)."""
    from scipy.spatial.transform import Rotation

    from executive.sim.bullet import pybullet as p
    from motion.robot import ARM_JOINTS, URDF_PATH

    with quiet_stdout():
        client = p.connect(p.DIRECT)
    body = p.loadURDF(str(URDF_PATH), useFixedBase=True, physicsClientId=client)
    joints = range(p.getNumJoints(body, physicsClientId=client))
    info = [p.getJointInfo(body, j, physicsClientId=client) for j in joints]
    tool = next(j for j in joints if info[j][12].decode() == "tool_frame")
    movable = [j for j in joints if info[j][2] != p.JOINT_FIXED]
    slots = [movable.index(next(j for j in joints if info[j][1].decode() == n))
             for n in ARM_JOINTS]
    lo = [info[j][8] if info[j][8] <= info[j][9] else -2 * np.pi for j in movable]
    hi = [info[j][9] if info[j][8] <= info[j][9] else 2 * np.pi for j in movable]
    rest = [0.0] * len(movable)
    for slot, angle in zip(slots, model.observe, strict=True):
        rest[slot] = float(angle)
    ranges = [b - a for a, b in zip(lo, hi, strict=True)]

    def solve(T: np.ndarray, null_space: bool) -> np.ndarray:
        for slot, j in enumerate(movable):
            p.resetJointState(body, j, rest[slot], physicsClientId=client)
        extra: dict[str, Any] = dict(lowerLimits=lo, upperLimits=hi, jointRanges=ranges,
                                     restPoses=rest) if null_space else {}
        sol = p.calculateInverseKinematics(
            body, tool, T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
            maxNumIterations=100, residualThreshold=1e-5, physicsClientId=client, **extra)
        return np.array([sol[s] for s in slots])

    return solve, lambda: p.disconnect(client)


def _ik_figures(opts: PerfOptions, figures: dict[str, Any]) -> None:
    from scipy.spatial.transform import Rotation

    from motion.ik import solve_ik
    from motion.robot import RobotModel

    model = RobotModel()
    rng = np.random.default_rng(opts.seed)
    targets = [model.fk(model.random_configuration(rng)) for _ in range(opts.ik_targets)]

    def solved(q: np.ndarray, T: np.ndarray) -> bool:
        A = model.fk(q)
        dr = np.linalg.norm(Rotation.from_matrix(A[:3, :3].T @ T[:3, :3]).as_rotvec())
        return bool(np.linalg.norm(A[:3, 3] - T[:3, 3]) < POS_TOL and dr < ROT_TOL)

    pb_solve, pb_close = pybullet_ik(model)
    try:
        solvers: tuple[tuple[str, Callable[[np.ndarray], np.ndarray]], ...] = (
            ("ik_ours", lambda T: solve_ik(model, T, model.observe).q),
            ("ik_pybullet", lambda T: pb_solve(T, False)),
            ("ik_pybullet_null_space", lambda T: pb_solve(T, True)))
        for name, solve in solvers:
            times, ok = [], 0
            for T in targets:
                t0 = time.perf_counter()
                q = solve(T)
                times.append(time.perf_counter() - t0)
                ok += solved(q, T)
            figures[name] = figure(times, success_rate=ok / len(targets), targets=len(targets))
    finally:
        pb_close()


def _trajectory_figures(opts: PerfOptions, figures: dict[str, Any]) -> None:
    from motion.retarget import JointRetargeter
    from motion.robot import RobotModel
    from motion.trajectory import TrajectoryOptions, time_optimal

    model = RobotModel()
    rng = np.random.default_rng(opts.seed)
    bounded = ~model.continuous
    times = []
    for _ in range(opts.repeats):
        q0 = model.random_configuration(rng, margin=0.3)
        k = int(rng.integers(2, 5))
        wp = np.vstack([q0, q0 + rng.uniform(-1.0, 1.0, (k - 1, 7))])
        wp[:, bounded] = np.clip(wp[:, bounded], model.q_lower[bounded] + 0.05,
                                 model.q_upper[bounded] - 0.05)
        t0 = time.perf_counter()
        time_optimal(wp, model.v_max, model.a_max, TrajectoryOptions(velocity_scale=0.6))
        times.append(time.perf_counter() - t0)
    figures["toppra"] = figure(times)
    r = JointRetargeter(model.v_max, model.a_max, 1.0 / 240.0)
    r.reset(model.home)
    updates = []
    for k in range(opts.ruckig_cycles):
        r.set_target(model.home + 0.4 * np.sin(2 * np.pi * k / 480.0))
        t0 = time.perf_counter()
        r.update()
        updates.append(time.perf_counter() - t0)
    figures["ruckig_update"] = figure(updates)


STAGES: tuple[tuple[str, Callable[[PerfOptions, dict[str, Any]], None]], ...] = (
    ("perception", _perception_figures),
    ("selection", _selection_figure),
    ("IK", _ik_figures),
    ("trajectories", _trajectory_figures),
    ("episodes", _episode_figures),
)


def run_perf(options: PerfOptions | None = None,
             progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every figure: ``{"figures": {name: {"median_s", "p95_s", "n", ...}}, "machine": ...}``."""
    opts = options or PerfOptions()
    figures: dict[str, Any] = {}
    for name, stage in STAGES:
        if progress is not None:
            progress(name)
        stage(opts, figures)
    return {"figures": figures, "notes": dict(opts.notes),
            "machine": {"cpus": os.cpu_count(), "load_average": list(os.getloadavg())},
            "options": {"repeats": opts.repeats, "ik_targets": opts.ik_targets,
                        "episodes": list(opts.episodes)}}


def _fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def perf_table(report: dict[str, Any]) -> Any:
    """A rich table of the figures."""
    from rich.table import Table

    load = report["machine"]["load_average"]
    table = Table(title=f"timings on this machine ({report['machine']['cpus']} CPUs, load "
                        f"{load[0]:.1f})")
    for col in ("figure", "median", "p95", "n", "notes"):
        table.add_column(col, justify="left" if col in ("figure", "notes") else "right")
    for name, f in report["figures"].items():
        extra = []
        if "success_rate" in f:
            extra.append(f"solved {100.0 * f['success_rate']:.1f}%")
        if "median_grasps" in f:
            extra.append(f"{f['median_grasps']:.0f} grasps")
        if "sim_per_wall" in f:
            extra.append(f"sim {f['sim_median_s']:.1f} s, {f['sim_per_wall']:.1f}x real time")
        table.add_row(name, _fmt(f["median_s"]), _fmt(f["p95_s"]), str(f["n"]),
                      ", ".join(extra))
    for name, note in report.get("notes", {}).items():
        table.add_row(name, "-", "-", "0", note)
    return table
