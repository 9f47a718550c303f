"""Procedural handover objects, written as an external object set (`object_sets`).

A small grammar: a **handle** (straight, tapered or curved; round or flat section; 8-20 cm
long, 15-40 mm across; wood or plastic) joined by a **neck** to a **head** (a blade, a disc,
a ball, a ring frame, tines, a second head at the far end) or a **body** (a cup, a pot, a
bottle, a box). Each family draws its own proportions and materials from one seed:

======================  =======================================================  ===========
family                  what it is                                               person holds
======================  =======================================================  ===========
``spatula``             handle, neck, flat blade 2-15 mm thick lying on the table  handle
``knife``               handle, bolster, pointed blade 1.5-4 mm thick            handle
``paddle``              handle, neck, disc 6-15 mm thick                         handle
``lid``                 domed hollow shell with a bar handle on two posts         handle
``mallet``              flat-section handle, neck, steel or brass ball (heavy)    handle
``cup``                 hollow tumbler with real walls; the rim band for the      body
                        robot
``saucepan``            hollow steel or aluminium pot, long side handle          handle
``magnifier``           handle, neck, ring frame (a lens in some)                handle
``fork``                handle, neck, 2-4 tines                                  handle
``key``                 a loop (torus) bow, shank and bit                        bow
``shears``              two oval bows, pivot and closed blades                    bows
``box``                 closed hollow case with a carry handle on top             handle
``bottle``              revolved body, shoulder and neck, cap (water-filled)      body
``mug``                 hollow body with a swept side handle                      handle
``double_ended``        a handle in the middle and a head at each end (heavy)     handle
======================  =======================================================  ===========

Geometry: primitives (box, cylinder, sphere) where they are exact; meshes made with trimesh
where a primitive would lie: hollow bodies and rings are revolved wall profiles
(`trimesh.creation.revolve`), loops tori or closed sweeps, tapered and curved handles and
side handles sweeps of a section along a path, pointed blades convex prisms. Every mesh is
watertight. A mesh's collision shape is the mesh itself when it is convex (pybullet takes
its hull) and otherwise pybullet's V-HACD convex decomposition of it (``<name>_vhacd.obj``).

Mass and inertia: each solid's volume (trimesh's ``volume`` for a mesh, the closed form for a
primitive, outer less inner for the hollow box) times its material's density (`MATERIALS`:
wood 700, plastic 1100, steel 7850 kg/m^3 ...), each link's inertia the sum of its solids'
about the link's centre of mass, written in its principal axes (the ``<inertial>`` origin's
rpy), so pybullet reads the whole tensor.

Frames: every link's frame is the object frame (fixed joints at the origin), x along the
object's long axis, z up, z = 0 on the table for the pose it is designed in; the pose it
rests in is the one it falls into (`spawn_external` lets it settle).

Determinism: object ``i`` of ``generate_set(seed=S)`` is drawn from seed ``S + i`` alone and
named ``<family>_<seed>``; its family is ``families[seed % len(families)]``. The same seed and
families give byte-identical URDF, JSON and mesh files.

Seeds below 1000 are for tuning the generator; report figures on seeds 1000 and above.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

Vec = Sequence[float] | np.ndarray
"""A 3-vector (m) as a tuple, list or array."""

__all__ = [
    "FAMILIES",
    "HEAVY_HEAD_FAMILIES",
    "MATERIALS",
    "TUNING_SEEDS",
    "GeneratedObject",
    "GeneratorError",
    "Link",
    "Solid",
    "family_of",
    "generate_object",
    "generate_set",
    "parse_families",
    "write_object",
]

TUNING_SEEDS = 1000
"""Seeds below this are for tuning the generator; report figures on seeds >= this."""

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

_SECTIONS = 48  # around a revolved body
_RING = 20  # points around a swept section
_VHACD_RESOLUTION = 100_000  # voxels; V-HACD's grid is at least 64 per side below ~200k


class GeneratorError(RuntimeError):
    """A generated object could not be built or written (a mesh that is not a volume, V-HACD
    that wrote nothing); the message names the object."""


# --------------------------------------------------------------------------------------------
# Solids, links, objects
# --------------------------------------------------------------------------------------------


def _rot(rpy: Sequence[float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p_, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p_), math.sin(p_),
                              math.cos(y), math.sin(y))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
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


# --------------------------------------------------------------------------------------------
# Meshes
# --------------------------------------------------------------------------------------------


def _trimesh() -> Any:
    try:
        import trimesh
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise GeneratorError("the object generator needs trimesh (pip install 'trimesh>=4,<6', "
                             "or the cgn extra)") from exc
    return trimesh


def _finish(vertices: np.ndarray, faces: np.ndarray, what: str) -> Any:
    """A watertight trimesh with outward faces, vertices rounded to the micrometre the OBJ
    files keep (so the mass computed here is the mass of the file)."""
    trimesh = _trimesh()
    mesh = trimesh.Trimesh(np.round(np.asarray(vertices, dtype=float), 6) + 0.0,
                           np.asarray(faces, dtype=np.int64), process=True)
    if mesh.volume < 0.0:
        mesh.invert()
    if not (mesh.is_watertight and mesh.is_volume and mesh.volume > 0.0):
        raise GeneratorError(f"{what}: the mesh is not a closed volume")
    return mesh


def _revolve(profile: Sequence[Sequence[float]], what: str, z0: float = 0.0,
             x0: float = 0.0) -> Any:
    """Revolve a (r, z) profile about the vertical through (x0, 0); a profile that starts and
    ends on the axis makes a solid, a closed one (first point = last) a ring."""
    trimesh = _trimesh()
    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=float), sections=_SECTIONS)
    v = np.asarray(mesh.vertices) + [x0, 0.0, z0]
    return _finish(v, mesh.faces, what)


def _section(kind: str, n: int = _RING) -> np.ndarray:
    """(n, 2) unit section: a circle, or a rounded rectangle (superellipse) for ``flat``."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    if kind == "round":
        return np.stack([c, s], axis=1)
    e = 0.5  # |x|^4 + |y|^4 = 1
    return np.stack([np.sign(c) * np.abs(c) ** e, np.sign(s) * np.abs(s) ** e], axis=1)


