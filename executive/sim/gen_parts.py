"""The grammar's shared parts: seeded draws, straight bars, handles and mesh solids."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from executive.sim.gen_meshes import sweep, unit_section
from executive.sim.gen_model import Solid, Vec

__all__ = [
    "Handle",
    "bar",
    "draw_handle",
    "lying_handle",
    "mesh_solid",
    "pick",
    "uniform",
]


def uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return str(options[int(rng.integers(len(options)))])


def bar(p0: Vec, p1: Vec, width: float, thickness: float,
        material: str, round_: bool = False, overlap: float = 0.003) -> Solid:
    """A straight bar (box, or a cylinder of diameter ``width``) from p0 to p1, each end
    extended by ``overlap`` into what it joins; an end is raised where the bar would reach
    below the table (z < 0)."""
    a, b = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    d = b - a
    sin_e = abs(d[2]) / max(float(np.linalg.norm(d)), 1e-9)
    floor = (width if round_ else thickness) / 2.0 + overlap * sin_e
    a[2], b[2] = max(a[2], floor), max(b[2], floor)
    d = b - a
    length = float(np.linalg.norm(d)) + 2.0 * overlap
    yaw = math.atan2(d[1], d[0])
    elevation = math.atan2(d[2], math.hypot(d[0], d[1]))
    centre = tuple(float(v) for v in (a + b) / 2.0)
    if round_:
        return Solid("cylinder", material, (width / 2.0, length), centre,  # type: ignore[arg-type]
                     (0.0, math.pi / 2.0 - elevation, yaw))
    return Solid("box", material, (length, width, thickness), centre,  # type: ignore[arg-type]
                 (0.0, -elevation, yaw))


@dataclass
class Handle:
    """A drawn handle: from (-length, 0, 0) (the butt) to (0, 0, 0) (where the neck joins)
    along its centre line in its own frame, before `place` moves it."""

    length: float
    width: float  # across, m
    thickness: float  # top to bottom, m (= width for a round section)
    profile: str  # straight | tapered | curved
    section: str  # round | flat
    material: str
    taper: float = 1.0  # the neck end's size over the butt's
    bend: float = 0.0  # curved: how far the middle stands off the chord, m
    bend_plane: str = "up"  # up: an arch in the vertical plane; side: in the horizontal one

    def describe(self) -> str:
        shape = f"curved ({self.bend_plane})" if self.profile == "curved" else self.profile
        return (f"{shape} {self.section} {self.material} handle "
                f"{self.length * 100:.1f} cm x {self.width * 1000:.0f} mm")

    def solid(self, offset: Vec, name: str) -> Solid:
        """The handle moved by ``offset`` (its neck-end centre goes there)."""
        o = np.asarray(offset, dtype=float)
        L, w, h = self.length, self.width, self.thickness
        if self.profile == "straight":
            centre = tuple(float(v) for v in o + [-L / 2.0, 0.0, 0.0])
            if self.section == "round":
                return Solid("cylinder", self.material, (w / 2.0, L), centre,  # type: ignore
                             (0.0, math.pi / 2.0, 0.0))
            return Solid("box", self.material, (L, w, h), centre)  # type: ignore[arg-type]
        stations = 2 if self.profile == "tapered" else 17
        t = np.linspace(0.0, 1.0, stations)
        path = np.stack([-L + L * t, np.zeros_like(t), np.zeros_like(t)], axis=1)
        if self.profile == "curved":
            arch = 4.0 * self.bend * t * (1.0 - t)
            path[:, 2 if self.bend_plane == "up" else 1] = arch
        scale = 1.0 + (self.taper - 1.0) * t
        return Solid("mesh", self.material, mesh=sweep(
            path + o, w / 2.0 * scale, h / 2.0 * scale, unit_section(self.section),
            (0.0, 0.0, 1.0), name))


def draw_handle(rng: np.random.Generator, length: tuple[float, float] = (0.08, 0.20),
                diameter: tuple[float, float] = (0.015, 0.040),
                materials: Sequence[str] = ("wood", "plastic"),
                profiles: Sequence[str] = ("straight", "tapered", "curved"),
                sections: Sequence[str] = ("round", "flat")) -> Handle:
    """Draw a handle (always the same draws in the same order)."""
    L = uniform(rng, *length)
    D = uniform(rng, *diameter)
    profile = pick(rng, profiles)
    section = pick(rng, sections)
    material = pick(rng, materials)
    flat_ratio = uniform(rng, 0.4, 0.65)
    taper = uniform(rng, 0.65, 0.9)
    bend = uniform(rng, 0.006, 0.018)
    plane = pick(rng, ("up", "side"))
    thickness = D if section == "round" else max(0.008, D * flat_ratio)
    return Handle(L, D, thickness, profile, section, material,
                  taper=taper if profile == "tapered" else 1.0,
                  bend=bend if profile == "curved" else 0.0,
                  bend_plane=plane if profile == "curved" else "up")


def lying_handle(h: Handle) -> np.ndarray:
    """Offset that lays a handle on the table with its neck end at x = 0."""
    return np.array([0.0, 0.0, h.thickness / 2.0])


def mesh_solid(mesh: Any, material: str) -> Solid:
    return Solid("mesh", material, mesh=mesh)
