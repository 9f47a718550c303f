"""Throughput of the real fault campaign through each back end, measured in one run.

Run from the repository root (needs the ``cluster`` extra for Ray):
``python benchmarks/fault_throughput.py [--seeds 1] [--categories mug] [--json F]``.

The campaign is every fault kind (the whole catalogue plus the no-fault ``none``) over
``--seeds`` seeds, each episode a whole simulated session, run three ways in turn on this
machine: the local pool with 1 worker, with 2, and Ray started here with 2 CPUs (its start
timed apart, a few untimed episodes first to start its workers). It prints per configuration
the campaign's wall time, its throughput in episodes per minute, the ratio to the 1-worker
pool and the runner's cost per episode (wall time x parallel episodes, less the sessions' own
wall times, per episode: process start, imports, results), and checks that every back end
gave every episode the same outcome and `SessionResult.digest`. Timing on a shared 2-core
machine is noisy: read the ratios, and the load average it prints.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from executive.faults.campaign import EpisodeSpec, campaign_rows  # noqa: E402
from executive.faults.catalogue import CATALOGUE  # noqa: E402
from executive.faults.episode import NO_FAULT, run_episode  # noqa: E402
from executive.runner import LocalBackend  # noqa: E402
from executive.runner.core import Backend  # noqa: E402


def measure(name: str, backend: Backend, episodes: list[EpisodeSpec],
            parallel: int) -> dict[str, Any]:
    """Run the campaign on ``backend``: wall time, throughput, runner cost, each outcome."""
    t0 = time.perf_counter()
    outcomes: dict[str, tuple[str, str]] = {}
    session_wall = 0.0
    for ended, result in campaign_rows(episodes, run_episode, backend):
        outcomes[f"{ended.spec.kind}/{ended.spec.seed}"] = (result.outcome, result.digest)
        session_wall += result.wall_time
    wall = time.perf_counter() - t0
    # worker-seconds each episode cost beyond its session: process start, imports, results
    cost = (wall * parallel - session_wall) / len(episodes)
    row: dict[str, Any] = {
        "configuration": name, "episodes": len(episodes), "wall_s": round(wall, 1),
        "episodes_per_min": round(60.0 * len(episodes) / wall, 2),
        "session_wall_s": round(session_wall, 1),
        "runner_cost_per_episode_s": round(cost, 3),
        "crashes": sum(1 for o, _ in outcomes.values() if o == "crash"),
        "outcomes": outcomes}
    print(f"{name:34s} {len(episodes):4d} episodes {wall:8.1f} s  "
          f"{row['episodes_per_min']:6.2f} /min  runner cost "
          f"{row['runner_cost_per_episode_s']} s  crashes {row['crashes']}", flush=True)
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=1, help="seeds per fault kind")
    parser.add_argument("--categories", default="mug", help="comma-separated, taken by seed")
    parser.add_argument("--no-ray", action="store_true", help="the local pool only")
    parser.add_argument("--timeout", type=float, default=600.0, help="s per episode")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    objects = [o for o in args.categories.split(",") if o]
    kinds = [NO_FAULT, *sorted(CATALOGUE)]
    episodes = [EpisodeSpec(kind, seed, object=objects[seed % len(objects)])
                for kind in kinds for seed in range(args.seeds)]
    load_before = os.getloadavg()
    rows = [measure("local pool, 1 worker", LocalBackend(1, args.timeout), episodes, 1),
            measure("local pool, 2 workers", LocalBackend(2, args.timeout), episodes, 2)]
    ray_start = None
    if not args.no_ray:
        import ray

        from executive.runner.ray_backend import RayBackend

        os.chdir(ROOT)
        t0 = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        ray_start = round(time.perf_counter() - t0, 2)
        try:
            list(campaign_rows(episodes[:2], run_episode, RayBackend()))  # start its workers
            rows.append(measure("Ray here, 2 CPUs (child per episode)",
                                RayBackend(episode_timeout=args.timeout), episodes, 2))
        finally:
            ray.shutdown()
    base = rows[0]["episodes_per_min"]
    print()
    for row in rows:
        row["throughput_vs_1_worker"] = round(row["episodes_per_min"] / base, 2)
        print(f"{row['configuration']:34s} {row['throughput_vs_1_worker']:5.2f}x the 1-worker "
              "throughput")
    if len(rows) > 2:
        print(f"Ray against the 2-worker pool: "
              f"{rows[2]['episodes_per_min'] / rows[1]['episodes_per_min']:.2f}x")
    differ = [key for key in rows[0]["outcomes"]
              if len({row["outcomes"].get(key) for row in rows}) > 1]
    print(f"episodes whose outcome or digest differs between back ends: {len(differ)} "
          f"{differ[:8]}")
    load = os.getloadavg()
    print(f"{os.cpu_count()} cores; load average before {load_before[0]:.2f}, after "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; ray.init {ray_start} s")
    if args.json is not None:
        args.json.write_text(json.dumps({"cores": os.cpu_count(), "load_average": load,
                                         "load_average_before": load_before,
                                         "ray_init_s": ray_start, "differ": differ,
                                         "rows": rows}, indent=1))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