def _sweep(centres: np.ndarray, half_w: np.ndarray, half_h: np.ndarray, section: np.ndarray,
           up_hint: Sequence[float], what: str, closed: bool = False) -> Any:
    """Sweep ``section`` along the polyline ``centres`` (K, 3): station k's section is scaled
    to half extents (half_w[k] across, half_h[k] along the up direction), in the plane normal
    to the path. ``up_hint`` fixes the section's roll; ``closed`` joins the ends (a loop)."""
    centres = np.asarray(centres, dtype=float)
    k_n = len(centres)
    if closed:
        tangents = np.roll(centres, -1, axis=0) - np.roll(centres, 1, axis=0)
    else:
        tangents = np.gradient(centres, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    hint = np.asarray(up_hint, dtype=float)
    m = len(section)
    rings = []
    for k in range(k_n):
        side = np.cross(hint, tangents[k])
        side /= np.linalg.norm(side)
        up = np.cross(tangents[k], side)
        rings.append(centres[k] + np.outer(section[:, 0] * half_w[k], side)
                     + np.outer(section[:, 1] * half_h[k], up))
    vertices = np.concatenate(rings)
    faces = []
    spans = k_n if closed else k_n - 1
    for k in range(spans):
        k1 = (k + 1) % k_n
        for j in range(m):
            a, b = k * m + j, k * m + (j + 1) % m
            c, d = k1 * m + j, k1 * m + (j + 1) % m
            faces += [(a, b, d), (a, d, c)]
    if not closed:
        start, end = len(vertices), len(vertices) + 1
        vertices = np.concatenate([vertices, centres[:1], centres[-1:]])
        last = (k_n - 1) * m
        for j in range(m):
            faces.append((start, (j + 1) % m, j))
            faces.append((end, last + j, last + (j + 1) % m))
    return _finish(vertices, np.asarray(faces), what)


def _prism(outline: Sequence[Sequence[float]], z0: float, z1: float, what: str) -> Any:
    """A convex outline (x, y) in the horizontal plane, extruded from z0 to z1."""
    pts = np.asarray(outline, dtype=float)
    n = len(pts)
    vertices = np.concatenate([np.c_[pts, np.full(n, z0)], np.c_[pts, np.full(n, z1)]])
    faces = []
    for j in range(1, n - 1):
        faces += [(0, j + 1, j), (n, n + j, n + j + 1)]
    for j in range(n):
        a, b = j, (j + 1) % n
        faces += [(a, b, n + b), (a, n + b, n + a)]
    return _finish(vertices, np.asarray(faces), what)


def _torus(centre: Sequence[float], major: float, minor: float, what: str,
           aspect: float = 1.0) -> Any:
    """A ring lying flat (axis vertical) at ``centre``: a torus, or an oval loop (``aspect``:
    the y semi-axis over the x one) swept with a round section."""
    t = np.linspace(0.0, 2.0 * math.pi, 40, endpoint=False)
    path = np.stack([major * np.cos(t), aspect * major * np.sin(t), np.zeros_like(t)], axis=1)
    path += np.asarray(centre, dtype=float)
    r = np.full(len(t), minor)
    return _sweep(path, r, r, _section("round", 16), (0.0, 0.0, 1.0), what, closed=True)


# --------------------------------------------------------------------------------------------
# The grammar's pieces
# --------------------------------------------------------------------------------------------


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return str(options[int(rng.integers(len(options)))])


def _bar(p0: Vec, p1: Vec, width: float, thickness: float,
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
        return Solid("mesh", self.material, mesh=_sweep(
            path + o, w / 2.0 * scale, h / 2.0 * scale, _section(self.section),
            (0.0, 0.0, 1.0), name))


def _handle(rng: np.random.Generator, length: tuple[float, float] = (0.08, 0.20),
            diameter: tuple[float, float] = (0.015, 0.040),
            materials: Sequence[str] = ("wood", "plastic"),
            profiles: Sequence[str] = ("straight", "tapered", "curved"),
            sections: Sequence[str] = ("round", "flat")) -> Handle:
    """Draw a handle (always the same draws in the same order)."""
    L = _u(rng, *length)
    D = _u(rng, *diameter)
    profile = _pick(rng, profiles)
    section = _pick(rng, sections)
    material = _pick(rng, materials)
    flat_ratio = _u(rng, 0.4, 0.65)
    taper = _u(rng, 0.65, 0.9)
    bend = _u(rng, 0.006, 0.018)
    plane = _pick(rng, ("up", "side"))
    thickness = D if section == "round" else max(0.008, D * flat_ratio)
    return Handle(L, D, thickness, profile, section, material,
                  taper=taper if profile == "tapered" else 1.0,
                  bend=bend if profile == "curved" else 0.0,
                  bend_plane=plane if profile == "curved" else "up")


def _lying_handle(h: Handle) -> np.ndarray:
    """Offset that lays a handle on the table with its neck end at x = 0."""
    return np.array([0.0, 0.0, h.thickness / 2.0])


def _cup_profile(r_bottom: float, r_top: float, height: float, wall: float, base: float,
                 z_cut: float | None = None) -> list[tuple[float, float]]:
    """(r, z) of a hollow cup's base and wall up to ``z_cut`` (default: the rim), from the
    axis at the bottom back to the axis on the inside."""
    top = height if z_cut is None else z_cut

    def r_at(z: float) -> float:
        return r_bottom + (r_top - r_bottom) * z / height

    return [(0.0, 0.0), (r_bottom, 0.0), (r_at(top), top), (r_at(top) - wall, top),
            (r_at(base) - wall, base), (0.0, base)]


def _wall_band(r_bottom: float, r_top: float, height: float, wall: float,
               z0: float) -> list[tuple[float, float]]:
    """Closed (r, z) profile of a cup's wall from z0 to the rim (a ring)."""
    def r_at(z: float) -> float:
        return r_bottom + (r_top - r_bottom) * z / height

    pts = [(r_at(z0) - wall, z0), (r_at(z0), z0), (r_top, height), (r_top - wall, height)]
    return [*pts, pts[0]]


def _mesh(mesh: Any, material: str) -> Solid:
    return Solid("mesh", material, mesh=mesh)


# --------------------------------------------------------------------------------------------
# Families. Each takes a seeded generator and the object's name and returns its links (the
# base link first) and the words of its description.
# --------------------------------------------------------------------------------------------

_Built = tuple[list[Link], str]


def _spatula(rng: np.random.Generator, name: str) -> _Built:
    h = _handle(rng)
    blade_material = _pick(rng, ("steel", "plastic", "wood"))
    lo, hi = {"steel": (0.002, 0.004), "plastic": (0.004, 0.010), "wood": (0.006, 0.015)}[
        blade_material]
    t = _u(rng, lo, hi)
    blade = (_u(rng, 0.06, 0.12), _u(rng, 0.04, 0.09), t)
    neck_len = _u(rng, 0.015, 0.04)
    neck_w = _u(rng, 0.010, 0.020)
    # a turner's blade is offset down to the table; an in-line one sits on the handle's
    # middle plane, so the tool rests tilted on the handle's butt and the blade's edge
    offset = bool(rng.random() < 0.5)
    o = _lying_handle(h)
    x_blade = neck_len
    z = t / 2.0 if offset else h.thickness / 2.0
    neck = _bar(o, (x_blade + 0.004, 0.0, z), neck_w, max(t, 0.003), blade_material)
    plate = Solid("box", blade_material, blade, (x_blade + blade[0] / 2.0, 0.0, z))
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")]),
             Link("neck", "robot", [neck]), Link("blade", "robot", [plate])]
    return links, (f"{h.describe()}; {'offset' if offset else 'in-line'} {blade_material} "
                   f"blade {blade[0] * 100:.1f} x {blade[1] * 100:.1f} cm, "
                   f"{t * 1000:.1f} mm thick")


def _knife(rng: np.random.Generator, name: str) -> _Built:
    h = _handle(rng, diameter=(0.015, 0.030), sections=("flat", "flat", "round"))
    L = _u(rng, 0.08, 0.20)
    W = _u(rng, 0.015, 0.045)
    t = _u(rng, 0.0015, 0.004)
    bolster = _u(rng, 0.006, 0.015)
    point = _u(rng, 0.15, 0.45)  # how far down the spine the point sits, of W
    o = _lying_handle(h)
    x0 = bolster
    outline = [(x0, -W / 2.0), (x0 + 0.7 * L, -W / 2.0), (x0 + L, W / 2.0 - point * W),
               (x0 + L, W / 2.0 - point * W + 0.001), (x0 + 0.85 * L, W / 2.0), (x0, W / 2.0)]
    # the blade on the handle's middle plane: a knife rests on its handle and the blade's tip
    z = h.thickness / 2.0
    blade = _prism(outline, z - t / 2.0, z + t / 2.0, f"{name} blade")
    guard = _bar(o, (x0 + 0.003, 0.0, z), min(W, h.width) * 0.8,
                 max(h.thickness * 0.5, t), "steel")
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")]),
             Link("bolster", "robot", [guard]), Link("blade", "robot", [_mesh(blade, "steel")])]
    return links, (f"{h.describe()}; steel blade {L * 100:.1f} x {W * 1000:.0f} mm, "
                   f"{t * 1000:.1f} mm thick")


