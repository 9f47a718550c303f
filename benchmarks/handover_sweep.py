"""End-to-end simulated handovers over the object library: outcome per category and grounder.

    python benchmarks/handover_sweep.py                       # all categories, seed 0, both
    python benchmarks/handover_sweep.py --seeds 0,1,2 --grounders geometric --jobs 2
    python benchmarks/handover_sweep.py --grounders geometric --grasps cgn

    python benchmarks/handover_sweep.py --person moves_hand

Prints one line per episode (with the peak tool speed within 0.5 m of the person and the speed,
separation and contact violations the monitor saw) and a table of successes per category and
grounder.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor


def _episode(args: tuple[str, int, str, str, str]) -> tuple[str, int, str, str, str, float,
                                                          tuple[float, float], int, int]:
    from executive.config import PersonConfig, SessionConfig, SimConfig
    from executive.sim.session import run_simulated

    category, seed, grounder, grasps, person = args
    t0 = time.perf_counter()
    result = run_simulated(SessionConfig(
        object=category, seed=seed, grasps=grasps, grounder=grounder,  # type: ignore[arg-type]
        sim=SimConfig(person=PersonConfig(behaviour=person))))  # type: ignore[arg-type]
    s = result.safety
    violations = () if s is None else s.violations
    return (category, seed, grounder, result.outcome, result.reason, time.perf_counter() - t0,
            (0.0, 0.0) if s is None else (s.peak_tool_speed_near_person,
                                          s.peak_commanded_near_person),
            sum(v.kind != "pushed" for v in violations),
            sum(v.kind == "pushed" for v in violations))


def main() -> None:
    from executive.sim.object_library import CATEGORIES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--categories", default=",".join(CATEGORIES))
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--grounders", default="oracle,geometric")
    parser.add_argument("--grasps", default="sampler", help="grasp back end: sampler | cgn")
    parser.add_argument("--person", default="cooperative", help="simulated person behaviour")
    parser.add_argument("--jobs", type=int, default=2)
    a = parser.parse_args()
    objects = a.categories.split(",")
    seeds = [int(s) for s in a.seeds.split(",")]
    grounders = a.grounders.split(",")
    runs = [(o, s, g, a.grasps, a.person) for o in objects for s in seeds for g in grounders]
    wins: dict[tuple[str, str], int] = defaultdict(int)
    peak, peak_cmd, violations, pushes = 0.0, 0.0, 0, 0
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        for cat, seed, grounder, outcome, reason, wall, (v_near, v_cmd), n_viol, n_push in \
                pool.map(_episode, runs):
            wins[(cat, grounder)] += outcome == "success"
            peak, peak_cmd = max(peak, v_near), max(peak_cmd, v_cmd)
            violations, pushes = violations + n_viol, pushes + n_push
            print(f"{cat:12s} seed {seed:<3d} {grounder:10s} {outcome:10s} {wall:5.1f} s  "
                  f"v<0.5m {v_near:.3f} (cmd {v_cmd:.3f}) m/s  {n_viol} viol. {n_push} pushed  "
                  f"{reason[:50]}", flush=True)
    print(f"\n{'category':12s} " + " ".join(f"{g:>10s}" for g in grounders))
    for cat in objects:
        print(f"{cat:12s} " + " ".join(f"{wins[(cat, g)]:>7d}/{len(seeds):<2d}"
                                       for g in grounders))
    totals = " ".join(f"{sum(wins[(c, g)] for c in objects):>6d}/{len(objects) * len(seeds):<3d}"
                      for g in grounders)
    print(f"{'all':12s} {totals}")
    print(f"{len(runs)} episodes in {time.perf_counter() - t0:.0f} s wall ({a.jobs} processes); "
          f"peak tool speed within 0.5 m of the person {peak:.3f} m/s measured, "
          f"{peak_cmd:.3f} m/s commanded; "
          f"{violations} monitor violations (speed commanded, separation, contact), {pushes} "
          "speed violations of an arm pushed by the object or the person")


if __name__ == "__main__":
    main()
