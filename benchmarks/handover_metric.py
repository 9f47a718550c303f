"""The paper's handover-grasp metric per grasp back end and selection mode, on the library.

    python benchmarks/handover_metric.py                           # sampler, all modes, seed 0
    python benchmarks/handover_metric.py --backends sampler,cgn --seeds 0,1,2

For every category (instance 0) and seed: one observation of the scene, regions from the
geometric grounder (what an offline run uses), candidates from each back end, the chosen grasp
of each selection mode, and the metric against the TRUE person's region (the simulation's part
labels), so a grounding mistake counts against the choice. Prints per-category success, the
totals, and each back end's time per call. When Contact-GraspNet proposes nothing, the
sampler's grasps stand in (as in a session) and the fallback is counted.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np


def main() -> None:
    from executive.sim.object_library import CATEGORIES
    from executive.sim.snapshot import observe_scene
    from perception.exceptions import PerceptionError
    from perception.geometric_grounding import GeometricGrounder
    from perception.grasp_proposals import propose_grasps
    from perception.grasp_selection import rank_grasps
    from perception.grounding import region_masks
    from perception.handover_metric import handover_grasp_success
    from perception.types import LABEL_HUMAN
    from perception.visual_prompt import draw_visual_prompt

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--categories", default=",".join(CATEGORIES))
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--backends", default="sampler")
    parser.add_argument("--modes", default="A1,A2,A3,B1")
    a = parser.parse_args()
    objects, backends, modes = a.categories.split(","), a.backends.split(","), a.modes.split(",")
    seeds = [int(s) for s in a.seeds.split(",")]

    wins: dict[tuple[str, str, str], int] = defaultdict(int)
    runs: dict[tuple[str, str], int] = defaultdict(int)
    times: dict[str, list[float]] = defaultdict(list)
    counts: dict[str, list[int]] = defaultdict(list)
    fallbacks: dict[str, int] = defaultdict(int)
    for cat in objects:
        for seed in seeds:
            obs = observe_scene(cat, 0, seed)
            labels = obs.frame.part_labels
            assert labels is not None
            rows, cols = obs.pixels[:, 0], obs.pixels[:, 1]
            true_human = obs.cloud_world[labels[rows, cols] == LABEL_HUMAN]
            prompt = draw_visual_prompt(obs.frame.rgb, obs.bbox, 5)
            regions = region_masks(prompt, obs, GeometricGrounder().ground(prompt, obs))
            for backend in backends:
                proposal = propose_grasps(obs, backend, seed)
                for name, seconds in proposal.wall_s.items():
                    times[name].append(seconds)
                counts[proposal.backend].append(len(proposal.grasps))
                if proposal.backend != backend:
                    fallbacks[backend] += 1
                runs[(cat, backend)] += 1
                line = []
                for mode in modes:
                    rng = np.random.default_rng(seed)
                    try:
                        ranking = rank_grasps(proposal.grasps, regions.pc_human, regions.pc_robot,
                                              mode=mode, rng=rng)
                        grasp = ranking.grasps[0]
                    except PerceptionError as exc:
                        line.append(f"{mode}: none ({type(exc).__name__})")
                        continue
                    result = handover_grasp_success(grasp, true_human,
                                                    rng=np.random.default_rng(seed))
                    wins[(cat, backend, mode)] += bool(result.success)
                    line.append(f"{mode}: {'ok' if result.success else '--'} p={result.p:.2f}")
                print(f"{cat:12s} seed {seed} {backend:8s} {len(proposal.grasps):4d} grasps  "
                      + "  ".join(line), flush=True)

    columns = [(b, m) for b in backends for m in modes]
    print("\nhandover-grasp success (true person's region)")
    print(f"{'category':12s} " + " ".join(f"{b[:3]}-{m:>3s}" for b, m in columns))
    for cat in objects:
        print(f"{cat:12s} " + " ".join(
            f"{wins[(cat, b, m)]:>3d}/{runs[(cat, b)]:<3d}" for b, m in columns))
    print(f"{'all':12s} " + " ".join(
        f"{sum(wins[(c, b, m)] for c in objects):>3d}/{sum(runs[(c, b)] for c in objects):<3d}"
        for b, m in columns))
    for backend, ts in times.items():
        n = int(np.median(counts[backend])) if counts[backend] else 0
        print(f"{backend}: {np.median(ts):.3f} s per call (median of {len(ts)}, "
              f"max {max(ts):.3f} s), median {n} grasps when it answered")
    for backend, n in fallbacks.items():
        print(f"{backend}: proposed nothing usable in {n} runs; the sampler's grasps were used")


if __name__ == "__main__":
    main()