def _paddle(rng: np.random.Generator, name: str) -> _Built:
    h = _handle(rng, sections=("flat", "flat", "round"))
    r = _u(rng, 0.045, 0.09)
    t = _u(rng, 0.006, 0.015)
    material = _pick(rng, ("wood", "plastic", "rubber"))
    neck_len = _u(rng, 0.0, 0.03)
    inline = bool(rng.random() < 0.5)  # the disc on the handle's middle plane, or the table
    o = _lying_handle(h)
    x_c = neck_len + r
    z = max(t, h.thickness) / 2.0 if inline else t / 2.0
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")])]
    if neck_len > 0.008:
        links.append(Link("neck", "robot", [_bar(o, (neck_len + 0.004, 0.0, z),
                                                  0.6 * h.width, max(t, 0.6 * h.thickness),
                                                  h.material)]))
    else:  # the disc takes the handle directly: overlap it a few mm
        x_c = r - 0.004
    links.append(Link("disc", "robot", [Solid("cylinder", material, (r, t), (x_c, 0.0, z))]))
    return links, f"{h.describe()}; {material} disc {2 * r * 100:.1f} cm, {t * 1000:.0f} mm thick"


def _lid(rng: np.random.Generator, name: str) -> _Built:
    R = _u(rng, 0.06, 0.11)
    dome = _u(rng, 0.012, 0.035)
    t = _u(rng, 0.003, 0.006)
    material = _pick(rng, ("glass", "plastic", "steel"))
    h = _handle(rng, length=(0.08, min(0.12, 1.6 * R)), diameter=(0.015, 0.025),
                profiles=("straight", "curved"))
    post_h = _u(rng, 0.012, 0.025)
    n = 24
    rr = np.linspace(0.0, 1.0, n)
    outer = [(R * s, dome * (1.0 - s * s)) for s in rr]
    inner = [((R - t) * s, (dome - t) * (1.0 - s * s)) for s in rr[::-1]]
    # from the apex outside down to the rim, across the rim and back up the inside
    profile = [(0.0, dome), *outer[1:], *inner]
    shell = _revolve(profile, f"{name} lid")
    z_bar = dome + post_h + h.thickness / 2.0
    half = h.length / 2.0 - 0.012
    o = np.array([h.length / 2.0, 0.0, z_bar])
    posts = []
    for x in (-half, half):
        z_surface = dome * (1.0 - (x / R) ** 2) - 0.003
        posts.append(_bar((x, 0.0, z_surface), (x, 0.0, z_bar), 0.010, 0.010, h.material,
                          round_=True, overlap=0.0))
    links = [Link("handle", "human", [h.solid(o, f"{name} handle"), *posts]),
             Link("lid", "robot", [_mesh(shell, material)])]
    return links, (f"{material} domed lid {2 * R * 100:.1f} cm, {t * 1000:.1f} mm shell; bar "
                   f"{h.describe()}")


