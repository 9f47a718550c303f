"""How well the object's load is estimated from its cloud: the estimated mass and centre of mass
against the simulation's truth, per category.

Run from the repository root:
``python benchmarks/load_estimate.py [--seeds 3] [--generated 1000:40] [--json F]``.

Each episode perceives the object as the tree does (the observation pose, one frame, the
detector's mask, the world-frame cloud) and compares `perception.grasp_load.estimate_load`
with the object's links in pybullet: the mass ratio (estimated over true) and the centre of
mass error. Tune `GripConfig.density` on the library and generated seeds below 1000; report on
seeds from 1000.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from executive.config import SessionConfig  # noqa: E402
from executive.sim.session import simulated_session  # noqa: E402
from perception.grasp_load import estimate_load  # noqa: E402


def true_load(platform: Any) -> tuple[float, np.ndarray]:
    """The object's mass, kg, and centre of mass, world frame, m, from pybullet."""
    from executive.sim.bullet import pybullet as p

    body, c = platform.object.body_id, platform.client
    masses, points = [], []
    for link in (-1, *range(p.getNumJoints(body, physicsClientId=c))):
        masses.append(p.getDynamicsInfo(body, link, physicsClientId=c)[0])
        if link == -1:
            points.append(p.getBasePositionAndOrientation(body, physicsClientId=c)[0])
        else:
            points.append(p.getLinkState(body, link, physicsClientId=c)[0])
    m = np.asarray(masses)
    return float(m.sum()), (m[:, None] * np.asarray(points)).sum(0) / m.sum()


def measure(config: SessionConfig, label: str) -> dict[str, Any]:
    """Perceive once and compare the estimate with the truth; a failure is a row with why."""
    row: dict[str, Any] = {"object": label, "instance": config.instance, "seed": config.seed}
    try:
        session = simulated_session(config)
        try:
            for _ in range(600):
                if session.value("observation") is not None or not session.tick_once():
                    break
            obs = session.value("observation")
            if obs is None:
                raise RuntimeError(f"no observation: {session.value('failure')}")
            mass, com = true_load(session.platform)
            load = estimate_load(obs, config.grip.load_options())
        finally:
            session.close()
            session.platform.close()
    except Exception as exc:  # a benchmark never dies: the row says why
        row["error"] = f"{type(exc).__name__}: {exc}"
        return row
    row.update(true_mass=round(mass, 4), estimated_mass=round(load.mass, 4),
               volume=load.volume, ratio=round(load.mass / mass, 3),
               com_error=round(float(np.linalg.norm(load.com_world - com)), 4))
    return row


def main() -> int:
    from executive.sim.object_library import CATEGORIES

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per library instance")
    parser.add_argument("--generated", default="", help="FIRST:N generated objects, or empty")
    parser.add_argument("--no-library", action="store_true")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows: list[dict[str, Any]] = []
    if not args.no_library:
        for category in CATEGORIES:
            for instance in (0, 1):
                for seed in range(args.seeds):
                    rows.append(measure(SessionConfig(object=category, instance=instance,
                                                      seed=seed), category))
    if args.generated:
        from executive.sim.generator import generate_set

        first, n = (int(x) for x in args.generated.split(":"))
        with tempfile.TemporaryDirectory() as tmp:
            made = generate_set(Path(tmp) / "set", n, first)
            for obj in made:
                config = SessionConfig(object=obj.name, seed=obj.seed)
                config = config.model_copy(update={"sim": config.sim.model_copy(
                    update={"objects_dir": Path(tmp) / "set"})})
                rows.append(measure(config, f"{obj.family} (generated)"))
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(row["object"], []).append(row)
    print(f"{'object':28s} {'n':>3s} {'true kg':>8s} {'ratio min':>9s} {'median':>7s} "
          f"{'max':>6s} {'COM err mm':>10s} errors")
    ratios = []
    for name, group in groups.items():
        ok = [r for r in group if "error" not in r]
        rs = [r["ratio"] for r in ok]
        ratios += rs
        errs = [1000 * r["com_error"] for r in ok]
        if not ok:
            print(f"{name:28s} {len(group):3d}  all failed: {group[0]['error'][:60]}")
            continue
        print(f"{name:28s} {len(group):3d} {statistics.median(r['true_mass'] for r in ok):8.3f} "
              f"{min(rs):9.2f} {statistics.median(rs):7.2f} {max(rs):6.2f} "
              f"{statistics.median(errs):10.1f} {len(group) - len(ok)}")
    if ratios:
        q = np.quantile(ratios, [0.1, 0.5, 0.9])
        print(f"mass ratio over {len(ratios)} episodes: 10 % {q[0]:.2f}, median {q[1]:.2f}, "
              f"90 % {q[2]:.2f}; below 1 (underestimated) in "
              f"{sum(r < 1 for r in ratios)}")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
