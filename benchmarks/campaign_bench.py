"""The campaign runner's own cost per episode, on trivial episodes (no simulation).

Run from the repository root: ``python benchmarks/campaign_bench.py [--episodes 20] [--json F]``
(``--no-ray`` without Ray; ``--quick`` for a smoke run). Each configuration runs ``--episodes``
episodes that sleep, compute or do nothing for ``--work`` s, and reports the campaign's wall
time and the runner's overhead per episode: (wall x parallel - episodes x work) / episodes,
the worker-seconds each episode cost beyond its own work (process start, imports, pickling,
scheduling). Configurations:

* the local pool (a spawned process per episode) with 1 and 2 workers;
* Ray on this machine with 2 CPUs, in each isolation: "child" (the default: a reused Ray
  worker spawns a child per episode), "worker" (a fresh Ray worker per episode) and "shared"
  (the episode in the reused Ray worker: Ray's scheduling alone);
* ``ray.cluster_utils.Cluster`` with 4 nodes of 1 CPU on this machine, at 100 and 2,000
  do-nothing episodes (the nodes share this machine's cores, so this measures the driver's and
  the scheduler's cost per task, not a real cluster's throughput).

Ray's start (``ray.init``, the cluster's nodes) is timed apart from the episodes, and a few
untimed episodes start Ray's first workers before the timed ones.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from executive.runner import LocalBackend, run_episodes  # noqa: E402 - needs the path above
from executive.runner.core import Backend  # noqa: E402


@dataclass(frozen=True)
class Trivial:
    """A trivial episode: ``work`` is "sleep", "compute" (a busy loop) or "none"."""

    seed: int
    work: str
    seconds: float


def trivial(spec: Trivial) -> int:
    """Sleep, or spin the CPU, for ``spec.seconds``; returns the seed squared."""
    if spec.work == "sleep":
        time.sleep(spec.seconds)
    elif spec.work == "compute":
        end = time.process_time() + spec.seconds
        x = 0
        while time.process_time() < end:
            x += 1
    return spec.seed * spec.seed


def measure(name: str, backend: Backend, episodes: int, work: str, seconds: float,
            parallel: int) -> dict[str, Any]:
    """Run the episodes on ``backend``; the campaign's wall time and overhead per episode."""
    # by its module's name, so a Ray worker's child imports it (not this script's __main__)
    from benchmarks.campaign_bench import Trivial as Spec
    from benchmarks.campaign_bench import trivial as episode

    specs = [Spec(i, work, seconds if work != "none" else 0.0) for i in range(episodes)]
    t0 = time.perf_counter()
    rows = list(run_episodes(specs, episode, backend))
    wall = time.perf_counter() - t0
    failed = sum(1 for r in rows if not r.ok)
    if failed or sorted(r.value for r in rows) != sorted(s.seed ** 2 for s in specs):
        raise RuntimeError(f"{name}: {failed} of {episodes} episodes failed")
    work_s = 0.0 if work == "none" else seconds
    overhead = (wall * parallel - episodes * work_s) / episodes
    row = {"configuration": name, "episodes": episodes, "work": work, "work_s": work_s,
           "parallel": parallel, "wall_s": round(wall, 3),
           "wall_per_episode_ms": round(1000.0 * wall / episodes, 1),
           "overhead_per_episode_ms": round(1000.0 * overhead, 1)}
    print(f"{name:48s} {episodes:5d} {work:7s} {wall:8.2f} s  "
          f"{row['wall_per_episode_ms']:8.1f} ms/episode  overhead "
          f"{row['overhead_per_episode_ms']:8.1f} ms", flush=True)
    return row


def warm(backend: Backend, episodes: int) -> None:
    """Run a few do-nothing episodes, untimed: Ray starts its first workers on demand."""
    from benchmarks.campaign_bench import Trivial as Spec
    from benchmarks.campaign_bench import trivial as episode

    list(run_episodes([Spec(i, "none", 0.0) for i in range(episodes)], episode, backend))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20, help="episodes per configuration")
    parser.add_argument("--work", type=float, default=0.2, help="s of work per episode")
    parser.add_argument("--no-ray", action="store_true", help="the local pool only")
    parser.add_argument("--no-cluster", action="store_true", help="no 4-node cluster")
    parser.add_argument("--quick", action="store_true", help="a smoke run: few episodes")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    n = 4 if args.quick else args.episodes
    big = (20, 100) if args.quick else (100, 2000)
    rows: list[dict[str, Any]] = []
    starts: dict[str, float] = {}
    load_before = os.getloadavg()
    for work in ("none", "sleep", "compute"):
        for workers in (1, 2):
            rows.append(measure(f"local pool, {workers} worker(s)", LocalBackend(workers), n,
                                work, args.work, workers))
    if not args.no_ray:
        import ray

        from executive.runner.ray_backend import RayBackend

        t0 = time.perf_counter()
        # Workers find benchmarks.campaign_bench on the driver's working directory. No
        # runtime_env: even one of env_vars only starts every worker through Ray's
        # setup_worker, a second interpreter per worker
        os.chdir(ROOT)
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        starts["ray.init, 2 CPUs"] = round(time.perf_counter() - t0, 2)
        try:
            warm(RayBackend(isolation="shared"), 4)
            for work in ("none", "sleep", "compute"):
                rows.append(measure("Ray local, 2 CPUs, child per episode (default)",
                                    RayBackend(), n, work, args.work, 2))
            for work in ("none", "sleep"):
                rows.append(measure("Ray local, 2 CPUs, fresh Ray worker per episode",
                                    RayBackend(isolation="worker"), n, work, args.work, 2))
            for work in ("none", "sleep"):
                rows.append(measure("Ray local, 2 CPUs, shared workers",
                                    RayBackend(isolation="shared"), n, work, args.work, 2))
        finally:
            ray.shutdown()
        if not args.no_cluster:
            from ray.cluster_utils import Cluster

            t0 = time.perf_counter()
            node: dict[str, Any] = {"num_cpus": 1, "object_store_memory": 80 * 2**20}
            cluster = Cluster(initialize_head=True,
                              head_node_args={**node, "include_dashboard": False})
            for _ in range(3):
                cluster.add_node(**node)
            ray.init(address=cluster.address, log_to_driver=False)
            cluster.wait_for_nodes()
            starts["Cluster, 4 nodes of 1 CPU"] = round(time.perf_counter() - t0, 2)
            try:
                warm(RayBackend(isolation="shared"), 8)
                for count in big:
                    rows.append(measure("Cluster 4 nodes, shared workers",
                                        RayBackend(isolation="shared"), count, "none", 0.0, 4))
                rows.append(measure("Cluster 4 nodes, child per episode (default)",
                                    RayBackend(), big[0], "none", 0.0, 4))
            finally:
                ray.shutdown()
                cluster.shutdown()
    load = os.getloadavg()
    for what, seconds in starts.items():
        print(f"start: {what}: {seconds:.2f} s")
    print(f"{os.cpu_count()} cores; load average before {load_before[0]:.2f}, after "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps({"cores": os.cpu_count(), "load_average": load,
                                         "load_average_before": load_before, "starts": starts,
                                         "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