def _mallet(rng: np.random.Generator, name: str) -> _Built:
    # a flat section: a round handle in line with a ball would roll on the table
    h = _handle(rng, length=(0.10, 0.20), diameter=(0.015, 0.030), sections=("flat",))
    material = _pick(rng, ("steel", "brass"))
    r = _u(rng, 0.015, 0.026)  # 0.1-0.6 kg
    neck_len = _u(rng, 0.010, 0.030)
    neck_r = _u(rng, 0.005, 0.009)
    o = _lying_handle(h)
    handle = Link("handle", "human", [h.solid(o, f"{name} handle")])
    while True:  # a heavy head: heavier than the handle, whatever the draws
        head = Solid("sphere", material, (r,), (neck_len + r, 0.0, r))
        if head.mass > 1.2 * handle.mass:
            break
        r *= 1.05
    neck = _bar(o, (neck_len + 0.3 * r, 0.0, r), 2.0 * neck_r, 2.0 * neck_r, h.material,
                round_=True)
    links = [handle, Link("neck", "robot", [neck]), Link("head", "robot", [head])]
    return links, f"{h.describe()}; {material} ball head {2 * r * 1000:.0f} mm"


def _cup(rng: np.random.Generator, name: str) -> _Built:
    rb = _u(rng, 0.028, 0.042)
    rt = rb * _u(rng, 1.0, 1.2)
    H = _u(rng, 0.07, 0.12)
    wall = _u(rng, 0.002, 0.005)
    base = _u(rng, 0.003, 0.008)
    material = _pick(rng, ("ceramic", "plastic", "glass"))
    cut = H * _u(rng, 0.55, 0.7)
    body = _revolve(_cup_profile(rb, rt, H, wall, base, z_cut=cut), f"{name} body")
    rim = _revolve(_wall_band(rb, rt, H, wall, cut - 0.001), f"{name} rim")
    links = [Link("body", "human", [_mesh(body, material)]),
             Link("rim", "robot", [_mesh(rim, material)])]
    return links, (f"hollow {material} cup {2 * rt * 100:.1f} cm x {H * 100:.1f} cm, "
                   f"{wall * 1000:.1f} mm wall; the person holds the lower body")


def _saucepan(rng: np.random.Generator, name: str) -> _Built:
    R = _u(rng, 0.06, 0.09)
    H = _u(rng, 0.045, 0.09)
    wall = _u(rng, 0.002, 0.004)
    base = _u(rng, 0.003, 0.006)
    material = _pick(rng, ("steel", "aluminium"))
    h = _handle(rng, length=(0.12, 0.20), materials=("wood", "plastic", "steel"))
    drop = _u(rng, 0.004, 0.015)
    pot = _revolve(_cup_profile(R, R, H, wall, base), f"{name} pot")
    z = H - drop - h.thickness / 2.0
    x_end = -R - 0.012
    # the handle's own frame runs from the butt at -length to its neck end at 0: moved so the
    # neck end meets the bracket, it points away from the pot (-x)
    solid = h.solid((x_end, 0.0, z), f"{name} handle")
    bracket = _bar((-R + wall, 0.0, z), (x_end - 0.004, 0.0, z), 0.6 * h.width,
                   min(0.8 * h.thickness, 0.02), material)
    links = [Link("handle", "human", [solid]), Link("bracket", "robot", [bracket]),
             Link("pot", "robot", [_mesh(pot, material)])]
    return links, (f"hollow {material} saucepan {2 * R * 100:.1f} cm x {H * 100:.1f} cm, "
                   f"{wall * 1000:.1f} mm wall; {h.describe()}")


def _magnifier(rng: np.random.Generator, name: str) -> _Built:
    h = _handle(rng, materials=("plastic", "wood"))
    ri = _u(rng, 0.025, 0.05)
    w = _u(rng, 0.004, 0.010)
    th = _u(rng, 0.006, 0.014)
    frame_material = _pick(rng, ("plastic", "steel", "brass"))
    lens = bool(rng.random() < 0.6)
    lens_t = _u(rng, 0.002, 0.005)
    neck_len = _u(rng, 0.01, 0.03)
    inline = bool(rng.random() < 0.5)  # the frame on the handle's middle plane, or the table
    o = _lying_handle(h)
    ro = ri + w
    cx = neck_len + ro
    z0 = max(0.0, h.thickness / 2.0 - th / 2.0) if inline else 0.0
    ring = [(ri, 0.0), (ro, 0.0), (ro, th), (ri, th), (ri, 0.0)]
    frame = _revolve(ring, f"{name} frame", x0=cx, z0=z0)
    neck = _bar(o, (neck_len + 0.5 * w, 0.0, z0 + th / 2.0), 0.35 * h.width + 0.004,
                min(th, h.thickness), frame_material)
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")]),
             Link("neck", "robot", [neck]),
             Link("frame", "robot", [_mesh(frame, frame_material)])]
    if lens:
        links.append(Link("lens", "robot", [Solid("cylinder", "glass", (ri + 0.0005, lens_t),
                                                  (cx, 0.0, z0 + th / 2.0))]))
    return links, (f"{h.describe()}; {frame_material} ring frame {2 * ro * 100:.1f} cm"
                   + (", glass lens" if lens else ", empty"))


