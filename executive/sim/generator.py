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
primitive, outer less inner for the hollow box) times its material's density
(`gen_model.MATERIALS`: wood 700, plastic 1100, steel 7850 kg/m^3 ...), each link's inertia
the sum of its solids' about the link's centre of mass, written in its principal axes (the
``<inertial>`` origin's rpy), so pybullet reads the whole tensor.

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
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from executive.sim.gen_families import FAMILIES, FAMILY_BUILDERS, family_of
from executive.sim.gen_meshes import GeneratorError, trimesh_module
from executive.sim.gen_model import MATERIALS, GeneratedObject, Solid, Vec, rpy_of

__all__ = [
    "TUNING_SEEDS",
    "generate_object",
    "generate_set",
    "write_object",
]

TUNING_SEEDS = 1000
"""Seeds below this are for tuning the generator; report figures on seeds >= this."""

_VHACD_RESOLUTION = 100_000  # voxels; V-HACD's grid is at least 64 per side below ~200k


def generate_object(seed: int, families: Sequence[str] = FAMILIES) -> GeneratedObject:
    """The object of ``seed`` (meshes in memory; nothing written)."""
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    family = family_of(seed, families)
    rng = np.random.default_rng(int(seed))
    name = f"{family}_{seed}"
    links, words = FAMILY_BUILDERS[family](rng, name)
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
    return rpy_of(R), moments[order]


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
    from executive.sim import quiet_stdout
    from executive.sim.bullet import pybullet as p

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
    trimesh = trimesh_module()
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
    if not families or any(f not in FAMILY_BUILDERS for f in families):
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
