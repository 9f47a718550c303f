"""External object sets: objects the built-in library never made, loaded from a folder.

Format
------
A folder holds, for each object, one URDF and one JSON file beside it with the same stem::

    my_objects/
        red_cup.urdf          any URDF pybullet loads (primitives or meshes)
        red_cup.json          {"category": "mug", "human": {"links": ["handle"]}}
        long_spatula.urdf
        long_spatula.json     {"category": "spatula",
                               "human": {"box": {"center": [0.07, 0.0, 0.01],
                                                 "size": [0.12, 0.04, 0.03]}}}
        meshes/spatula.obj    meshes, by paths relative to the URDF

The JSON object's keys:

``category`` (required)
    What an operator asks for ("mug", "frying pan"); letters, digits, spaces, ``_`` and ``-``,
    normalised like the library's names ("Frying pan" -> ``frying_pan``). It is also the words
    a VLM is asked about. The objects of one category are its instances, in file-name order.
``human`` (required)
    The part a person holds, one of:

    * ``{"links": [names]}``: these URDF links (at least one, not all of them);
    * ``{"box": {"center": [x, y, z], "size": [sx, sy, sz]}}``: the part of the object's
      surface inside this box, given in the URDF base link's frame (m; ``size`` full extents),
      for single-mesh objects whose handle is no link of its own.
``urdf`` (optional)
    The URDF's file name in the folder; default ``<stem>.urdf``.
``resting_rpy`` (optional)
    Roll, pitch, yaw (rad) of the base link in the pose the object is dropped in; default
    ``[0, 0, 0]``. The object is dropped in that pose, turned about the vertical by the
    scene's seeded yaw, with its lowest point 2 mm above the table, and kept in the pose it
    comes to rest in (a tool whose natural rest is tilted tilts).
``description`` (optional)
    Free text, shown by ``handover objects --objects DIR``.

Everything is checked when the folder is loaded (`load_object_set`): unknown or missing keys,
wrong types, links the URDF does not have, a box that is not a box, a URDF that does not parse
or names a mesh file that is not there (``package://`` paths are refused: a set must carry its
own meshes). Every file a set names (descriptions, URDFs, meshes, textures) must resolve,
symlinks followed, to a path inside the set's folder: a set cannot make pybullet open a file
elsewhere on the machine. Every link needs an ``<inertial>`` with a finite mass in
(0, 50] kg and a finite, positive-definite inertia whose moments satisfy the triangle
inequality; every ``<origin>`` is finite, within 2 m and 2 pi rad; every box size, cylinder
or capsule radius and length, sphere radius and mesh scale is finite, > 0 and at most 2 (m).
Each error names the file and the field (and the link or joint). `check_physics` (and
`settle_objects`, which also reports each object's settled tilt and settling time) loads
every object into a pybullet world and lets it come to rest on a table, which catches a URDF
pybullet refuses and an object that never comes to rest within 3 s, leaves the table or
explodes.

One module over 500 lines: one file format, loaded and refused field by field; every
check names the file, the link and the field, and they belong beside the format they check.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from perception.types import FloatArray

__all__ = [
    "ExternalObject",
    "HumanBox",
    "ObjectSet",
    "ObjectSetError",
    "SettleResult",
    "check_physics",
    "load_object_set",
    "normalise_category",
    "settle_objects",
]

_KEYS = {"category", "human", "urdf", "resting_rpy", "description"}
_CATEGORY = re.compile(r"^[a-z0-9][a-z0-9_]*$")
MAX_EXTENT = 1.0  # m, a hand-held object fits in a 1 m box; larger means a unit mistake
# URDF bounds: generous for anything a person is handed, tight enough to catch unit mistakes
# (grams for kilograms, millimetres for metres) before pybullet turns them into a bad session.
MAX_MASS = 50.0  # kg
MAX_SIZE = 2.0  # m, a box side, a radius or length, a mesh scale
MAX_OFFSET = 2.0  # m, the length of any <origin xyz>
MAX_ANGLE = 2.0 * math.pi + 1e-3  # rad, each <origin rpy> angle
_TRIANGLE_TOL = 1e-6  # relative to the trace: principal moments from text round


class ObjectSetError(ValueError):
    """An object set folder or one of its files is malformed; the message names which."""


def normalise_category(name: str) -> str:
    """``"Frying pan"`` / ``"frying-pan"`` -> ``"frying_pan"`` (as the library does)."""
    return name.strip().lower().replace("-", "_").replace(" ", "_")


@dataclass(frozen=True)
class HumanBox:
    """The part of an object a person holds, as a box in the URDF base link's frame.

    Attributes
    ----------
    center : (3,) m
    size : (3,) m, full extents
    """

    center: tuple[float, float, float]
    size: tuple[float, float, float]

    def contains(self, points_link: FloatArray) -> np.ndarray:
        """(N,) bool: which of the (N, 3) points, base link frame, m, lie inside the box."""
        half = np.asarray(self.size) / 2.0
        return np.all(np.abs(np.asarray(points_link) - np.asarray(self.center)) <= half, axis=1)


@dataclass(frozen=True)
class ExternalObject:
    """One validated object of a set.

    Attributes
    ----------
    name : the JSON file's stem
    category : normalised category name
    urdf : absolute path of the URDF
    links : every link name of the URDF, the base link first
    human_links : links a person holds (empty when ``human_box`` is given)
    human_box : the held part as a box in the base link frame, or None
    resting_rpy : rad
    description : free text
    """

    name: str
    category: str
    urdf: Path
    links: tuple[str, ...]
    human_links: tuple[str, ...] = ()
    human_box: HumanBox | None = None
    resting_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    description: str = ""

    @property
    def human_part(self) -> str:
        """A short description of the part a person holds."""
        if self.human_box is not None:
            return f"box at {list(self.human_box.center)} m"
        return ", ".join(self.human_links)


@dataclass(frozen=True)
class ObjectSet:
    """A loaded folder of objects, grouped by category (instances in file-name order)."""

    folder: Path
    objects: tuple[ExternalObject, ...]
    warnings: tuple[str, ...] = field(default=())

    @property
    def categories(self) -> tuple[str, ...]:
        """Categories in order of first appearance (file-name order)."""
        return tuple(dict.fromkeys(o.category for o in self.objects))

    def instances(self, category: str) -> tuple[ExternalObject, ...]:
        key = normalise_category(category)
        return tuple(o for o in self.objects if o.category == key)

    def get(self, category: str, instance: int = 0) -> ExternalObject:
        """The ``instance``-th object of ``category``.

        Raises
        ------
        ObjectSetError
            For a category the set does not have, or an instance out of range.
        """
        found = self.instances(category)
        if not found:
            raise ObjectSetError(
                f"{self.folder}: no object of category {category!r}; it has "
                f"{', '.join(self.categories)}")
        if isinstance(instance, bool) or not 0 <= int(instance) < len(found):
            raise ObjectSetError(
                f"{self.folder}: category {category!r} has {len(found)} instance(s) "
                f"(0..{len(found) - 1}); got instance {instance}")
        return found[int(instance)]


def _fail(path: Path, what: str) -> ObjectSetError:
    return ObjectSetError(f"{path}: {what}")


def _vector(path: Path, key: str, value: object, positive: bool = False) -> tuple[float, ...]:
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise _fail(path, f"{key} must be a list of 3 numbers, got {value!r}")
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in out):
        raise _fail(path, f"{key} must be finite, got {value!r}")
    if positive and not all(v > 0.0 for v in out):
        raise _fail(path, f"{key} must be positive, got {value!r}")
    return out


def _resolve(target: Path, file: Path, what: str) -> Path:
    """``target`` with symlinks followed; a loop or an unreadable path names ``file``."""
    try:
        return target.resolve()
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop
        raise _fail(file, f"{what} cannot be resolved ({exc})") from None


def _outside(target: Path, folder: Path, file: Path, what: str) -> Path | None:
    """``target`` resolved (symlinks followed) when that lies outside ``folder``, else None."""
    resolved = _resolve(target, file, what)
    return None if resolved.is_relative_to(folder) else resolved


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except OSError:  # a name too long, say: not a file the set can use either
        return False


def _urdf_links(urdf: Path, folder: Path) -> tuple[str, ...]:
    """Link names, base (the link no joint has as child) first.

    Also checks that every file the URDF names exists and lies inside ``folder`` (the set's
    resolved folder) and that every number pybullet reads is physically sensible.
    """
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise _fail(urdf, f"not valid XML ({exc})") from None
    except OSError as exc:
        raise _fail(urdf, f"cannot be read ({exc.strerror})") from None
    if root.tag != "robot":
        raise _fail(urdf, f"the root element must be <robot>, got <{root.tag}>")
    links = [str(link.get("name", "")) for link in root.findall("link")]
    if not links or not all(links):
        raise _fail(urdf, "needs at least one <link>, each with a name")
    if len(set(links)) != len(links):
        raise _fail(urdf, "link names must be unique")
    children = {str(c.get("link")) for c in root.findall("joint/child")}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise _fail(urdf, f"needs exactly one root link, found {roots}")
    for joint in root.findall("joint"):
        if joint.get("type") != "fixed":
            raise _fail(urdf, f"joint {joint.get('name')!r} is {joint.get('type')!r}: an object "
                              "must be rigid (fixed joints only)")
    _check_files(urdf, root, folder)
    _check_numbers(urdf, root)
    return (roots[0], *[name for name in links if name != roots[0]])


def _check_files(urdf: Path, root: ET.Element, folder: Path) -> None:
    """Every ``filename`` (meshes, textures) must name a file inside the set's folder."""
    parents = {child: parent for parent in root.iter() for child in parent}
    for element in root.iter():
        name = element.get("filename")
        if name is None:
            continue
        owner = element
        while owner in parents and owner.tag != "link":
            owner = parents[owner]
        where = f"link {owner.get('name')!r} " if owner.tag == "link" else ""
        what = "mesh" if element.tag == "mesh" else element.tag
        if name.startswith("package://"):
            raise _fail(urdf, f"{where}{what} {name!r}: package:// paths are not supported; "
                              "give a path relative to the URDF")
        target = Path(name.removeprefix("file://"))
        if not target.is_absolute():
            target = urdf.parent / target
        resolved = _outside(target, folder, urdf, f"{where}{what} {name!r}")
        if resolved is not None:
            raise _fail(urdf, f"{where}{what} {name!r} resolves to {resolved}, outside the "
                              f"set's folder {folder}")
        if element.tag == "mesh" and not _is_file(target):
            raise _fail(urdf, f"{where}mesh file {name!r} does not exist")


