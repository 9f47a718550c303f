"""End-to-end simulated handovers over the object library: outcome per category and grounder.

    python benchmarks/handover_sweep.py                       # all categories, seed 0, both
    python benchmarks/handover_sweep.py --seeds 0,1,2 --grounders geometric --jobs 2
    python benchmarks/handover_sweep.py --grounders geometric --grasps cgn

    python benchmarks/handover_sweep.py --person moves_hand
    python benchmarks/handover_sweep.py --seeds 0,1,2 --grounders auto --grip load

Prints one line per episode (with the peak tool speed within 0.5 m of the person, the speed,
separation and contact violations the monitor saw, and how far the object slipped in the
fingers from the lift until a person held it) and a table of successes per category and
grounder, with the slips of 1 cm or more and the objects lost in the carry.

``--grip``: ``position`` (the default platform: a force-limited position motor), ``load`` (the
force from the object's estimated load, `grip.enabled`, pressed with `sim.finger_control`
``force``) or ``force:N`` (pads pressed with N newtons, whatever the load).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor

SLIP = 0.01  # m: a slip this large or larger is counted (the stability criterion's)


def _grip(spec: str) -> tuple[dict[str, object], bool]:
    """SimConfig fields and grip.enabled for a ``--grip`` value."""
    if spec == "position":
        return {}, False
    if spec == "load":
        return {"finger_control": "force"}, True
    if spec.startswith("force:"):
        return {"finger_control": "force", "grip_force": float(spec.split(":", 1)[1])}, False
    raise SystemExit(f"--grip must be position, load or force:N, got {spec!r}")


def _episode(args: tuple[str, int, str, str, str, str]) -> tuple[
        str, int, str, str, str, float, tuple[float, float], int, int, float | None, bool]:
    from executive.config import GripConfig, PersonConfig, SessionConfig, SimConfig
    from executive.sim.session import run_simulated

    category, seed, grounder, grasps, person, grip = args
    sim_fields, from_load = _grip(grip)
    t0 = time.perf_counter()
    result = run_simulated(SessionConfig(
        object=category, seed=seed, grasps=grasps, grounder=grounder,  # type: ignore[arg-type]
        grip=GripConfig(enabled=from_load),
        sim=SimConfig(person=PersonConfig(behaviour=person),  # type: ignore[arg-type]
                      **sim_fields)))  # type: ignore[arg-type]
    s = result.safety
    violations = () if s is None else s.violations
    return (category, seed, grounder, result.outcome, result.reason, time.perf_counter() - t0,
            (0.0, 0.0) if s is None else (s.peak_tool_speed_near_person,
                                          s.peak_commanded_near_person),
            sum(v.kind != "pushed" for v in violations),
            sum(v.kind == "pushed" for v in violations),
            result.facts.carry_slip_m, bool(result.facts.carry_lost))


def main() -> None:
    from executive.sim.object_library import CATEGORIES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--categories", default=",".join(CATEGORIES))
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--grounders", default="oracle,geometric")
    parser.add_argument("--grasps", default="sampler", help="grasp back end: sampler | cgn")
    parser.add_argument("--person", default="cooperative", help="simulated person behaviour")
    parser.add_argument("--grip", default="position",
                        help="position | load | force:N (see the module docstring)")
    parser.add_argument("--jobs", type=int, default=2)
    a = parser.parse_args()
    _grip(a.grip)  # refuse a bad value before any session
    objects = a.categories.split(",")
    seeds = [int(s) for s in a.seeds.split(",")]
    grounders = a.grounders.split(",")
    runs = [(o, s, g, a.grasps, a.person, a.grip)
            for o in objects for s in seeds for g in grounders]
    wins: dict[tuple[str, str], int] = defaultdict(int)
    peak, peak_cmd, violations, pushes, slips, lost = 0.0, 0.0, 0, 0, 0, 0
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        for (cat, seed, grounder, outcome, reason, wall, (v_near, v_cmd), n_viol, n_push,
             slip, was_lost) in pool.map(_episode, runs):
            wins[(cat, grounder)] += outcome == "success"
            peak, peak_cmd = max(peak, v_near), max(peak_cmd, v_cmd)
            violations, pushes = violations + n_viol, pushes + n_push
            slips += slip is not None and slip >= SLIP
            lost += was_lost
            slipped = "  -   " if slip is None else f"{slip * 100:5.1f}"
            print(f"{cat:12s} seed {seed:<3d} {grounder:10s} {outcome:10s} {wall:5.1f} s  "
                  f"v<0.5m {v_near:.3f} (cmd {v_cmd:.3f}) m/s  {n_viol} viol. {n_push} pushed  "
                  f"slip {slipped} cm{' lost' if was_lost else ''}  {reason[:50]}", flush=True)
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
          "speed violations of an arm pushed by the object or the person; "
          f"{slips} slipped {SLIP * 100:.0f} cm or more in the fingers, {lost} lost in the carry "
          f"(grip {a.grip})")


if __name__ == "__main__":
    main()
