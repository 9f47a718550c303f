"""The generated object's model: materials, solids, links and objects, with their mass
properties.

A `Solid` is a primitive or a watertight mesh of one material, in the object frame; a `Link`
is a URDF link's solids; a `GeneratedObject` is an object's links, the base link first. Mass
and inertia are each solid's volume times its material's density (`MATERIALS`), each link's
inertia the sum of its solids' about the link's centre of mass.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

Vec = Sequence[float] | np.ndarray
"""A 3-vector (m) as a tuple, list or array."""

__all__ = ["MATERIALS", "GeneratedObject", "Link", "Solid", "Vec", "rpy_of"]

# kg/m^3 and a natural colour
MATERIALS: dict[str, tuple[float, tuple[float, float, float, float]]] = {
    "wood": (700.0, (0.63, 0.44, 0.26, 1.0)),
    "plastic": (1100.0, (0.15, 0.35, 0.75, 1.0)),
    "rubber": (1200.0, (0.10, 0.10, 0.11, 1.0)),
    "steel": (7850.0, (0.74, 0.75, 0.77, 1.0)),
    "aluminium": (2700.0, (0.82, 0.83, 0.85, 1.0)),
    "brass": (8500.0, (0.78, 0.64, 0.30, 1.0)),
    "ceramic": (2300.0, (0.94, 0.93, 0.89, 1.0)),
    "glass": (2500.0, (0.72, 0.86, 0.95, 0.6)),
    "filled": (1000.0, (0.55, 0.75, 0.90, 0.7)),  # a bottle full of water (its thin wall too)
}


def _rot(rpy: Sequence[float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p_, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p_), math.sin(p_),
                              math.cos(y), math.sin(y))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def rpy_of(R: np.ndarray) -> tuple[float, float, float]:
    """The inverse of `_rot` (yaw and roll split arbitrarily at pitch +-90 deg)."""
    sp = -float(np.clip(R[2, 0], -1.0, 1.0))
    pitch = math.asin(sp)
    if abs(sp) < 1.0 - 1e-9:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:
        roll, yaw = math.atan2(-R[1, 2], R[1, 1]), 0.0
    return (roll + 0.0, pitch + 0.0, yaw + 0.0)


@dataclass
class Solid:
    """One piece of a link: a primitive or a mesh, in the object frame, of one material.

    ``shape``: ``"box"`` (size: full extents), ``"cylinder"`` (size: radius, length along
    its local z), ``"sphere"`` (size: radius), ``"shell_box"`` (size: full extents, ``wall``:
    wall thickness; a closed hollow box, collides as its outer box) or ``"mesh"`` (``mesh``: a
    watertight trimesh in the object frame; ``xyz``/``rpy`` unused).
    """

    shape: str
    material: str
    size: tuple[float, ...] = ()
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mesh: Any = None
    wall: float = 0.0

    @property
    def density(self) -> float:
        return MATERIALS[self.material][0]

    def mass_properties(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(mass kg, centre of mass (3,) m, inertia (3, 3) kg m^2 about it) in the object
        frame."""
        rho = self.density
        if self.shape == "mesh":
            mesh = self.mesh
            volume = float(mesh.volume)
            com = np.asarray(mesh.center_mass, dtype=float)
            inertia = np.asarray(mesh.moment_inertia, dtype=float) / float(mesh.density) * rho
            return rho * volume, com, inertia
        if self.shape in ("box", "shell_box"):
            a, b, c = self.size
            m = rho * a * b * c
            local = np.diag(_box_moments(m, a, b, c))
            if self.shape == "shell_box":
                w = 2.0 * self.wall
                m_in = rho * (a - w) * (b - w) * (c - w)
                local = local - np.diag(_box_moments(m_in, a - w, b - w, c - w))
                m -= m_in
        elif self.shape == "cylinder":
            r, h = self.size
            m = rho * math.pi * r * r * h
            side = m * (3.0 * r * r + h * h) / 12.0
            local = np.diag([side, side, 0.5 * m * r * r])
        elif self.shape == "sphere":
            r = self.size[0]
            m = rho * 4.0 / 3.0 * math.pi * r ** 3
            local = np.eye(3) * 0.4 * m * r * r
        else:
            raise ValueError(f"unknown shape {self.shape!r}")
        R = _rot(self.rpy)
        return m, np.asarray(self.xyz, dtype=float), R @ local @ R.T

    @property
    def mass(self) -> float:
        return self.mass_properties()[0]


def _box_moments(m: float, a: float, b: float, c: float) -> tuple[float, float, float]:
    return (m * (b * b + c * c) / 12.0, m * (a * a + c * c) / 12.0, m * (a * a + b * b) / 12.0)


@dataclass
class Link:
    """A URDF link: its solids, whose they are (``"human"``: the person's) and its colour."""

    name: str
    label: str
    solids: list[Solid]

    def mass_properties(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(mass, centre of mass, inertia about it), object frame."""
        props = [s.mass_properties() for s in self.solids]
        mass = float(sum(m for m, _, _ in props))
        com = np.sum([m * c for m, c, _ in props], axis=0) / mass
        inertia = np.zeros((3, 3))
        for m, c, i in props:
            d = c - com
            inertia += i + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
        return mass, com, 0.5 * (inertia + inertia.T)

    @property
    def mass(self) -> float:
        return self.mass_properties()[0]


@dataclass
class GeneratedObject:
    """One generated object: its links (the base link first) and what the JSON says."""

    family: str
    seed: int
    links: list[Link]
    description: str

    @property
    def name(self) -> str:
        return f"{self.family}_{self.seed}"

    @property
    def human_links(self) -> list[str]:
        return [link.name for link in self.links if link.label == "human"]

    @property
    def mass(self) -> float:
        return sum(link.mass for link in self.links)

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(f"{self.name} has no link {name!r}")
