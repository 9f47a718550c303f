"""Timings of the handover grasp score (medians over repeats), against dense baselines.

For R robot grasps against H human grasps it prints the median wall time of

* ``previous``: the full R x H matrices in float64, distances by ``cdist`` and angles as
  2 atan2(|z_i - z_j|, |z_i + z_j|) (two more ``cdist`` calls), as the score was computed before;
* ``dense``: the full matrices, ``cdist`` and arccos of the clipped dot products;
* ``score_grasps`` in float64, float32 and ``"auto"`` (``perception.grasp_selection``),

each as a ratio to ``previous`` measured in the same run, and the largest difference between the
float32 and the float64 scores. A second table times ``rank_grasps`` in each mode on a scene of
tree size. Timings depend on the load of the machine: the load average is printed.

Run: python benchmarks/selection_bench.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from functools import partial

import numpy as np
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from perception.grasp_selection import rank_grasps, score_grasps
from perception.types import Grasp

SIZES = ((300, 300), (1000, 1000), (2000, 2000), (4000, 2000))


def median_time(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn`` over ``repeats`` calls after one warm-up call, s."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """n grasp poses: uniform rotations, points uniform in a 20 cm cube."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.1, 0.1, (n, 3))
    return T


def _standardised(values: np.ndarray) -> np.ndarray:
    sigma = values.std()
    return (values.mean(axis=1) - values.mean()) / sigma if sigma > 1e-9 else 0.0 * values[:, 0]


def previous_scores(T_r: np.ndarray, T_h: np.ndarray, alpha: float = 0.5) -> np.ndarray:  # noqa: N803
    """The dense float64 score with atan2 angles (the computation this module replaced)."""
    z_r, z_h = T_r[:, :3, 2], T_h[:, :3, 2]
    dist = cdist(T_r[:, :3, 3], T_h[:, :3, 3])
    angle = 2.0 * np.arctan2(cdist(z_r, z_h), cdist(z_r, -z_h))
    return alpha * _standardised(dist) + (1.0 - alpha) * _standardised(angle)


def dense_scores(T_r: np.ndarray, T_h: np.ndarray, alpha: float = 0.5) -> np.ndarray:  # noqa: N803
    """The dense float64 score: full matrices, arccos of the clipped dot products."""
    dist = cdist(T_r[:, :3, 3], T_h[:, :3, 3])
    angle = np.arccos(np.clip(T_r[:, :3, 2] @ T_h[:, :3, 2].T, -1.0, 1.0))
    return alpha * _standardised(dist) + (1.0 - alpha) * _standardised(angle)


def size_row(T_r: np.ndarray, T_h: np.ndarray, repeats: int) -> str:  # noqa: N803
    """One line of the score table: every figure for R x H = len(T_r) x len(T_h)."""
    slow = max(3, repeats // 4)
    base = median_time(partial(previous_scores, T_r, T_h), slow)
    times = (
        median_time(partial(dense_scores, T_r, T_h), slow),
        median_time(partial(score_grasps, T_r, T_h, precision="float64"), slow),
        median_time(partial(score_grasps, T_r, T_h, precision="float32"), repeats),
        median_time(partial(score_grasps, T_r, T_h), repeats),
    )
    diff = np.abs(score_grasps(T_r, T_h, precision="float32")
                  - score_grasps(T_r, T_h, precision="float64")).max()
    cells = " ".join(f"{1e3 * t:7.2f} ({base / t:4.0f}x)" for t in times)
    size = f"{len(T_r)} x {len(T_h)}"
    return f"{size:>11s} {1e3 * base:9.2f} {cells} {diff:14.1e}"


def score_table(repeats: int) -> None:
    rng = np.random.default_rng(0)
    print(f"score of R robot grasps against H human grasps: median of {repeats} runs [ms] "
          "(x = speed-up over previous)")
    print(f"{'R x H':>11s} {'previous':>9s} {'dense':>14s} {'float64':>14s} "
          f"{'float32':>14s} {'auto':>14s} {'max |f32-f64|':>14s}")
    for n_r, n_h in SIZES:
        print(size_row(random_poses(rng, n_r), random_poses(rng, n_h), repeats))


def mode_table(repeats: int) -> None:
    rng = np.random.default_rng(1)
    n = 300
    T = random_poses(rng, n)
    grasps = [Grasp(t, 0.04, 1.0) for t in T]
    pts = T[:, :3, 3]
    pc_human, pc_robot = pts[pts[:, 0] < -0.03], pts[pts[:, 0] > 0.03]
    print(f"\nrank_grasps on {n} candidates (tree size): median of {repeats} runs [ms]")
    for mode in ("A3", "A2", "A1", "B1"):
        t = median_time(partial(rank_grasps, grasps, pc_human, pc_robot, mode=mode), repeats)
        print(f"{mode:>4s} {1e3 * t:8.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21, help="timed runs per figure")
    args = parser.parse_args()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"{os.cpu_count()} CPUs, load average {load}\n")
    score_table(args.repeats)
    mode_table(args.repeats)


if __name__ == "__main__":
    main()
