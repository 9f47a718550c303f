"""Motion benchmark: IK against pybullet's, TOPP-RA against the limits, ruckig per update,
collision checks, and planning time per grasp attempt in simulated scenes.

Run from the repository root: ``python benchmarks/motion_bench.py [--quick]``. Prints one table
per part; ``--quick`` uses fewer targets and scenes. Timings on a shared 2-core machine are
noisy: compare figures from the same run.

- IK: 1,000 reachable targets from FK of random in-limit configurations; solved = within 1 mm
  and 0.01 rad by our FK (see ``benchmarks/ik_bench.py`` for the free-axis variant).
- TOPP-RA: moves through 2-4 random waypoints within +-1 rad of random configurations; the
  duration against a lower bound (the slowest joint's bang-bang time, coast at v_max if it is
  reached, on the total of its moves) and the largest sampled |qd| / v_max and |qdd| / a_max.
- ruckig: microseconds per ``JointRetargeter.update`` with the goal moving every cycle.
- Collision: one configuration against a scene with the table, an object cloud and a person.
- Planning: ``plan_grasp`` on the first sampler grasps of simulated scenes (objects x seeds),
  with the outcome of each attempt (planned, IK, straight line, collision and the pair).
"""

from __future__ import annotations

import argparse
import collections
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from executive.config import SessionConfig  # noqa: E402
from executive.sim.platform import PyBulletPlatform  # noqa: E402
from motion.collision import CollisionScene  # noqa: E402
from motion.exceptions import IKError, PlanningError  # noqa: E402
from motion.grasp_plan import plan_grasp  # noqa: E402
from motion.ik import solve_ik  # noqa: E402
from motion.planning_scene import populate_scene  # noqa: E402
from motion.retarget import JointRetargeter  # noqa: E402
from motion.robot import RobotModel  # noqa: E402
from motion.speed_zone import SpeedZone  # noqa: E402
from motion.trajectory import TrajectoryOptions, time_optimal  # noqa: E402
from perception.grasp_proposals import propose_grasps  # noqa: E402
from perception.pointcloud import observe_object  # noqa: E402

POS_TOL, ROT_TOL = 1e-3, 1e-2