def _fork(rng: np.random.Generator, name: str) -> _Built:
    h = _handle(rng, sections=("flat", "flat", "round"))
    n = int(rng.integers(2, 5))
    W = _u(rng, 0.02, 0.035)
    t = _u(rng, 0.002, 0.004)
    tine_len = _u(rng, 0.03, 0.055)
    base_len = _u(rng, 0.010, 0.020)
    neck_len = _u(rng, 0.02, 0.05)
    inline = bool(rng.random() < 0.6)  # the tines on the handle's middle plane, or the table
    o = _lying_handle(h)
    z = h.thickness / 2.0 if inline else t / 2.0
    neck = _bar(o, (neck_len + 0.003, 0.0, z), _u(rng, 0.008, 0.014), max(t, 0.003), "steel")
    x_base = neck_len + base_len / 2.0
    solids = [Solid("box", "steel", (base_len, W, t), (x_base, 0.0, z))]
    tine_w = min(0.004, W / (2 * n - 1))
    pitch = (W - tine_w) / (n - 1)
    for k in range(n):
        y = -W / 2.0 + tine_w / 2.0 + k * pitch
        solids.append(Solid("box", "steel", (tine_len + 0.002, tine_w, t),
                            (neck_len + base_len + tine_len / 2.0 - 0.001, y, z)))
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")]),
             Link("neck", "robot", [neck]), Link("tines", "robot", solids)]
    return links, f"{h.describe()}; {n} steel tines {tine_len * 1000:.0f} mm"


def _key(rng: np.random.Generator, name: str) -> _Built:
    major = _u(rng, 0.015, 0.030)
    minor = _u(rng, 0.003, 0.006)
    material = _pick(rng, ("brass", "steel"))
    shank = (_u(rng, 0.04, 0.08), _u(rng, 0.006, 0.012), _u(rng, 0.003, 0.008))
    bit = (_u(rng, 0.010, 0.020), _u(rng, 0.006, 0.014))
    bow = _torus((-major, 0.0, minor), major, minor, f"{name} bow")
    x0 = -0.5 * minor
    z = shank[2] / 2.0
    shaft = Solid("box", material, (shank[0], shank[1], shank[2]), (x0 + shank[0] / 2.0, 0.0,
                                                                    z))
    teeth = Solid("box", material, (bit[0], bit[1], shank[2]),
                  (x0 + shank[0] - bit[0] / 2.0, -(shank[1] + bit[1]) / 2.0 + 0.001, z))
    links = [Link("bow", "human", [_mesh(bow, material)]),
             Link("shank", "robot", [shaft]), Link("bit", "robot", [teeth])]
    return links, (f"{material} key: a loop bow {2 * (major + minor) * 1000:.0f} mm, shank "
                   f"{shank[0] * 1000:.0f} mm")


def _shears(rng: np.random.Generator, name: str) -> _Built:
    a = _u(rng, 0.014, 0.024)
    aspect = _u(rng, 0.55, 0.8)
    r = _u(rng, 0.0025, 0.004)
    bow_material = _pick(rng, ("plastic", "steel"))
    blade_len = _u(rng, 0.06, 0.12)
    blade_w = _u(rng, 0.012, 0.022)
    blade_t = _u(rng, 0.003, 0.008)
    shank_len = _u(rng, 0.01, 0.025)
    b = aspect * a
    gap = 0.002
    bows, shanks = [], []
    for sign in (1.0, -1.0):
        yc = sign * (b + r + gap / 2.0)
        bows.append(_mesh(_torus((-shank_len - a, yc, r), a, r, f"{name} bow", aspect=aspect),
                          bow_material))
        shanks.append(_bar((-shank_len - 0.5 * r, yc, r), (0.0, 0.0, blade_t / 2.0),
                           2.0 * r, 2.0 * r, bow_material))
    pivot = Solid("cylinder", "steel", (0.006, blade_t + 0.002), (0.004, 0.0, blade_t / 2.0))
    outline = [(0.0, -blade_w / 2.0), (blade_len, -0.001), (blade_len, 0.001),
               (0.0, blade_w / 2.0)]
    blades = _prism(outline, 0.0, blade_t, f"{name} blades")
    links = [Link("bows", "human", [*bows, *shanks]),
             Link("pivot", "robot", [pivot]), Link("blades", "robot", [_mesh(blades, "steel")])]
    return links, (f"shears: two {bow_material} bows {2 * a * 1000:.0f} mm, steel blades "
                   f"{blade_len * 1000:.0f} mm")


def _box(rng: np.random.Generator, name: str) -> _Built:
    size = (_u(rng, 0.10, 0.22), _u(rng, 0.045, 0.065), _u(rng, 0.04, 0.09))
    material = _pick(rng, ("plastic", "wood"))
    wall = _u(rng, 0.002, 0.004) if material == "plastic" else _u(rng, 0.005, 0.010)
    h = _handle(rng, length=(0.08, min(0.20, size[0] - 0.01)), diameter=(0.015, 0.025))
    post_h = _u(rng, 0.015, 0.03)
    z_bar = size[2] + post_h + h.thickness / 2.0
    o = np.array([h.length / 2.0, 0.0, z_bar])
    half = h.length / 2.0 - 0.010
    posts = [_bar((x, 0.0, size[2] - 0.002), (x, 0.0, z_bar), 0.010, 0.010, h.material,
                  round_=True, overlap=0.0) for x in (-half, half)]
    shell = Solid("shell_box", material, size, (0.0, 0.0, size[2] / 2.0), wall=wall)
    links = [Link("handle", "human", [h.solid(o, f"{name} handle"), *posts]),
             Link("box", "robot", [shell])]
    return links, (f"closed hollow {material} box {size[0] * 100:.1f} x {size[1] * 100:.1f} x "
                   f"{size[2] * 100:.1f} cm, {wall * 1000:.0f} mm wall; carry {h.describe()}")


