"""Timings of the perception math on this machine (medians over repeats); prints a table.

Run: python benchmarks/perception_bench.py
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from perception.ergonomics import evaluate_postures
from perception.grasp_sampling import sample_grasps
from perception.grasp_selection import pairwise_scores
from perception.types import HumanKeypoints


def median_time(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    rng = np.random.default_rng(0)

    def poses(n: int) -> np.ndarray:
        T = np.tile(np.eye(4), (n, 1, 1))
        T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
        T[:, :3, 3] = rng.uniform(-0.1, 0.1, (n, 3))
        return T

    T_r, T_h = poses(2000), poses(2000)
    kp = HumanKeypoints(np.array([0.98, 0.18, 0.6]), np.array([0.98, 0.18, 0.3]),
                        np.array([0.98, 0.18, 0.04]), 0.0)
    # top and front faces of a 10 x 3 x 3 cm box seen from above-front, 20k points
    n = 20_000
    top = np.c_[rng.uniform(-0.05, 0.05, n // 2), rng.uniform(-0.015, 0.015, n // 2),
                np.full(n // 2, 0.03)]
    front = np.c_[rng.uniform(-0.05, 0.05, n // 2), np.full(n // 2, -0.015),
                  rng.uniform(0.0, 0.03, n // 2)]
    cloud = np.vstack([top, front]) + [0.5, 0.0, 0.0]
    rows = [
        ("grasp score, 2000 x 2000 pairs", median_time(lambda: pairwise_scores(T_r, T_h), 5)),
        ("ergonomic grid, 35k postures", median_time(lambda: evaluate_postures(kp, np.zeros(3)),
                                                     20)),
        ("grasp sampling, 20k points", median_time(
            lambda: sample_grasps(cloud, np.array([0.3, -0.3, 0.5]), 0.0), 3)),
    ]
    print(f"{'figure':40s} {'median [ms]':>12s}")
    for name, t in rows:
        print(f"{name:40s} {t * 1000:12.2f}")


if __name__ == "__main__":
    main()
