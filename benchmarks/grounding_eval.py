"""How well the geometric grounder finds the part a person holds, against the oracle; prints tables.

For every library category and instance and seeds 0..4 (the seed moves and turns the object),
the scene is built as a session builds it, one frame is taken from the observation pose, and
each grounder names cells of the 5 x 5 prompt. The part labels are read for scoring only:

* hit: share of runs whose human cells hold any pixel of the true human part (headline);
* h.prec: share of the object pixels in the human cells that are the true human part;
* r.pur: share of the object pixels in the robot cells that are not the human part;
* err: runs where the grounder (or ``region_masks``) raised. Precision and purity average over
  the runs without an error; a run with an error counts as a miss;
* rule's case: which branch of the geometric rule ``analyse_shape`` took (before the flat-top
  fallback to halves).

A held-out set of shapes that are not in the library (built here with the same Part machinery,
human parts labelled, spawned through the same platform) gives the generalisation figure.

* major: share of runs whose human cells are mostly (over half their object pixels) the
  true human part, a stricter hit: the selection keeps away from the whole grounded region.

``--objects DIR`` scores an external or generated object set (`handover objects generate`)
instead, one row per category or family.

Run: python benchmarks/grounding_eval.py [--seeds N] [--grid N] [--only library|held-out]
[--objects DIR]
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter, defaultdict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from unittest import mock

import numpy as np

from executive.config import SimConfig
from executive.sim import platform as sim_platform
from executive.sim.object_library import CATEGORIES, instances_of
from executive.sim.parts import ObjectModel, Part
from executive.sim.platform import PyBulletPlatform
from executive.sim.snapshot import capture_settled
from motion.robot import RobotModel
from perception.exceptions import GroundingError
from perception.geometric_grounding import GeometricGrounder, analyse_shape
from perception.grounding import Grounder, OracleGrounder, region_masks
from perception.pointcloud import observe_object
from perception.sim_detection import detect_by_segmentation
from perception.types import LABEL_HUMAN, ObjectObservation
from perception.visual_prompt import VisualPrompt, draw_visual_prompt

RGBA = tuple[float, float, float, float]
_STEEL: RGBA = (0.74, 0.75, 0.77, 1.0)
_DARK: RGBA = (0.20, 0.20, 0.22, 1.0)
_WOOD: RGBA = (0.63, 0.44, 0.26, 1.0)
_RED: RGBA = (0.78, 0.12, 0.10, 1.0)
_BLUE: RGBA = (0.15, 0.35, 0.75, 1.0)
_WHITE: RGBA = (0.94, 0.93, 0.89, 1.0)
_BRASS: RGBA = (0.78, 0.64, 0.30, 1.0)
_GREEN: RGBA = (0.20, 0.60, 0.30, 1.0)
_UP = (0.0, 0.0, 0.0)
_ALONG_X = (0.0, math.pi / 2.0, 0.0)  # a cylinder's axis along +x


# --------------------------------------------------------------------------------------------
# Held-out shapes (not in the library). Lengths in m, masses in kg; like the library, thin
# real parts are made thick enough (>= 7 mm) to be seen and grasped, and lying cylinders are
# held by a flat box so nothing rolls.
# --------------------------------------------------------------------------------------------


def _box(name: str, size: tuple[float, float, float], xyz: tuple[float, float, float],
         mass: float, human: bool, rgba: RGBA, yaw: float = 0.0) -> Part:
    return Part(name, "box", size, xyz, (0.0, 0.0, yaw), mass,
                "human" if human else "robot", rgba)


def _lying_box(name: str, size: tuple[float, float, float], x: float, y: float, mass: float,
               human: bool, rgba: RGBA, yaw: float = 0.0) -> Part:
    return _box(name, size, (x, y, size[2] / 2.0), mass, human, rgba, yaw)


def _cyl(name: str, r: float, length: float, xyz: tuple[float, float, float],
         rpy: tuple[float, float, float], mass: float, human: bool, rgba: RGBA) -> Part:
    return Part(name, "cylinder", (r, length), xyz, rpy, mass, "human" if human else "robot",
                rgba)


def _wall(prefix: str, r: float, n: int, t: float, h: float, z0: float, mass: float,
          rgba: RGBA, skip: tuple[float, ...] = ()) -> list[Part]:
    """A vertical ring of ``n`` boxes (a pot's wall), leaving out segments at angles ``skip``."""
    seg = 2.0 * r * math.sin(math.pi / n) * 1.04
    out = []
    for k in range(n):
        a = 2.0 * math.pi * (k + 0.5) / n
        if any(abs(math.remainder(a - s, 2.0 * math.pi)) < 1e-9 for s in skip):
            continue
        out.append(_box(f"{prefix}_{k:02d}", (t, seg, h),
                        ((r - t / 2) * math.cos(a), (r - t / 2) * math.sin(a), z0 + h / 2.0),
                        mass / n, False, rgba, a))
    return out


def _saucepan(r: float, h: float, handle: tuple[float, float, float]) -> list[Part]:
    """Hollow pot (base and wall, robot) with one long handle at rim height (human)."""
    parts = [_cyl("base", r - 0.003, 0.005, (0.0, 0.0, 0.0025), _UP, 0.35, False, _STEEL)]
    parts += _wall("wall", r, 16, 0.006, h, 0.0, 0.30, _STEEL)
    parts.append(_box("handle", handle, (r - 0.004 + handle[0] / 2.0, 0.0, h - handle[2] / 2.0),
                      0.10, True, _DARK))
    return parts


def _fork(handle: tuple[float, float, float], n_tines: int, tine: tuple[float, float, float],
          pitch: float) -> list[Part]:
    """Fork lying flat: handle (human), neck, tine bridge and tines (robot)."""
    hx = handle[0]
    neck = (0.030, 0.009, tine[2])
    span = (n_tines - 1) * pitch + tine[1]
    x_neck = hx / 2.0 + neck[0] / 2.0 - 0.002
    x_bridge = x_neck + neck[0] / 2.0 + 0.004 - 0.002
    parts = [
        _lying_box("handle", handle, 0.0, 0.0, 0.030, True, _STEEL),
        _lying_box("neck", neck, x_neck, 0.0, 0.006, False, _STEEL),
        _lying_box("bridge", (0.008, span, tine[2]), x_bridge, 0.0, 0.004, False, _STEEL),
    ]
    for k in range(n_tines):
        y = -span / 2.0 + tine[1] / 2.0 + k * pitch
        parts.append(_lying_box(f"tine_{k}", tine, x_bridge + tine[0] / 2.0, y, 0.003, False,
                                _STEEL))
    return parts


def _racket(head_r: float, handle: tuple[float, float, float]) -> list[Part]:
    """Racket lying flat: grip (human), throat, frame ring and string bed (robot)."""
    frame_t, frame_h = 0.014, 0.022
    x_head = handle[0] / 2.0 + 0.060 + head_r - 0.004
    parts = [
        _lying_box("grip", handle, 0.0, 0.0, 0.10, True, _DARK),
        _lying_box("throat", (0.066, 0.024, 0.018), handle[0] / 2.0 + 0.031, 0.0, 0.03, False,
                   _BLUE),
        _cyl("strings", head_r - frame_t / 2.0, 0.004, (x_head, 0.0, 0.011), _UP, 0.03, False,
             _WHITE),
    ]
    for p in _wall("frame", head_r, 14, frame_t, frame_h, 0.0, 0.12, _BLUE):
        parts.append(Part(p.name, p.shape, p.size, (p.xyz[0] + x_head, p.xyz[1], p.xyz[2]),
                          p.rpy, p.mass, p.label, p.rgba))
    return parts


def _whisk(handle_len: float, cage_len: float, cage_w: float) -> list[Part]:
    """Whisk lying down: handle (human) and a cage of thin standing wires (robot)."""
    handle = (handle_len, 0.026, 0.026)
    wire_t, wire_h = 0.003, 0.045
    x0 = handle_len / 2.0 - 0.003
    parts = [_lying_box("handle", handle, 0.0, 0.0, 0.06, True, _STEEL)]
    # each side wire: three straight pieces, out to the full width and back to the tip
    knots = [(x0, 0.0), (x0 + 0.3 * cage_len, cage_w / 2.0), (x0 + 0.75 * cage_len,
             cage_w / 2.0), (x0 + cage_len, 0.0)]
    for side in (1.0, -1.0):
        for k in range(3):
            (xa, ya), (xb, yb) = knots[k], knots[k + 1]
            ya, yb = side * ya, side * yb
            length = math.hypot(xb - xa, yb - ya) + wire_t
            parts.append(_lying_box(f"wire_{'l' if side > 0 else 'r'}{k}",
                                    (length, wire_t, wire_h), (xa + xb) / 2.0, (ya + yb) / 2.0,
                                    0.004, False, _STEEL, math.atan2(yb - ya, xb - xa)))
    parts.append(_lying_box("wire_mid", (cage_len, wire_t, wire_h), x0 + cage_len / 2.0, 0.0,
                            0.004, False, _STEEL))
    return parts


def _key(bow: tuple[float, float], shank_len: float, t: float) -> list[Part]:
    """Key lying flat: bow (human), shank and bit (robot)."""
    bx, by = bow
    x_shank = bx / 2.0 + shank_len / 2.0 - 0.002
    x_bit = bx / 2.0 + shank_len - 0.008
    return [
        _lying_box("bow", (bx, by, t), 0.0, 0.0, 0.010, True, _BRASS),
        _lying_box("shank", (shank_len, 0.008, t), x_shank, 0.0, 0.006, False, _BRASS),
        _lying_box("bit", (0.012, 0.010, t), x_bit, 0.008, 0.002, False, _BRASS),
    ]


def _cup(r: float, h: float, rim: float) -> list[Part]:
    """Cup without a handle: body (human) and a rim band (robot), modelled solid."""
    return [
        _cyl("body", r, h, (0.0, 0.0, h / 2.0), _UP, 0.20, True, _WHITE),
        _cyl("rim", r, rim, (0.0, 0.0, h + rim / 2.0 - 0.001), _UP, 0.04, False, _WHITE),
    ]


def _casserole(r: float, h: float, loops: bool) -> list[Part]:
    """Hollow pot with two short handles on opposite sides (both human): bars, or loops
    that leave a finger hole against the wall."""
    parts = [_cyl("base", r - 0.003, 0.005, (0.0, 0.0, 0.0025), _UP, 0.40, False, _DARK)]
    parts += _wall("wall", r, 18, 0.006, h, 0.0, 0.35, _DARK)
    z = h - 0.008
    for side, sx in (("a", 1.0), ("b", -1.0)):
        if not loops:
            parts.append(_box(f"handle_{side}", (0.050, 0.026, 0.016),
                              (sx * (r - 0.004 + 0.025), 0.0, z), 0.04, True, _DARK))
            continue
        reach, span, bar = 0.032, 0.070, 0.008
        for sy in (1.0, -1.0):
            parts.append(_box(f"loop_{side}_{'p' if sy > 0 else 'm'}", (reach + 0.01, bar, 0.012),
                              (sx * (r - 0.01 + (reach + 0.01) / 2.0), sy * (span - bar) / 2.0,
                               z), 0.012, True, _DARK))
        parts.append(_box(f"loop_{side}_outer", (bar, span, 0.012),
                          (sx * (r + reach - bar / 2.0), 0.0, z), 0.016, True, _DARK))
    return parts


def _torch(r_body: float, l_body: float, r_head: float, l_head: float) -> list[Part]:
    """Torch lying down: body (human) on a flat keel (human) so it cannot roll, and a head
    (robot) whose lowest line touches the table."""
    keel = 0.004
    return [
        _lying_box("keel", (l_body * 0.8, 0.012, keel), 0.0, 0.0, 0.01, True, _DARK),
        _cyl("body", r_body, l_body, (0.0, 0.0, keel + r_body - 0.001), _ALONG_X, 0.12, True,
             _DARK),
        _cyl("head", r_head, l_head, (l_body / 2.0 + l_head / 2.0 - 0.002, 0.0, r_head),
             _ALONG_X, 0.06, False, _RED),
    ]


def _rolling_pin(r: float, length: float, r_handle: float, l_handle: float) -> list[Part]:
    """Rolling pin: roller (robot) on a keel and a handle at each end (both human)."""
    keel = 0.004
    zc = keel + r - 0.001
    return [
        _lying_box("keel", (length * 0.8, 0.016, keel), 0.0, 0.0, 0.02, False, _WOOD),
        _cyl("roller", r, length, (0.0, 0.0, zc), _ALONG_X, 0.40, False, _WOOD),
        _cyl("handle_a", r_handle, l_handle, (length / 2.0 + l_handle / 2.0 - 0.003, 0.0, zc),
             _ALONG_X, 0.03, True, _DARK),
        _cyl("handle_b", r_handle, l_handle, (-length / 2.0 - l_handle / 2.0 + 0.003, 0.0, zc),
             _ALONG_X, 0.03, True, _DARK),
    ]


def _hairbrush(handle: tuple[float, float, float], r_pad: float) -> list[Part]:
    """Paddle hairbrush lying on its back: handle (human), pad and bristles (robot)."""
    x_pad = handle[0] / 2.0 + r_pad - 0.006
    return [
        _lying_box("handle", handle, 0.0, 0.0, 0.05, True, _GREEN),
        _cyl("pad", r_pad, 0.016, (x_pad, 0.0, 0.008), _UP, 0.05, False, _GREEN),
        _cyl("bristles", r_pad - 0.006, 0.014, (x_pad, 0.0, 0.016 + 0.007 - 0.001), _UP, 0.02,
             False, _DARK),
    ]


def _jug(r: float, h: float, reach: float) -> list[Part]:
    """Jug: upright body and a pouring lip (robot), a side loop handle (human)."""
    bar, width = 0.012, 0.020
    z_lo, z_hi = 0.2 * h, 0.85 * h
    strut = reach + 0.003
    parts = [
        _cyl("body", r, h, (0.0, 0.0, h / 2.0), _UP, 0.50, False, _BLUE),
        _box("lip", (0.025, 0.030, 0.012), (-r - 0.008, 0.0, h - 0.006), 0.01, False, _BLUE),
        _box("handle_upper", (strut, width, bar), (r - 0.003 + strut / 2.0, 0.0, z_hi - bar / 2),
             0.02, True, _BLUE),
        _box("handle_grip", (bar, width, z_hi - z_lo), (r + reach + bar / 2.0, 0.0,
             (z_lo + z_hi) / 2.0), 0.04, True, _BLUE),
        _box("handle_lower", (strut, width, bar), (r - 0.003 + strut / 2.0, 0.0, z_lo + bar / 2),
             0.02, True, _BLUE),
    ]
    return parts


def _trowel(handle: tuple[float, float, float], blade: tuple[float, float, float]) -> list[Part]:
    """Garden trowel lying flat: handle (human), shank and blade (robot)."""
    shank = (0.040, 0.012, 0.012)
    x_shank = handle[0] / 2.0 + shank[0] / 2.0 - 0.002
    x_blade = x_shank + shank[0] / 2.0 + blade[0] / 2.0 - 0.002
    return [
        _lying_box("handle", handle, 0.0, 0.0, 0.08, True, _WOOD),
        _lying_box("shank", shank, x_shank, 0.0, 0.03, False, _STEEL),
        _lying_box("blade", blade, x_blade, 0.0, 0.10, False, _STEEL),
    ]


def _model(category: str, instance: int, parts: list[Part]) -> ObjectModel:
    """Recentre the parts so the object frame sits below the centre of mass (as the library)."""
    m = np.array([p.mass for p in parts])
    com = (m[:, None] * np.array([p.xyz[:2] for p in parts])).sum(0) / m.sum()
    moved = tuple(Part(p.name, p.shape, p.size, (p.xyz[0] - com[0], p.xyz[1] - com[1], p.xyz[2]),
                       p.rpy, p.mass, p.label, p.rgba) for p in parts)
    return ObjectModel(category, instance, moved)


def held_out_models() -> dict[str, list[ObjectModel]]:
    """The held-out shapes, by category."""
    designs: dict[str, list[list[Part]]] = {
        "saucepan": [_saucepan(0.075, 0.095, (0.170, 0.024, 0.018)),
                     _saucepan(0.060, 0.075, (0.140, 0.022, 0.020))],
        "fork": [_fork((0.100, 0.018, 0.010), 4, (0.045, 0.004, 0.009), 0.007),
                 _fork((0.130, 0.022, 0.014), 3, (0.060, 0.005, 0.012), 0.010)],
        "racket": [_racket(0.085, (0.130, 0.028, 0.024))],
        "whisk": [_whisk(0.120, 0.150, 0.060), _whisk(0.100, 0.110, 0.045)],
        "key": [_key((0.028, 0.026), 0.055, 0.008), _key((0.036, 0.030), 0.070, 0.009)],
        "cup": [_cup(0.032, 0.075, 0.015), _cup(0.036, 0.095, 0.015)],
        "casserole": [_casserole(0.090, 0.070, loops=False),
                      _casserole(0.085, 0.080, loops=True)],
        "torch": [_torch(0.016, 0.160, 0.019, 0.045), _torch(0.013, 0.150, 0.013, 0.040)],
        "rolling_pin": [_rolling_pin(0.026, 0.200, 0.012, 0.060)],
        "hairbrush": [_hairbrush((0.130, 0.028, 0.020), 0.040)],
        "jug": [_jug(0.055, 0.160, 0.030)],
        "trowel": [_trowel((0.110, 0.030, 0.028), (0.120, 0.065, 0.012))],
    }
    return {cat: [_model(cat, i, parts) for i, parts in enumerate(v)]
            for cat, v in designs.items()}


# --------------------------------------------------------------------------------------------
# Scenes and scoring
# --------------------------------------------------------------------------------------------


@contextmanager
def _spawning(model: ObjectModel | None) -> Iterator[None]:
    """Let the platform place ``model`` instead of a library object (None: the library)."""
    if model is None:
        yield
        return
    with mock.patch.object(sim_platform, "make_object", lambda *_: model):
        yield


def observe(category: str, instance: int, seed: int, robot: RobotModel,
            model: ObjectModel | None = None, objects_dir: Path | None = None
            ) -> ObjectObservation:
    """One frame from the observation pose, the object extracted as the perceive step does
    (``objects_dir``: an object set's folder instead of the library)."""
    with _spawning(model):
        platform = PyBulletPlatform(SimConfig(objects_dir=objects_dir), category, instance,
                                    seed, q_start=robot.observe)
    try:
        frame = capture_settled(platform)
        return observe_object(frame, detect_by_segmentation(frame, category), category)
    finally:
        platform.close()


@dataclass
class Tally:
    """Scores of one grounder on one category."""

    runs: int = 0
    hits: int = 0
    majors: int = 0
    errors: int = 0
    precision: list[float] = field(default_factory=list)
    purity: list[float] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    cases: Counter[str] = field(default_factory=Counter)

    def add(self, other: Tally) -> None:
        self.runs += other.runs
        self.hits += other.hits
        self.majors += other.majors
        self.errors += other.errors
        self.precision += other.precision
        self.purity += other.purity
        self.seconds += other.seconds
        self.cases += other.cases


def score(grounder: Grounder, prompt: VisualPrompt, obs: ObjectObservation, tally: Tally) -> None:
    """Ground once and score the answer against the part labels."""
    tally.runs += 1
    t0 = time.perf_counter()
    try:
        cells = grounder.ground(prompt, obs)
        tally.seconds.append(time.perf_counter() - t0)
        regions = region_masks(prompt, obs, cells)
    except GroundingError:
        tally.errors += 1
        return
    labels = obs.frame.part_labels
    assert labels is not None
    human = labels[regions.mask_human] == LABEL_HUMAN
    robot = labels[regions.mask_robot] == LABEL_HUMAN
    tally.hits += int(human.any())
    tally.majors += int(human.mean() > 0.5) if len(human) else 0
    tally.precision.append(float(human.mean()))
    tally.purity.append(float(1.0 - robot.mean()))


def _cells(t: Tally) -> str:
    """runs, hit, major, h.prec, r.pur, err of one tally."""
    def mean(v: list[float]) -> str:
        return f"{np.mean(v):6.2f}" if v else "     -"

    hit = f"{t.hits / t.runs:6.2f}" if t.runs else "     -"
    major = f"{t.majors / t.runs:6.2f}" if t.runs else "     -"
    return f"{t.runs:4d} {hit} {major} {mean(t.precision)} {mean(t.purity)} {t.errors:4d}"


def print_table(title: str, tallies: dict[str, dict[str, Tally]]) -> None:
    """One row per category, one column group per grounder, then the totals and timings."""
    names = list(tallies)
    width = len(_cells(Tally()))
    print(f"\n{title}")
    print(f"{'':13s} " + " | ".join(f"{n:^{width}s}" for n in names))
    print(f"{'category':13s} " + " | ".join(
        f"{'runs':>4s} {'hit':>6s} {'major':>6s} {'h.prec':>6s} {'r.pur':>6s} {'err':>4s}"
        for _ in names)
        + " | rule's case")
    totals = {n: Tally() for n in names}
    for cat in tallies[names[0]]:
        for n in names:
            totals[n].add(tallies[n][cat])
        cases = ", ".join(f"{c} {k}" for c, k in tallies[names[0]][cat].cases.most_common())
        print(f"{cat:13s} " + " | ".join(_cells(tallies[n][cat]) for n in names)
              + f" | {cases}")
    print(f"{'ALL':13s} " + " | ".join(_cells(totals[n]) for n in names))
    for n in names:
        s = np.array(totals[n].seconds) * 1000.0
        if len(s):
            print(f"  {n}: ground() median {np.median(s):.1f} ms, 95th percentile "
                  f"{np.percentile(s, 95):.1f} ms, max {s.max():.1f} ms over {len(s)} calls")


def run(scenes: Sequence[tuple[str, int, ObjectModel | None]], seeds: int, grid: int,
        robot: RobotModel, objects_dir: Path | None = None) -> dict[str, dict[str, Tally]]:
    grounders: list[Grounder] = [GeometricGrounder(), OracleGrounder()]
    out: dict[str, dict[str, Tally]] = {g.name: defaultdict(Tally) for g in grounders}
    for category, instance, model in scenes:
        for seed in range(seeds):
            try:
                obs = observe(category, instance, seed, robot, model, objects_dir)
            except RuntimeError as exc:  # the scene itself failed (an object never at rest)
                print(f"  {category} {instance} seed {seed}: {exc}")
                for g in grounders:
                    out[g.name][category].runs += 1
                    out[g.name][category].errors += 1
                out["geometric"][category].cases["no scene"] += 1
                continue
            prompt = draw_visual_prompt(obs.frame.rgb, obs.bbox, grid)
            for g in grounders:
                score(g, prompt, obs, out[g.name][category])
            try:
                out["geometric"][category].cases[analyse_shape(obs).case] += 1
            except GroundingError:
                out["geometric"][category].cases["error"] += 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--grid", type=int, default=5)
    ap.add_argument("--only", choices=("library", "held-out"), default=None)
    ap.add_argument("--objects", type=Path, default=None,
                    help="an object set's folder (URDF + JSON per object) instead of the "
                         "library and the held-out shapes")
    args = ap.parse_args()
    robot = RobotModel()
    if args.objects is not None:
        from executive.sim.object_sets import load_object_set

        t0 = time.perf_counter()
        objects = load_object_set(args.objects)
        scenes = [(c, i, None) for c in objects.categories
                  for i in range(len(objects.instances(c)))]
        print_table(f"{args.objects} ({len(scenes)} objects x {args.seeds} seeds, "
                    f"{args.grid}x{args.grid} grid)",
                    run(scenes, args.seeds, args.grid, robot, args.objects))
        print(f"  ({time.perf_counter() - t0:.0f} s)")
        return
    if args.only != "held-out":
        t0 = time.perf_counter()
        library = [(c, i, None) for c in CATEGORIES for i in range(instances_of(c))]
        print_table(f"Library ({len(library)} objects x {args.seeds} seeds, "
                    f"{args.grid}x{args.grid} grid)", run(library, args.seeds, args.grid, robot))
        print(f"  ({time.perf_counter() - t0:.0f} s)")
    if args.only != "library":
        t0 = time.perf_counter()
        models = held_out_models()
        held = [(c, m.instance, m) for c, ms in models.items() for m in ms]
        print_table(f"Held-out shapes ({len(held)} objects x {args.seeds} seeds)",
                    run(held, args.seeds, args.grid, robot))
        print(f"  ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
