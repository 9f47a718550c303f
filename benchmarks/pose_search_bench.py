"""How long the handover-pose search takes on each session's own inputs, found or not.

    python benchmarks/pose_search_bench.py --seeds 0,1,2 [--categories mug,kettle] [--repeats 3]
        [--json out.json]

Each session (the offline default grounder) runs until Compute handover pose first starts
and its own search has ended; the search (`perception.handover_pose.compute_handover_target`
with the leaf's IK and collision check, `ComputeHandoverPose.job`) is then timed ``--repeats``
times on those inputs, one process, one search at a time. A search that finds no pose is
timed to its refusal: the bound that matters is the worst case, where every IK query fails.
Prints one line per session, the median and maximum per category, and how many searches took
over 1 s (the bound the project sets itself). Wall times move with the machine's load: the
load average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from executive.config import SessionConfig  # noqa: E402
from executive.sim.session import simulated_session  # noqa: E402
from perception.exceptions import NoFeasibleHandoverError  # noqa: E402

BOUND_S = 1.0


@dataclass(frozen=True)
class SearchTiming:
    """One session's first pose search: its wall times (s), whether it found a pose, how many
    distinct tool poses it asked IK for, or why there was no search to time."""

    category: str
    seed: int
    times_s: tuple[float, ...] = ()
    found: bool | None = None
    ik_queries: float | None = None
    error: str = ""


def time_search(category: str, seed: int, repeats: int) -> SearchTiming:
    """The first pose search of the session, timed; a row with its reason when the session
    never reached it or the search raised something else."""
    from behaviours.compute_handover_pose import ComputeHandoverPose

    try:
        session = simulated_session(SessionConfig(object=category, seed=seed))
    except Exception as exc:  # noqa: BLE001 - a benchmark row, never a crash
        return SearchTiming(category, seed, error=f"{type(exc).__name__}: {exc}")
    times: list[float] = []
    found: bool | None = None
    queries: float | None = None
    try:
        leaf = next(n for n in session.root.iterate() if isinstance(n, ComputeHandoverPose))
        for _ in range(20_000):
            if leaf.status.value == "RUNNING" or not session.tick_once():
                break
        if leaf.status.value != "RUNNING":
            return SearchTiming(category, seed, error="the session did not reach the pose "
                                                      "search")
        work = leaf.job()  # its inputs, taken now
        # let the session's own search end first: timed beside it, each would slow the other
        for _ in range(20_000):
            if leaf.status.value != "RUNNING" or not session.tick_once():
                break
        for _ in range(repeats):
            t0 = time.perf_counter()
            try:
                target = work()
                found, queries = True, float(target.details.get("ik_queries", float("nan")))
            except NoFeasibleHandoverError:
                found = False
            times.append(time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001
        return SearchTiming(category, seed, tuple(times), found, queries,
                            f"{type(exc).__name__}: {exc}")
    finally:
        session.platform.close()
    return SearchTiming(category, seed, tuple(times), found, queries)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--categories", default="")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    from executive.sim.object_library import CATEGORIES

    cats = [c for c in a.categories.split(",") if c] or list(CATEGORIES)
    seeds = [int(s) for s in a.seeds.split(",") if s]
    rows = []
    for cat in cats:
        for seed in seeds:
            row = time_search(cat, seed, max(1, a.repeats))
            rows.append(row)
            ts = row.times_s
            print(f"{cat:12s} seed {seed:<3d} "
                  + (f"{'found' if row.found else 'none ':5s} median {statistics.median(ts):.3f}"
                     f" s  max {max(ts):.3f} s" if ts else f"-     {row.error[:80]}"),
                  flush=True)
    timed = [r for r in rows if r.times_s]
    print(f"\n{'category':12s} {'n':>3s} {'median s':>9s} {'max s':>7s} {'none':>5s}")
    for cat in cats:
        of_cat = [t for r in timed if r.category == cat for t in r.times_s]
        if of_cat:
            none = sum(1 for r in timed if r.category == cat and r.found is False)
            print(f"{cat:12s} {len(of_cat):3d} {statistics.median(of_cat):9.3f} "
                  f"{max(of_cat):7.3f} {none:5d}")
    every = [max(r.times_s) for r in timed]
    over = sum(1 for t in every if t > BOUND_S)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    if every:
        print(f"all: {len(every)} searches, median {statistics.median(every):.3f} s, max "
              f"{max(every):.3f} s, {over} over {BOUND_S:.0f} s; "
              f"{len(rows) - len(timed)} sessions without a search; load average {load:.1f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": [asdict(r) for r in rows], "bound_s": BOUND_S,
                                            "load_average": load}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
