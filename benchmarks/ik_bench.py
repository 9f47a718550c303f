"""IK benchmark: reachable targets from FK of random in-limit configurations.

Run from the repository root: ``python benchmarks/ik_bench.py [n_targets]``.
Prints the success rate at 1e-3 m / 1e-2 rad and the median / 95th-percentile solve time.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from motion.ik import solve_ik  # noqa: E402
from motion.robot import RobotModel  # noqa: E402


def main(n: int = 500, seed: int = 1) -> None:
    model = RobotModel()
    rng = np.random.default_rng(seed)
    targets = [model.fk(model.random_configuration(rng)) for _ in range(n)]
    times, ok, restarts, iters = [], 0, [], []
    for T in targets:
        t0 = time.perf_counter()
        r = solve_ik(model, T)
        times.append(time.perf_counter() - t0)
        ok += r.success and r.position_error <= 1e-3 and r.rotation_error <= 1e-2
        restarts.append(r.restarts_used)
        iters.append(r.iterations)
    t = np.array(times) * 1e3
    print(f"targets: {n}")
    print(f"success (1e-3 m / 1e-2 rad): {ok}/{n} = {100.0 * ok / n:.1f} %")
    print(f"time per solve: median {np.median(t):.3f} ms, p95 {np.percentile(t, 95):.3f} ms, "
          f"max {t.max():.1f} ms")
    print(f"iterations: median {np.median(iters):.0f}; solves needing restarts: "
          f"{int(np.count_nonzero(restarts))}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 500)