def _bottle(rng: np.random.Generator, name: str) -> _Built:
    rb = _u(rng, 0.025, 0.04)
    hb = _u(rng, 0.10, 0.20)
    waist = _u(rng, 0.0, 0.08)
    hs = _u(rng, 0.015, 0.04)
    rn = _u(rng, 0.009, 0.015)
    hn = _u(rng, 0.015, 0.05)
    cap_r = rn + _u(rng, 0.001, 0.003)
    cap_h = _u(rng, 0.010, 0.022)
    zs = np.linspace(0.0, hb, 16)
    body_profile = [(0.0, 0.0), *[(rb * (1.0 - waist * math.sin(math.pi * z / hb)), z)
                                  for z in zs], (0.0, hb)]
    body = _revolve(body_profile, f"{name} body")
    z0 = hb - 0.001
    ts = np.linspace(0.0, 1.0, 10)
    shoulder = [(rn + (rb - rn) * 0.5 * (1.0 + math.cos(math.pi * s)), z0 + hs * s) for s in ts]
    top = hb + hs + hn
    neck_profile = [(0.0, z0), *shoulder, (rn, top), (0.0, top)]
    neck = _revolve(neck_profile, f"{name} neck")
    cap = Solid("cylinder", "plastic", (cap_r, cap_h), (0.0, 0.0, top - 0.002 + cap_h / 2.0))
    links = [Link("body", "human", [_mesh(body, "filled")]),
             Link("neck", "robot", [_mesh(neck, "filled")]), Link("cap", "robot", [cap])]
    return links, (f"water-filled bottle {2 * rb * 100:.1f} cm x {(top + cap_h) * 100:.1f} cm, "
                   f"neck {2 * rn * 1000:.0f} mm; the person holds the body")


def _mug(rng: np.random.Generator, name: str) -> _Built:
    rb = _u(rng, 0.03, 0.05)
    rt = rb * _u(rng, 1.0, 1.12)
    H = _u(rng, 0.06, 0.12)
    wall = _u(rng, 0.003, 0.006)
    base = _u(rng, 0.004, 0.008)
    material = _pick(rng, ("ceramic", "steel", "plastic"))
    if material == "steel":
        wall = min(wall, 0.0035)
    reach = _u(rng, 0.018, 0.035)
    span = H * _u(rng, 0.45, 0.75)
    centre = H * _u(rng, 0.45, 0.6)
    t_in = _u(rng, 0.005, 0.009)  # in the handle's plane
    t_y = _u(rng, 0.008, 0.016)
    body = _revolve(_cup_profile(rb, rt, H, wall, base), f"{name} body")
    z_lo = max(centre - span / 2.0, 0.6 * t_in + base)
    z_hi = min(centre + span / 2.0, H - 0.6 * t_in)
    zc, b = (z_lo + z_hi) / 2.0, (z_hi - z_lo) / 2.0

    def wall_x(z: float) -> float:
        return rb + (rt - rb) * z / H - wall / 2.0

    th = np.linspace(0.0, math.pi, 25)
    path = np.stack([[wall_x(zc - b * math.cos(a)) + (reach + wall / 2.0) * math.sin(a), 0.0,
                      zc - b * math.cos(a)] for a in th])
    handle = _sweep(path, np.full(len(th), t_in / 2.0), np.full(len(th), t_y / 2.0),
                    _section("round"), (0.0, 1.0, 0.0), f"{name} handle")
    links = [Link("handle", "human", [_mesh(handle, material)]),
             Link("body", "robot", [_mesh(body, material)])]
    return links, (f"hollow {material} mug {2 * rt * 100:.1f} cm x {H * 100:.1f} cm, "
                   f"{wall * 1000:.1f} mm wall, side handle {reach * 1000:.0f} mm out")


def _head(rng: np.random.Generator, kind: str, x0: float, direction: float,
          material: str) -> tuple[Solid, str]:
    """A head starting at x0 and extending along ``direction`` (+1 or -1), on the table."""
    if kind == "ball":
        r = _u(rng, 0.010, 0.020)
        return Solid("sphere", material, (r,), (x0 + direction * r, 0.0, r)), \
            f"{material} ball {2 * r * 1000:.0f} mm"
    if kind == "block":
        s = (_u(rng, 0.015, 0.035), _u(rng, 0.015, 0.035), _u(rng, 0.015, 0.030))
        return Solid("box", material, s, (x0 + direction * s[0] / 2.0, 0.0, s[2] / 2.0)), \
            f"{material} block {s[0] * 1000:.0f} x {s[1] * 1000:.0f} x {s[2] * 1000:.0f} mm"
    if kind == "disc":
        r, t = _u(rng, 0.015, 0.035), _u(rng, 0.005, 0.015)
        return Solid("cylinder", material, (r, t), (x0 + direction * r, 0.0, t / 2.0)), \
            f"{material} disc {2 * r * 1000:.0f} mm"
    s = (_u(rng, 0.03, 0.07), _u(rng, 0.02, 0.05), _u(rng, 0.002, 0.008))
    return Solid("box", material, s, (x0 + direction * s[0] / 2.0, 0.0, s[2] / 2.0)), \
        f"{material} blade {s[0] * 1000:.0f} x {s[1] * 1000:.0f} mm"