def _load_ik_bench():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("ik_bench", ROOT / "benchmarks" / "ik_bench.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _ms(x: list[float] | np.ndarray) -> str:
    a = np.asarray(x) * 1e3
    return f"median {np.median(a):7.3f} ms  p95 {np.percentile(a, 95):7.3f} ms"


def bench_ik(model: RobotModel, n: int) -> None:
    ik_bench = _load_ik_bench()
    rng = np.random.default_rng(1)
    targets = [model.fk(model.random_configuration(rng)) for _ in range(n)]
    pb = ik_bench._pybullet_solver(model)
    print(f"\nIK, {n} reachable targets (1 mm / 0.01 rad)")
    for name in ("ours", "pybullet"):
        times, ok = [], 0
        for T in targets:
            t0 = time.perf_counter()
            q = solve_ik(model, T).q if name == "ours" else pb(T, null_space=False)
            times.append(time.perf_counter() - t0)
            dp, dr = ik_bench._errors(model, q, T)
            ok += dp <= POS_TOL and dr <= ROT_TOL
        print(f"  {name:9s} {ok:5d}/{n} = {100 * ok / n:5.1f} %   {_ms(times)}")


def _bang_bang(d: float, v: float, a: float) -> float:
    return d / v + v / a if d > v * v / a else 2.0 * np.sqrt(d / a)


def bench_toppra(model: RobotModel, n: int) -> None:
    rng = np.random.default_rng(2)
    opts = TrajectoryOptions(velocity_scale=0.6)
    v, a = model.v_max * opts.velocity_scale, model.a_max
    times, ratios, v_ratio, a_ratio = [], [], 0.0, 0.0
    for _ in range(n):
        q0 = model.random_configuration(rng, margin=0.3)
        k = int(rng.integers(2, 5))
        wp = np.vstack([q0, q0 + rng.uniform(-1.0, 1.0, (k - 1, 7))])
        wp[:, ~model.continuous] = np.clip(wp[:, ~model.continuous], model.q_lower[
            ~model.continuous] + 0.05, model.q_upper[~model.continuous] - 0.05)
        t0 = time.perf_counter()
        traj = time_optimal(wp, model.v_max, model.a_max, opts)
        times.append(time.perf_counter() - t0)
        dist = np.abs(np.diff(wp, axis=0)).sum(axis=0)
        bound = max(_bang_bang(d, vi, ai) for d, vi, ai in zip(dist, v, a, strict=True))
        ratios.append(traj.duration / bound)
        v_ratio = max(v_ratio, float(np.max(np.abs(traj.velocities) / v)))
        a_ratio = max(a_ratio, float(np.max(np.abs(traj.accelerations) / a)))
    print(f"\nTOPP-RA, {n} moves through 2-4 waypoints (velocity scale 0.6)")
    print(f"  time per call          {_ms(times)}")
    print(f"  duration / lower bound median {np.median(ratios):.2f}, "
          f"p95 {np.percentile(ratios, 95):.2f}")
    print(f"  peak |qd| / v_max {v_ratio:.4f}, peak |qdd| / a_max {a_ratio:.4f} "
          "(<= 1 means within the limits)")


def bench_speed_zone(model: RobotModel) -> None:
    from perception.types import HumanKeypoints

    scene = CollisionScene(model)
    scene.set_table(0.0)
    scene.set_person(HumanKeypoints(np.array([0.98, 0.18, 0.60]), np.array([0.95, 0.2, 0.31]),
                                    np.array([0.86, 0.2, 0.06]), 0.0))
    zone = SpeedZone(model, scene)
    q0 = model.observe
    T = model.fk(q0)
    T[:3, 3] = [0.72, 0.12, 0.20]
    q1 = solve_ik(model, T, q_seed=q0).q
    opts = TrajectoryOptions(velocity_scale=1.0)
    t0 = time.perf_counter()
    free = time_optimal(np.vstack([q0, q1]), model.v_max, model.a_max, opts)
    t1 = time.perf_counter()
    capped = time_optimal(np.vstack([q0, q1]), model.v_max, model.a_max, opts,
                          speed_limit=zone)
    t2 = time.perf_counter()

    def peak_in_zone(traj) -> float:  # type: ignore[no-untyped-def]
        return max((zone.tool_speed(q, qd) for q, qd in zip(traj.positions, traj.velocities,
                                                            strict=True)
                    if zone.person_distance(q) < 0.5), default=0.0)

    print("\nReduced speed near the person (observation pose to 0.25 m from the person)")
    print(f"  unlimited: {free.duration:.2f} s, peak tool speed within 0.5 m "
          f"{peak_in_zone(free):.3f} m/s, {1e3 * (t1 - t0):.1f} ms to plan")
    print(f"  limited:   {capped.duration:.2f} s, peak tool speed within 0.5 m "
          f"{peak_in_zone(capped):.3f} m/s (cap 0.25), {1e3 * (t2 - t1):.1f} ms to plan")


def bench_ruckig(model: RobotModel, cycles: int) -> None:
    r = JointRetargeter(model.v_max, model.a_max, 1.0 / 240.0)
    r.reset(model.home)
    ns = np.empty(cycles)
    clock = time.perf_counter_ns
    for k in range(cycles):
        r.set_target(model.home + 0.4 * np.sin(2 * np.pi * k / 480.0))
        t0 = clock()
        r.update()
        ns[k] = clock() - t0
    us = ns / 1e3
    print(f"\nruckig, {cycles} updates at 240 Hz, goal moving every cycle")
    print(f"  per update median {np.median(us):.2f} us, p95 {np.percentile(us, 95):.2f} us "
          "(budget 20 us)")


def bench_planning(model: RobotModel, objects: list[str], seeds: list[int],
                   per_scene: int) -> None:
    cfg = SessionConfig()
    scene = CollisionScene(model)
    zone = SpeedZone(model, scene)
    times: list[float] = []
    check_times: list[float] = []
    outcomes: collections.Counter[str] = collections.Counter()
    for obj in objects:
        for seed in seeds:
            with PyBulletPlatform(cfg.sim, obj, 0, seed, model.observe) as platform:
                platform.step(0.5)
                frame = platform.capture()
                mask = np.asarray(frame.segmentation == platform.object.body_id)
                obs = observe_object(frame, mask, obj)
                people = platform.people()
                populate_scene(scene, obs, platform.joint_positions(),
                               people[0] if people else None)
                grasps = propose_grasps(obs, "sampler", seed).grasps[:per_scene]
                q0 = platform.joint_positions()
            for g in grasps:
                t0 = time.perf_counter()
                try:
                    plan_grasp(model, q0, g.T_world_grasp, scene, speed_limit=zone)
                    outcomes["planned"] += 1
                except PlanningError as exc:
                    text = str(exc)
                    if "collides" in text:
                        pair = text.split("collides: ")[-1].split(" at configuration")[0]
                        outcomes[f"collision: {pair}"] += 1
                    elif "unreachable" in text:
                        outcomes["pre-grasp unreachable"] += 1
                    else:
                        outcomes["straight line or limits"] += 1
                except IKError:
                    outcomes["pre-grasp unreachable"] += 1
                times.append(time.perf_counter() - t0)
            rng = np.random.default_rng(seed)
            qs = [model.random_configuration(rng) for _ in range(300)]
            for q in qs:
                t0 = time.perf_counter()
                scene.first_contact(q)
                check_times.append(time.perf_counter() - t0)
    n = sum(outcomes.values())
    print(f"\nCollision check of one configuration (table, object and person in the scene): "
          f"median {1e6 * np.median(check_times):.1f} us, p95 "
          f"{1e6 * np.percentile(check_times, 95):.1f} us")
    print(f"\nPlanning per grasp attempt, {n} attempts on {len(objects)} objects x "
          f"{len(seeds)} seeds (first {per_scene} sampler grasps each)")
    print(f"  time {_ms(times)}")
    for what, k in outcomes.most_common():
        print(f"  {what:55s} {k:4d} ({100 * k / n:4.1f} %)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer targets and scenes")
    args = ap.parse_args()
    model = RobotModel()
    bench_ik(model, 200 if args.quick else 1000)
    bench_toppra(model, 30 if args.quick else 200)
    bench_speed_zone(model)
    bench_ruckig(model, 5000 if args.quick else 20000)
    objects = ["mug", "hammer"] if args.quick else ["mug", "hammer", "knife", "bottle",
                                                      "spatula", "kettle"]
    bench_planning(model, objects, [0] if args.quick else [0, 1], 10 if args.quick else 20)


if __name__ == "__main__":
    main()
