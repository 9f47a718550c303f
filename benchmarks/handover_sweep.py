"""End-to-end simulated handovers over the object library: outcome per category and grounder.

    python benchmarks/handover_sweep.py                       # all categories, seed 0, both
    python benchmarks/handover_sweep.py --seeds 0,1,2 --grounders geometric --jobs 2
    python benchmarks/handover_sweep.py --grounders geometric --grasps cgn

    python benchmarks/handover_sweep.py --person moves_hand
    python benchmarks/handover_sweep.py --seeds 0,1,2 --grounders auto --grip load
    python benchmarks/handover_sweep.py --seeds 0,1,2 --grounders auto --tree holdable_first

Prints one line per episode (with the peak tool speed within 0.5 m of the person, the speed,
separation and contact violations the monitor saw, how far the object slipped in the fingers
from the lift until a person held it, and how often the tree fetched the object again after a
drop or tried another handover pose after a carry it could not plan) and a table of successes
per category and grounder, with the success rate's Wilson 95 % interval, the slips of 1 cm or
more and the objects lost in the carry.

``--grip``: ``position`` (the default platform: a force-limited position motor), ``load`` (the
force from the object's estimated load, `grip.enabled`, pressed with `sim.finger_control`
``force``) or ``force:N`` (pads pressed with N newtons, whatever the load).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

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


@dataclass(frozen=True)
class SweepRow:
    """One session of the sweep: its request, its end and what the monitor and the simulation's
    ground truth saw (speeds m/s, slip m, wall time s)."""

    category: str
    seed: int
    grounder: str
    outcome: str
    reason: str
    wall_s: float
    peak_near: float  # measured tool speed within 0.5 m of the person
    peak_commanded: float
    violations: int  # speed commanded, separation, contact
    pushed: int  # speed violations of an arm pushed by the object or the person
    slip_m: float | None
    lost: bool  # the fingers lost the object between a lift and a person holding it
    fetched_again: int  # fetches after a drop in the carry
    other_poses: int  # handover poses refused because no carry reached them


def _episode(args: tuple[str, int, str, str, str, str, tuple[str, ...], float | None]
             ) -> SweepRow:
    from executive.config import GripConfig, PersonConfig, SessionConfig, SimConfig, tree_config_of
    from executive.sim.session import run_simulated

    category, seed, grounder, grasps, person, grip, switches, min_quality = args
    sim_fields, from_load = _grip(grip)
    t0 = time.perf_counter()
    result = run_simulated(SessionConfig(
        object=category, seed=seed, grasps=grasps, grounder=grounder,  # type: ignore[arg-type]
        grip=GripConfig(enabled=from_load),
        tree=tree_config_of(switches, min_quality),
        sim=SimConfig(person=PersonConfig(behaviour=person),  # type: ignore[arg-type]
                      **sim_fields)))  # type: ignore[arg-type]
    s = result.safety
    violations = () if s is None else s.violations
    return SweepRow(
        category, seed, grounder, result.outcome, result.reason, time.perf_counter() - t0,
        0.0 if s is None else s.peak_tool_speed_near_person,
        0.0 if s is None else s.peak_commanded_near_person,
        sum(v.kind != "pushed" for v in violations), sum(v.kind == "pushed" for v in violations),
        result.facts.carry_slip_m, bool(result.facts.carry_lost), len(result.carry_drops),
        len(result.refused_targets))


def main() -> None:
    from executive.bench.cli import wilson
    from executive.config import tree_switch_names, unknown_switches
    from executive.sim.object_library import CATEGORIES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--categories", default=",".join(CATEGORIES))
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--grounders", default="oracle,geometric")
    parser.add_argument("--grasps", default="sampler", help="grasp back end: sampler | cgn")
    parser.add_argument("--person", default="cooperative", help="simulated person behaviour")
    parser.add_argument("--grip", default="position",
                        help="position | load | force:N (see the module docstring)")
    parser.add_argument("--tree", default="",
                        help="comma-separated tree switches to turn on, no-<switch> to turn "
                             "off (default: the configuration's own)")
    parser.add_argument("--min-quality", type=float, default=None,
                        help="tree.min_grasp_quality, the sampler quality floor of the "
                             "ranking (default: the configuration's own)")
    parser.add_argument("--jobs", type=int, default=2)
    a = parser.parse_args()
    _grip(a.grip)  # refuse a bad value before any session
    switches = tuple(t.strip() for t in a.tree.split(",") if t.strip())
    unknown = unknown_switches(switches)
    if unknown:
        parser.error(f"unknown tree switches {unknown}; known: {tree_switch_names()}")
    objects = a.categories.split(",")
    seeds = [int(s) for s in a.seeds.split(",")]
    grounders = a.grounders.split(",")
    runs = [(o, s, g, a.grasps, a.person, a.grip, switches, a.min_quality)
            for o in objects for s in seeds for g in grounders]
    wins: dict[tuple[str, str], int] = defaultdict(int)
    rows: list[SweepRow] = []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        for r in pool.map(_episode, runs):
            rows.append(r)
            wins[(r.category, r.grounder)] += r.outcome == "success"
            slipped = "  -   " if r.slip_m is None else f"{r.slip_m * 100:5.1f}"
            again = (f" fetched again {r.fetched_again}" if r.fetched_again else "") + (
                f" other pose {r.other_poses}" if r.other_poses else "")
            print(f"{r.category:12s} seed {r.seed:<3d} {r.grounder:10s} {r.outcome:10s} "
                  f"{r.wall_s:5.1f} s  v<0.5m {r.peak_near:.3f} (cmd {r.peak_commanded:.3f}) "
                  f"m/s  {r.violations} viol. {r.pushed} pushed  slip {slipped} cm"
                  f"{' lost' if r.lost else ''}{again}  {r.reason[:50]}", flush=True)
    peak = max((r.peak_near for r in rows), default=0.0)
    peak_cmd = max((r.peak_commanded for r in rows), default=0.0)
    violations = sum(r.violations for r in rows)
    pushes = sum(r.pushed for r in rows)
    slips = sum(r.slip_m is not None and r.slip_m >= SLIP for r in rows)
    lost = sum(r.lost for r in rows)
    print(f"\n{'category':12s} " + " ".join(f"{g:>10s}" for g in grounders))
    for cat in objects:
        print(f"{cat:12s} " + " ".join(f"{wins[(cat, g)]:>7d}/{len(seeds):<2d}"
                                       for g in grounders))
    totals = " ".join(f"{sum(wins[(c, g)] for c in objects):>6d}/{len(objects) * len(seeds):<3d}"
                      for g in grounders)
    print(f"{'all':12s} {totals}")
    for g in grounders:
        k = sum(wins[(c, g)] for c in objects)
        n = len(objects) * len(seeds)
        lo, hi = wilson(k, n) or (0.0, 1.0)
        print(f"{g}: {k}/{n} = {k / n:.1%} (Wilson 95 % {lo:.1%}-{hi:.1%})")
    print(f"{len(runs)} episodes in {time.perf_counter() - t0:.0f} s wall ({a.jobs} processes); "
          f"peak tool speed within 0.5 m of the person {peak:.3f} m/s measured, "
          f"{peak_cmd:.3f} m/s commanded; "
          f"{violations} monitor violations (speed commanded, separation, contact), {pushes} "
          "speed violations of an arm pushed by the object or the person; "
          f"{slips} slipped {SLIP * 100:.0f} cm or more in the fingers, {lost} lost in the carry "
          f"(grip {a.grip}); {sum(r.fetched_again > 0 for r in rows)} fetched again after a "
          f"drop, {sum(r.other_poses > 0 for r in rows)} served another handover pose")


if __name__ == "__main__":
    main()
