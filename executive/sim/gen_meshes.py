"""Watertight meshes made with trimesh: revolved profiles, sweeps, prisms and loops.

Every mesh is a closed volume with outward faces, its vertices rounded to the micrometre the
OBJ files keep; `GeneratorError` where it is not, or where trimesh is not installed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "GeneratorError",
    "cup_profile",
    "prism",
    "revolve",
    "sweep",
    "torus",
    "trimesh_module",
    "unit_section",
    "wall_band",
]

_SECTIONS = 48  # around a revolved body
_RING = 20  # points around a swept section


class GeneratorError(RuntimeError):
    """A generated object could not be built or written (a mesh that is not a volume, V-HACD
    that wrote nothing); the message names the object."""


def trimesh_module() -> Any:
    try:
        import trimesh
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise GeneratorError("the object generator needs trimesh (pip install 'trimesh>=4,<6', "
                             "or the cgn extra)") from exc
    return trimesh


def _finish(vertices: np.ndarray, faces: np.ndarray, what: str) -> Any:
    """A watertight trimesh with outward faces, vertices rounded to the micrometre the OBJ
    files keep (so the mass computed here is the mass of the file)."""
    trimesh = trimesh_module()
    mesh = trimesh.Trimesh(np.round(np.asarray(vertices, dtype=float), 6) + 0.0,
                           np.asarray(faces, dtype=np.int64), process=True)
    if mesh.volume < 0.0:
        mesh.invert()
    if not (mesh.is_watertight and mesh.is_volume and mesh.volume > 0.0):
        raise GeneratorError(f"{what}: the mesh is not a closed volume")
    return mesh


def revolve(profile: Sequence[Sequence[float]], what: str, z0: float = 0.0,
            x0: float = 0.0) -> Any:
    """Revolve a (r, z) profile about the vertical through (x0, 0); a profile that starts and
    ends on the axis makes a solid, a closed one (first point = last) a ring."""
    trimesh = trimesh_module()
    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=float), sections=_SECTIONS)
    v = np.asarray(mesh.vertices) + [x0, 0.0, z0]
    return _finish(v, mesh.faces, what)


def unit_section(kind: str, n: int = _RING) -> np.ndarray:
    """(n, 2) unit section: a circle, or a rounded rectangle (superellipse) for ``flat``."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    if kind == "round":
        return np.stack([c, s], axis=1)
    e = 0.5  # |x|^4 + |y|^4 = 1
    return np.stack([np.sign(c) * np.abs(c) ** e, np.sign(s) * np.abs(s) ** e], axis=1)


def sweep(centres: np.ndarray, half_w: np.ndarray, half_h: np.ndarray, section: np.ndarray,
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


def prism(outline: Sequence[Sequence[float]], z0: float, z1: float, what: str) -> Any:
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


def torus(centre: Sequence[float], major: float, minor: float, what: str,
          aspect: float = 1.0) -> Any:
    """A ring lying flat (axis vertical) at ``centre``: a torus, or an oval loop (``aspect``:
    the y semi-axis over the x one) swept with a round section."""
    t = np.linspace(0.0, 2.0 * math.pi, 40, endpoint=False)
    path = np.stack([major * np.cos(t), aspect * major * np.sin(t), np.zeros_like(t)], axis=1)
    path += np.asarray(centre, dtype=float)
    r = np.full(len(t), minor)
    return sweep(path, r, r, unit_section("round", 16), (0.0, 0.0, 1.0), what, closed=True)


def cup_profile(r_bottom: float, r_top: float, height: float, wall: float, base: float,
                z_cut: float | None = None) -> list[tuple[float, float]]:
    """(r, z) of a hollow cup's base and wall up to ``z_cut`` (default: the rim), from the
    axis at the bottom back to the axis on the inside."""
    top = height if z_cut is None else z_cut

    def r_at(z: float) -> float:
        return r_bottom + (r_top - r_bottom) * z / height

    return [(0.0, 0.0), (r_bottom, 0.0), (r_at(top), top), (r_at(top) - wall, top),
            (r_at(base) - wall, base), (0.0, base)]


def wall_band(r_bottom: float, r_top: float, height: float, wall: float,
              z0: float) -> list[tuple[float, float]]:
    """Closed (r, z) profile of a cup's wall from z0 to the rim (a ring)."""
    def r_at(z: float) -> float:
        return r_bottom + (r_top - r_bottom) * z / height

    pts = [(r_at(z0) - wall, z0), (r_at(z0), z0), (r_top, height), (r_top - wall, height)]
    return [*pts, pts[0]]