def _double_ended(rng: np.random.Generator, name: str) -> _Built:
    h = _handle(rng, length=(0.08, 0.16), sections=("flat", "flat", "round"))
    o = _lying_handle(h) + [h.length / 2.0, 0.0, 0.0]  # the handle's middle at x = 0
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")])]
    handle_mass = links[0].mass
    words: list[str] = []
    kinds: list[str] = []
    for end, direction in (("a", 1.0), ("b", -1.0)):
        # never a ball at both ends: a dumbbell rolls on the table for ever
        kind = _pick(rng, ("block", "disc", "blade") if "ball" in kinds
                     else ("ball", "block", "disc", "blade"))
        kinds.append(kind)
        material = _pick(rng, ("steel", "brass", "steel"))
        neck_len = _u(rng, 0.008, 0.03)
        x_end = direction * h.length / 2.0
        x0 = x_end + direction * neck_len
        head, word = _head(rng, kind, x0, direction, material)
        while head.mass < 0.6 * handle_mass:  # heavy heads: together heavier than the handle
            head = Solid(head.shape, head.material, tuple(v * 1.05 for v in head.size),
                         (x0 + (head.xyz[0] - x0) * 1.05, 0.0, head.xyz[2] * 1.05))
        z_head = head.xyz[2]
        neck = _bar((x_end, 0.0, h.thickness / 2.0),
                    (x0 + direction * 0.003, 0.0, min(z_head, h.thickness / 2.0 + 0.02)),
                    0.4 * h.width + 0.003, 0.4 * h.thickness + 0.003, "steel")
        links += [Link(f"neck_{end}", "robot", [neck]), Link(f"head_{end}", "robot", [head])]
        words.append(word)
    return links, f"{h.describe()}; heads: {words[0]} and {words[1]}"


_FAMILY_BUILDERS: dict[str, Callable[[np.random.Generator, str], _Built]] = {
    "spatula": _spatula,
    "knife": _knife,
    "paddle": _paddle,
    "lid": _lid,
    "mallet": _mallet,
    "cup": _cup,
    "saucepan": _saucepan,
    "magnifier": _magnifier,
    "fork": _fork,
    "key": _key,
    "shears": _shears,
    "box": _box,
    "bottle": _bottle,
    "mug": _mug,
    "double_ended": _double_ended,
}

FAMILIES: tuple[str, ...] = tuple(_FAMILY_BUILDERS)
HEAVY_HEAD_FAMILIES: dict[str, tuple[str, ...]] = {
    # family: the head links that together outweigh the handle by construction
    "mallet": ("head",),
    "double_ended": ("head_a", "head_b"),
}


def parse_families(text: str | None) -> tuple[str, ...]:
    """``"mug, cup"`` -> ("mug", "cup") in `FAMILIES` order; None or empty: all of them.

    Raises
    ------
    ValueError
        For a name that is no family (the message lists them).
    """
    if text is None or not text.strip():
        return FAMILIES
    names = {n.strip().lower().replace("-", "_").replace(" ", "_")
             for n in text.split(",") if n.strip()}
    unknown = sorted(names - set(FAMILIES))
    if unknown:
        raise ValueError(f"unknown famil{'y' if len(unknown) == 1 else 'ies'} "
                         f"{', '.join(unknown)}; known: {', '.join(FAMILIES)}")
    return tuple(f for f in FAMILIES if f in names)


def family_of(seed: int, families: Sequence[str] = FAMILIES) -> str:
    """The family object ``seed`` is drawn from: ``families[seed % len(families)]``."""
    return families[int(seed) % len(families)]


def generate_object(seed: int, families: Sequence[str] = FAMILIES) -> GeneratedObject:
    """The object of ``seed`` (meshes in memory; nothing written)."""
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    family = family_of(seed, families)
    rng = np.random.default_rng(int(seed))
    name = f"{family}_{seed}"
    links, words = _FAMILY_BUILDERS[family](rng, name)
    obj = GeneratedObject(family, int(seed), links, "")
    obj.description = (f"{family} (generated, seed {seed}): {words}; {obj.mass * 1000:.0f} g")
    return obj


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _f(values: Vec) -> str:
    return " ".join(f"{float(v) + 0.0:.9g}" for v in values)


def _principal(inertia: np.ndarray) -> tuple[tuple[float, float, float], np.ndarray]:
    """(rpy of the principal axes, their moments): the axes matched to x, y, z as closely as
    they go, so a nearly diagonal tensor keeps rpy near zero."""
    trace = float(np.trace(inertia))
    off = abs(inertia[0, 1]) + abs(inertia[0, 2]) + abs(inertia[1, 2])
    if off <= 1e-12 * trace:
        return (0.0, 0.0, 0.0), np.diag(inertia).copy()
    moments, vectors = np.linalg.eigh(inertia)
    order = []
    for axis in range(3):  # the eigenvector with the largest component on each axis
        ranked = np.argsort(-np.abs(vectors[axis]))
        order.append(next(int(k) for k in ranked if int(k) not in order))
    R = vectors[:, order]
    for axis in range(3):
        if R[axis, axis] < 0.0:
            R[:, axis] = -R[:, axis]
    if np.linalg.det(R) < 0.0:
        R[:, 2] = -R[:, 2]
    return _rpy(R), moments[order]


def _geometry(solid: Solid, mesh_file: str | None) -> str:
    if solid.shape in ("box", "shell_box"):
        return f'<box size="{_f(solid.size)}"/>'
    if solid.shape == "cylinder":
        return f'<cylinder radius="{solid.size[0]:.9g}" length="{solid.size[1]:.9g}"/>'
    if solid.shape == "sphere":
        return f'<sphere radius="{solid.size[0]:.9g}"/>'
    return f"<mesh filename={quoteattr(str(mesh_file))}/>"