def _number(urdf: Path, where: str, text: str | None) -> float:
    """One finite number from an attribute; ``where`` names the link/joint and field."""
    if text is None:
        raise _fail(urdf, f"{where} is missing")
    try:
        if "_" in text:  # float() takes "1_000"; pybullet's URDF reader does not
            raise ValueError(text)
        value = float(text)
    except ValueError:
        raise _fail(urdf, f"{where} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise _fail(urdf, f"{where} must be finite, got {text!r}")
    return value


def _numbers(urdf: Path, where: str, text: str | None, count: int = 3) -> tuple[float, ...]:
    """``count`` finite numbers from a space-separated attribute."""
    if text is None:
        raise _fail(urdf, f"{where} is missing")
    parts = text.split()
    if len(parts) != count:
        raise _fail(urdf, f"{where} must be {count} numbers, got {text!r}")
    return tuple(_number(urdf, where, part) for part in parts)


def _check_origin(urdf: Path, owner: str, element: ET.Element | None) -> None:
    origin = None if element is None else element.find("origin")
    if origin is None:
        return
    xyz = _numbers(urdf, f"{owner} origin xyz", origin.get("xyz", "0 0 0"))
    if math.hypot(*xyz) > MAX_OFFSET:
        raise _fail(urdf, f"{owner} origin xyz {origin.get('xyz')!r} is farther than "
                          f"{MAX_OFFSET} m: give metres")
    rpy = _numbers(urdf, f"{owner} origin rpy", origin.get("rpy", "0 0 0"))
    if max(abs(a) for a in rpy) > MAX_ANGLE:
        raise _fail(urdf, f"{owner} origin rpy {origin.get('rpy')!r} is beyond 2 pi: give "
                          "radians")


def _check_size(urdf: Path, where: str, values: tuple[float, ...], unit: str = " m") -> None:
    if not all(0.0 < v <= MAX_SIZE for v in values):
        shown = " ".join(f"{v:g}" for v in values)
        raise _fail(urdf, f"{where} must be > 0 and at most {MAX_SIZE}{unit}, got {shown!r}")


def _check_geometry(urdf: Path, owner: str, geometry: ET.Element | None) -> None:
    if geometry is None:
        return
    for shape in geometry:
        where = f"{owner} {shape.tag}"
        if shape.tag == "box":
            _check_size(urdf, f"{where} size", _numbers(urdf, f"{where} size",
                                                        shape.get("size")))
        elif shape.tag in ("cylinder", "capsule"):
            for key in ("radius", "length"):
                value = _number(urdf, f"{where} {key}", shape.get(key))
                _check_size(urdf, f"{where} {key}", (value,))
        elif shape.tag == "sphere":
            value = _number(urdf, f"{where} radius", shape.get("radius"))
            _check_size(urdf, f"{where} radius", (value,))
        elif shape.tag == "mesh" and shape.get("scale") is not None:
            _check_size(urdf, f"{where} scale", _numbers(urdf, f"{where} scale",
                                                         shape.get("scale")), unit="")


def _check_inertial(urdf: Path, owner: str, inertial: ET.Element | None) -> None:
    # pybullet gives a link without <inertial> 1 kg and a 1 kg m^2 inertia: wrong for any
    # object a person is handed, so every link must say what it weighs
    if inertial is None:
        raise _fail(urdf, f"{owner} has no <inertial> (mass and inertia)")
    mass_element = inertial.find("mass")
    mass = _number(urdf, f"{owner} inertial mass value",
                   None if mass_element is None else mass_element.get("value"))
    if not 0.0 < mass <= MAX_MASS:
        raise _fail(urdf, f"{owner} inertial mass value must be > 0 and at most {MAX_MASS} kg, "
                          f"got {mass:g}")
    inertia_element = inertial.find("inertia")
    if inertia_element is None:
        raise _fail(urdf, f"{owner} inertial has no <inertia>")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    i = {k: _number(urdf, f"{owner} inertia {k}", inertia_element.get(k)) for k in keys}
    matrix = np.array([[i["ixx"], i["ixy"], i["ixz"]],
                       [i["ixy"], i["iyy"], i["iyz"]],
                       [i["ixz"], i["iyz"], i["izz"]]])
    moments = np.linalg.eigvalsh(matrix)
    if not moments[0] > 0.0:
        raise _fail(urdf, f"{owner} inertia is not positive-definite (principal moments "
                          f"{', '.join(f'{m:.3g}' for m in moments)})")
    trace = float(moments.sum())
    for a, b, c in (("ixx", "iyy", "izz"), ("iyy", "izz", "ixx"), ("izz", "ixx", "iyy")):
        if i[a] + i[b] < i[c] - _TRIANGLE_TOL * trace:
            raise _fail(urdf, f"{owner} inertia {a} + {b} < {c} ({i[a]:g} + {i[b]:g} < "
                              f"{i[c]:g}): no rigid body has it")
    # the diagonal can pass in a rotated frame while the principal moments do not
    if moments[2] - moments[0] - moments[1] > _TRIANGLE_TOL * trace:
        raise _fail(urdf, f"{owner} inertia principal moments "
                          f"{', '.join(f'{m:.3g}' for m in moments)} break the triangle "
                          "inequality: no rigid body has them")
    _check_origin(urdf, f"{owner} inertial", inertial)


def _check_numbers(urdf: Path, root: ET.Element) -> None:
    """Each link's inertial, visual and collision numbers and each joint's origin."""
    for link in root.findall("link"):
        owner = f"link {link.get('name')!r}"
        _check_inertial(urdf, owner, link.find("inertial"))
        for kind in ("visual", "collision"):
            for element in link.findall(kind):
                _check_origin(urdf, f"{owner} {kind}", element)
                _check_geometry(urdf, f"{owner} {kind}", element.find("geometry"))
    for joint in root.findall("joint"):
        _check_origin(urdf, f"joint {joint.get('name')!r}", joint)


def _read_json(spec_path: Path) -> object:
    """The description's JSON within executive/safe_load's bounds (size, nesting, numbers; a
    folder named ``*.json`` refused)."""
    from executive.safe_load import ConfigFileError, load_data

    try:
        return load_data(spec_path, fmt="json", what="object description")
    except ConfigFileError as exc:
        raise ObjectSetError(str(exc)) from None


def _load_one(spec_path: Path) -> ExternalObject:
    data = _read_json(spec_path)
    if not isinstance(data, dict):
        raise _fail(spec_path, f"must hold a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise _fail(spec_path, f"unknown key(s) {unknown}; known: {sorted(_KEYS)}")
    category = data.get("category")
    if not isinstance(category, str) or not _CATEGORY.match(normalise_category(category)):
        raise _fail(spec_path, "category must be a name of letters, digits, spaces, '_' or '-', "
                               f"got {category!r}")
    urdf_name = data.get("urdf", spec_path.stem + ".urdf")
    if not isinstance(urdf_name, str) or not urdf_name:
        raise _fail(spec_path, f"urdf must be a file name, got {urdf_name!r}")
    folder = spec_path.parent.resolve()
    urdf = _resolve(spec_path.parent / urdf_name, spec_path, f"urdf {urdf_name!r}")
    if not urdf.is_relative_to(folder):
        raise _fail(spec_path, f"urdf {urdf_name!r} resolves to {urdf}, outside the set's "
                               f"folder {folder}")
    if not _is_file(urdf):
        raise _fail(spec_path, f"urdf {urdf_name!r} does not exist beside it")
    links = _urdf_links(urdf, folder)
    human = data.get("human")
    if not isinstance(human, dict) or len(human) != 1 or next(iter(human)) not in ("links",
                                                                                   "box"):
        raise _fail(spec_path, 'human must be {"links": [...]} or {"box": {"center": [...], '
                               f'"size": [...]}}}}, got {human!r}')
    human_links: tuple[str, ...] = ()
    box = None
    if "links" in human:
        names = human["links"]
        if (not isinstance(names, list) or not names
                or not all(isinstance(n, str) for n in names)):
            raise _fail(spec_path, f"human.links must be a non-empty list of link names, got "
                                   f"{names!r}")
        missing = [n for n in names if n not in links]
        if missing:
            raise _fail(spec_path, f"human.links {missing} are not links of {urdf.name} "
                                   f"(it has {list(links)})")
        if set(names) >= set(links):
            raise _fail(spec_path, "human.links covers every link: the robot needs a part to "
                                   "hold")
        human_links = tuple(dict.fromkeys(names))
    else:
        spec = human["box"]
        if not isinstance(spec, dict) or set(spec) != {"center", "size"}:
            raise _fail(spec_path, f"human.box needs exactly center and size, got {spec!r}")
        center = _vector(spec_path, "human.box.center", spec["center"])
        size = _vector(spec_path, "human.box.size", spec["size"], positive=True)
        if max(size) > MAX_EXTENT or max(abs(c) for c in center) > MAX_EXTENT:
            raise _fail(spec_path, f"human.box is larger or farther than {MAX_EXTENT} m: give "
                                   "metres")
        box = HumanBox(center, size)  # type: ignore[arg-type]
    rpy = _vector(spec_path, "resting_rpy", data.get("resting_rpy", [0.0, 0.0, 0.0]))
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(spec_path, f"description must be text, got {description!r}")
    return ExternalObject(
        name=spec_path.stem, category=normalise_category(category), urdf=urdf, links=links,
        human_links=human_links, human_box=box, resting_rpy=rpy,  # type: ignore[arg-type]
        description=description)


def load_object_set(folder: Path | str) -> ObjectSet:
    """Load and check every object in ``folder`` (format in the module docstring).

    Raises
    ------
    ObjectSetError
        When the folder is missing or holds no object, or any file is malformed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ObjectSetError(f"object set {folder} is not a folder")
    specs = sorted(folder.glob("*.json"))
    if not specs:
        raise ObjectSetError(f"object set {folder} holds no <name>.json object description")
    resolved = folder.resolve()
    for spec in specs:
        # a symlinked description would let a set read a file anywhere on the machine
        outside = _outside(spec, resolved, spec, "the file")
        if outside is not None:
            raise _fail(spec, f"resolves to {outside}, outside the set's folder {resolved}")
        if not _is_file(spec):
            raise _fail(spec, "is not a file")
    objects = tuple(_load_one(s) for s in specs)
    used = {o.urdf for o in objects}
    warnings = tuple(f"{u.name} has no JSON description and is not used"
                     for u in sorted(folder.glob("*.urdf"))
                     if _resolve(u, u, "the file") not in used)
    return ObjectSet(folder.resolve(), objects, warnings)


@dataclass(frozen=True)
class SettleResult:
    """How one object of a set came to rest on a table in pybullet (`settle_objects`).

    Attributes
    ----------
    name : the object's name
    tilt_deg : how far its vertical axis turned from ``resting_rpy`` while coming to rest,
        degrees (None when it was refused)
    settle_s : simulated time until it came to rest, s (None when refused)
    problem : why it was refused (pybullet would not load it, it never came to rest, left
        the table or exploded), or None
    """

    name: str
    tilt_deg: float | None = None
    settle_s: float | None = None
    problem: str | None = None


def settle_objects(objects: ObjectSet, max_settle_s: float | None = None) -> list[SettleResult]:
    """Load each object into its own pybullet world on a table and let it come to rest
    (`executive.sim.spawning.spawn_external`; the tilt it settles at is information, not a
    failure)."""
    from executive.sim import quiet_stdout
    from executive.sim.bullet import pybullet as p
    from executive.sim.spawning import REST_BOUND, spawn_external

    results = []
    for obj in objects.objects:
        with quiet_stdout():
            client = p.connect(p.DIRECT)
        try:
            p.setGravity(0, 0, -9.81, physicsClientId=client)
            p.setTimeStep(1.0 / 240.0, physicsClientId=client)
            plane = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.5, 0.5, 0.02],
                                           physicsClientId=client)
            p.createMultiBody(0, plane, basePosition=[0, 0, -0.02], physicsClientId=client)
            spawned = spawn_external(client, obj, (0.0, 0.0), 0.0, 0.0,
                                     max_settle_s=max_settle_s or REST_BOUND)
            results.append(SettleResult(obj.name, math.degrees(spawned.settled_tilt or 0.0),
                                        spawned.settle_time))
        except (RuntimeError, p.error) as exc:
            results.append(SettleResult(obj.name, problem=f"{obj.name}: {exc}"))
        finally:
            p.disconnect(client)
    return results


def check_physics(objects: ObjectSet, max_settle_s: float | None = None) -> list[str]:
    """Load each object into its own pybullet world on a table and let it come to rest.

    Returns
    -------
    list of str
        One problem per object that pybullet refused, that never came to rest, left the
        table or exploded; empty when all are fine.
    """
    return [r.problem for r in settle_objects(objects, max_settle_s) if r.problem is not None]
