"""Grasp back ends side by side on the simulated object library: Contact-GraspNet
(``perception.contact_graspnet``) and the antipodal sampler (``perception.grasp_sampling``).

    python benchmarks/grasp_backends.py                    # all categories, instance 0, seed 0
    python benchmarks/grasp_backends.py --seeds 0,1,2 --categories mug,bottle
    python benchmarks/grasp_backends.py --radius-order nearest --support-share 0

Per category and seed: wall time per call, grasps returned, and two shares of the grasp points
(the origin between the finger tips): within 5 mm of an observed point ("surf"), and within 5 mm
of one or inside the volume under the observed surface ("obj"; a grasp around a body has its
point inside it). Contact-GraspNet is run once before timing (its first call is slower); without
``cgn_pytorch`` only the sampler is measured.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

TOL = 0.005  # m


def shares(cloud: np.ndarray, points: np.ndarray, support: float) -> tuple[float, float]:
    """(within TOL of the cloud, within TOL or under the observed surface) shares of points."""
    if points.shape[0] == 0:
        return float("nan"), float("nan")
    near = cKDTree(cloud).query(points)[0] <= TOL
    cols = cKDTree(cloud[:, :2]).query_ball_point(points[:, :2], TOL)
    under = np.array([bool(c) and cloud[c, 2].max() >= p[2] >= support - TOL
                      for c, p in zip(cols, points, strict=True)])
    return float(near.mean()), float((near | under).mean())


def main() -> None:
    from executive.sim.object_library import CATEGORIES
    from executive.sim.snapshot import observe_scene
    from perception.contact_graspnet import (
        ContactGraspNet,
        ContactGraspNetOptions,
        GraspBackendUnavailableError,
    )
    from perception.exceptions import NoGraspError
    from perception.grasp_sampling import SamplerOptions, sample_grasps

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--categories", default=",".join(CATEGORIES))
    parser.add_argument("--seeds", default="0", help="comma-separated scene and back-end seeds")
    parser.add_argument("--radius-order", default="index", choices=["index", "nearest"],
                        help="ContactGraspNetOptions.radius_order")
    parser.add_argument("--support-share", type=float, default=0.8,
                        help="ContactGraspNetOptions.support_share (0: the object alone)")
    a = parser.parse_args()
    objects = a.categories.split(",")
    seeds = [int(s) for s in a.seeds.split(",")]

    try:
        net: ContactGraspNet | None = ContactGraspNet.load()
    except GraspBackendUnavailableError as exc:
        print(f"Contact-GraspNet skipped: {exc}")
        net = None

    header = (f"{'object':12s} {'seed':>4s} | {'cgn s':>6s} {'n':>4s} {'surf':>5s} {'obj':>5s} | "
              f"{'smp s':>6s} {'n':>4s} {'surf':>5s} {'obj':>5s}")
    print(header)
    print("-" * len(header))
    rows = []
    warm = False
    for name in objects:
        for seed in seeds:
            obs = observe_scene(name, 0, seed)
            cloud, T_wc, support = obs.cloud_world, obs.frame.T_world_camera, obs.support_height
            cgn = (float("nan"), 0, float("nan"), float("nan"))
            if net is not None:
                backend = ContactGraspNet.load(ContactGraspNetOptions(  # the model is cached
                    seed=seed, radius_order=a.radius_order, support_share=a.support_share))
                if not warm:
                    t0 = time.perf_counter()
                    backend.predict(cloud, T_wc, support)
                    print(f"(Contact-GraspNet first call: {time.perf_counter() - t0:.2f} s)")
                    warm = True
                t0 = time.perf_counter()
                grasps = backend.predict(cloud, T_wc, support)
                dt = time.perf_counter() - t0
                pts = np.array([g.T_world_grasp[:3, 3] for g in grasps]).reshape(-1, 3)
                cgn = (dt, len(grasps), *shares(cloud, pts, support))
            t0 = time.perf_counter()
            try:
                sampled = sample_grasps(cloud, T_wc[:3, 3], support, SamplerOptions(seed=seed))
            except NoGraspError:
                sampled = []
            dt = time.perf_counter() - t0
            pts = np.array([g.T_world_grasp[:3, 3] for g in sampled]).reshape(-1, 3)
            smp = (dt, len(sampled), *shares(cloud, pts, support))
            rows.append((*cgn, *smp))
            print(f"{name:12s} {seed:4d} | {cgn[0]:6.2f} {cgn[1]:4d} {cgn[2]:5.2f} {cgn[3]:5.2f} | "
                  f"{smp[0]:6.2f} {smp[1]:4d} {smp[2]:5.2f} {smp[3]:5.2f}", flush=True)
    r = np.array(rows, dtype=float)
    print("-" * len(header))
    with np.errstate(invalid="ignore"):
        m = np.nanmean(r, axis=0)
    print(f"{'mean':12s} {'':4s} | {m[0]:6.2f} {m[1]:4.0f} {m[2]:5.2f} {m[3]:5.2f} | "
          f"{m[4]:6.2f} {m[5]:4.0f} {m[6]:5.2f} {m[7]:5.2f}")
    print(f"runs with no grasp: Contact-GraspNet {int((r[:, 1] == 0).sum()) if net else '-'}, "
          f"sampler {int((r[:, 5] == 0).sum())} of {len(rows)}")


if __name__ == "__main__":
    main()