def _vhacd(mesh: Any, target: Path, what: str) -> None:
    """pybullet's V-HACD convex decomposition of ``mesh`` into the OBJ ``target``.

    V-HACD voxelises with at least 64 voxels across the mesh's thinnest extent, so a flat lid
    or a long handle would take millions of voxels (minutes). The mesh is stretched to a
    cube-like box first and the hulls squeezed back: a linear map keeps convex hulls convex.
    """
    import pybullet as p

    from executive.sim import quiet_stdout

    extents = np.asarray(mesh.extents, dtype=float)
    scale = np.clip(extents.max() / np.maximum(extents, 1e-9), 1.0, 16.0)
    stretched = mesh.copy()
    stretched.vertices = np.asarray(mesh.vertices) * scale
    with tempfile.TemporaryDirectory(prefix="handover-vhacd-") as tmp:
        source, out = Path(tmp) / "in.obj", Path(tmp) / "out.obj"
        source.write_text(_mesh_text(stretched))
        with quiet_stdout():
            client = p.connect(p.DIRECT)
            try:
                p.vhacd(str(source), str(out), str(Path(tmp) / "log.txt"),
                        resolution=_VHACD_RESOLUTION, planeDownsampling=8,
                        convexhullDownsampling=8, physicsClientId=client)
            finally:
                p.disconnect(client)
        lines = []
        try:
            text = out.read_text()
        except OSError:
            text = ""
        for line in text.splitlines():
            if line.startswith("v "):
                v = np.asarray([float(x) for x in line.split()[1:4]]) / scale
                line = "v " + " ".join(f"{x + 0.0:.6f}" for x in v)
            lines.append(line)
    if not any(line.startswith("f ") for line in lines):
        raise GeneratorError(f"{what}: V-HACD wrote no convex decomposition")
    target.write_text("\n".join(lines) + "\n")


def _mesh_text(mesh: Any) -> str:
    trimesh = _trimesh()
    return str(trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False,
                                               include_texture=False, digits=6, header=None))


def write_object(obj: GeneratedObject, folder: Path) -> list[Path]:
    """Write ``obj``'s URDF, JSON and meshes into ``folder``; returns the files written."""
    folder = Path(folder)
    meshes = folder / "meshes"
    written: list[Path] = []
    chunks = ['<?xml version="1.0"?>\n',
              f"<!-- {obj.name}: generated by executive/sim/generator.py (seed {obj.seed}) -->\n",
              f"<robot name={quoteattr(obj.name)}>\n"]
    for link in obj.links:
        mass, com, inertia = link.mass_properties()
        rpy, moments = _principal(inertia)
        colour = MATERIALS[link.solids[0].material][1]
        chunks += [f"  <link name={quoteattr(link.name)}>\n",
                   "    <inertial>\n",
                   f'      <origin xyz="{_f(com)}" rpy="{_f(rpy)}"/>\n',
                   f'      <mass value="{mass:.9g}"/>\n',
                   f'      <inertia ixx="{moments[0]:.9g}" ixy="0" ixz="0" '
                   f'iyy="{moments[1]:.9g}" iyz="0" izz="{moments[2]:.9g}"/>\n',
                   "    </inertial>\n"]
        for k, solid in enumerate(link.solids):
            visual_file = collision_file = None
            if solid.shape == "mesh":
                meshes.mkdir(parents=True, exist_ok=True)
                stem = f"{obj.name}_{link.name}_{k}"
                visual = meshes / f"{stem}.obj"
                visual.write_text(_mesh_text(solid.mesh))
                written.append(visual)
                visual_file = collision_file = f"meshes/{visual.name}"
                if not solid.mesh.is_convex:
                    decomposed = meshes / f"{stem}_vhacd.obj"
                    _vhacd(solid.mesh, decomposed, f"{obj.name} link {link.name!r}")
                    written.append(decomposed)
                    collision_file = f"meshes/{decomposed.name}"
            origin = f'<origin xyz="{_f(solid.xyz)}" rpy="{_f(solid.rpy)}"/>'
            colour = MATERIALS[solid.material][1]
            chunks += ["    <visual>\n", f"      {origin}\n",
                       f"      <geometry>{_geometry(solid, visual_file)}</geometry>\n",
                       f"      <material name={quoteattr(solid.material)}>"
                       f'<color rgba="{_f(colour)}"/></material>\n',
                       "    </visual>\n",
                       "    <collision>\n", f"      {origin}\n",
                       f"      <geometry>{_geometry(solid, collision_file)}</geometry>\n",
                       "    </collision>\n"]
        chunks.append("  </link>\n")
    base = obj.links[0].name
    for link in obj.links[1:]:
        chunks += [f"  <joint name={quoteattr(base + '_to_' + link.name)} type=\"fixed\">\n",
                   f"    <parent link={quoteattr(base)}/>\n",
                   f"    <child link={quoteattr(link.name)}/>\n",
                   '    <origin xyz="0 0 0" rpy="0 0 0"/>\n',
                   "  </joint>\n"]
    chunks.append("</robot>\n")
    urdf = folder / f"{obj.name}.urdf"
    urdf.write_text("".join(chunks))
    spec = folder / f"{obj.name}.json"
    spec.write_text(json.dumps({"category": obj.family, "human": {"links": obj.human_links},
                                "description": obj.description}, indent=2) + "\n")
    return [urdf, spec, *written]


def generate_set(folder: Path | str, n: int, seed: int,
                 families: Sequence[str] = FAMILIES,
                 progress: Callable[[GeneratedObject, int], None] | None = None,
                 ) -> list[GeneratedObject]:
    """Write ``n`` objects, seeds ``seed`` .. ``seed + n - 1``, into ``folder`` (created; it
    must not hold an object set already).

    Raises
    ------
    ValueError
        For n < 1, a negative seed, an empty or unknown family list, or a folder that already
        holds object descriptions (``*.json``).
    GeneratorError
        When an object cannot be built or written.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    families = tuple(families)
    if not families or any(f not in _FAMILY_BUILDERS for f in families):
        raise ValueError(f"families must be some of {', '.join(FAMILIES)}, got {families}")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder} is not a folder")
    if folder.is_dir() and any(folder.glob("*.json")):
        raise ValueError(f"{folder} already holds object descriptions: give a new or empty "
                         "folder")
    folder.mkdir(parents=True, exist_ok=True)
    made = []
    for i in range(int(n)):
        obj = generate_object(int(seed) + i, families)
        write_object(obj, folder)
        made.append(obj)
        if progress is not None:
            progress(obj, i)
    return made
