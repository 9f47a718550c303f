"""Re-targeting benchmark: cost of one `JointRetargeter.update` per control cycle.

Run from the repository root: ``python benchmarks/retarget_bench.py [cycles]`` (default 20000).
Three cases on the Gen3 limits at 240 Hz, each from rest at the home posture:

- ``fixed``: one goal 0.5 rad away on every joint (ruckig plans once, then samples);
- ``sinusoid``: the goal moves a little every cycle (ruckig replans every cycle);
- ``jump``: the goal jumps to a new random point within +-0.5 rad every 30 cycles.

Prints the median, 95th percentile and max of the time spent in ``update()`` [us], and for the
moving cases the time of the ``set_target()`` call as well. The budget is checked on the 95th
percentile; the max is set by the OS scheduler (and the garbage collector), not by the code.
Then times `plan_retarget_trajectory` for a 0.3 rad move. The requirement is at most 20 us per
update.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from motion.retarget import JointRetargeter, plan_retarget_trajectory  # noqa: E402
from motion.robot import RobotModel  # noqa: E402

DT = 1.0 / 240.0
LIMIT_US = 20.0
_MODEL = RobotModel()
_V_MAX, _A_MAX, _HOME = _MODEL.v_max, _MODEL.a_max, _MODEL.home


def _stats(ns: np.ndarray) -> str:
    us = ns / 1e3
    return (f"median {np.median(us):6.2f}  p95 {np.percentile(us, 95):6.2f}  "
            f"max {np.max(us):7.2f}")


def _run_case(goal_at: Callable[[int], np.ndarray | None], cycles: int) -> tuple[
        np.ndarray, np.ndarray]:
    """Times of update() and of set_target() [ns]; ``goal_at(k)`` None keeps the goal."""
    r = JointRetargeter(_V_MAX, _A_MAX, DT)
    r.reset(_HOME)
    update_ns = np.empty(cycles, dtype=np.int64)
    target_ns = []
    clock = time.perf_counter_ns
    for k in range(cycles):
        goal = goal_at(k)
        if goal is not None:
            t0 = clock()
            r.set_target(goal)
            target_ns.append(clock() - t0)
        t0 = clock()
        r.update()
        update_ns[k] = clock() - t0
    return update_ns, np.array(target_ns, dtype=np.int64)


def main(cycles: int = 20000) -> None:
    rng = np.random.default_rng(0)
    fixed_goal = _HOME + 0.5
    jumps = _HOME + rng.uniform(-0.5, 0.5, size=(cycles // 30 + 1, 7))
    phase = np.arange(7)
    # Precomputed so the loop times the retargeter, not the goal generator.
    sinusoid = _HOME + 0.3 * np.sin(2.0 * np.pi * 0.5 * DT * np.arange(cycles)[:, None] + phase)
    cases: dict[str, Callable[[int], np.ndarray | None]] = {
        "fixed": lambda k: fixed_goal if k == 0 else None,
        "sinusoid": lambda k: sinusoid[k],
        "jump/30": lambda k: jumps[k // 30] if k % 30 == 0 else None,
    }

    print(f"JointRetargeter.update, 7 joints, dt = {DT * 1e3:.3f} ms, {cycles} cycles per case")
    # Judged on the 95th percentile: the max is set by the OS preempting the process.
    worst_p95 = 0.0
    _run_case(cases["sinusoid"], 2000)  # warm-up (imports, caches)
    for name, goal_at in cases.items():
        update_ns, target_ns = _run_case(goal_at, cycles)
        worst_p95 = max(worst_p95, float(np.percentile(update_ns, 95)) / 1e3)
        print(f"  {name:9s} update      {_stats(update_ns)} us")
        if name == "jump/30":  # the replanning cycles alone, 1 in 30 of the above
            print(f"  {'':9s} on a jump   {_stats(update_ns[::30])} us")
        if target_ns.shape[0] > 1:
            print(f"  {'':9s} set_target  {_stats(target_ns)} us")
    verdict = "meets" if worst_p95 <= LIMIT_US else "MISSES"
    print(f"  worst p95 update {worst_p95:.2f} us: {verdict} the {LIMIT_US:.0f} us budget")

    goal = _HOME + 0.3
    plan_ns = []
    for _ in range(200):
        t0 = time.perf_counter_ns()
        traj = plan_retarget_trajectory(_HOME, None, None, goal, _V_MAX, _A_MAX, None, DT)
        plan_ns.append(time.perf_counter_ns() - t0)
    print(f"plan_retarget_trajectory, 0.3 rad on every joint ({traj.duration:.3f} s, "
          f"{traj.times.shape[0]} samples): {_stats(np.array(plan_ns))} us")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20000)
