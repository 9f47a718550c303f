"""External object sets: loading, every validation error, spawning and labelling."""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from executive.sim.object_sets import (
    HumanBox,
    ObjectSetError,
    check_physics,
    load_object_set,
    settle_objects,
)
from executive.sim.spawning import base_link_pose, human_region_centroid, spawn_external

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "objects"

# A three-link object the library has no builder for: a long arm lying on the table with a
# grip behind it and a small stop block on the grip; a person holds grip and stop.
TONGS_URDF = """<?xml version="1.0"?>
<robot name="tongs">
  <link name="arm">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.10"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="3e-4" iyz="0" izz="3e-4"/></inertial>
    <visual><origin xyz="0 0 0.01"/><geometry><box size="0.18 0.03 0.02"/></geometry></visual>
    <collision><origin xyz="0 0 0.01"/><geometry><box size="0.18 0.03 0.02"/></geometry>
    </collision>
  </link>
  <link name="grip">
    <inertial><mass value="0.05"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><geometry><box size="0.08 0.04 0.02"/></geometry></visual>
    <collision><geometry><box size="0.08 0.04 0.02"/></geometry></collision>
  </link>
  <link name="stop">
    <inertial><mass value="0.02"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <visual><geometry><box size="0.02 0.04 0.02"/></geometry></visual>
    <collision><geometry><box size="0.02 0.04 0.02"/></geometry></collision>
  </link>
  <joint name="arm_to_grip" type="fixed">
    <parent link="arm"/><child link="grip"/><origin xyz="-0.13 0 0.01"/>
  </joint>
  <joint name="grip_to_stop" type="fixed">
    <parent link="grip"/><child link="stop"/><origin xyz="-0.05 0 0"/>
  </joint>
</robot>
"""
TONGS_MASS = {"grip": 0.05, "stop": 0.02}
TONGS_OFFSET = {"grip": (-0.13, 0.0, 0.01), "stop": (-0.18, 0.0, 0.01)}  # base link frame, m

# One mesh link (a slab from x = -0.05 to 0.15) whose base link frame is not its inertial frame.
SLAB_EXTENT = ((-0.05, 0.15), (-0.02, 0.02), (0.0, 0.02))
SLAB_URDF = """<?xml version="1.0"?>
<robot name="slab">
  <link name="slab">
    <inertial><origin xyz="0.05 0 0.01"/><mass value="0.2"/>
      <inertia ixx="3e-5" ixy="0" ixz="0" iyy="7e-4" iyz="0" izz="7e-4"/></inertial>
    <visual><geometry><mesh filename="meshes/slab.obj"/></geometry></visual>
    <collision><geometry><mesh filename="meshes/slab.obj"/></geometry></collision>
  </link>
</robot>
"""
SLAB_BOX = {"center": [0.1, 0.0, 0.01], "size": [0.1, 0.05, 0.03]}


def slab_obj() -> str:
    (x0, x1), (y0, y1), (z0, z1) = SLAB_EXTENT
    lines = [f"v {x} {y} {z}" for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    faces = [(1, 2, 4), (1, 4, 3), (5, 7, 8), (5, 8, 6), (1, 5, 6), (1, 6, 2),
             (3, 4, 8), (3, 8, 7), (1, 3, 7), (1, 7, 5), (2, 6, 8), (2, 8, 4)]
    lines += [f"f {a} {b} {c}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def write_tongs(folder: Path, spec: Any = None, urdf: str = TONGS_URDF,
                stem: str = "tongs") -> Path:
    """Write ``<stem>.urdf`` and ``<stem>.json`` (a dict, or raw text/bytes) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{stem}.urdf").write_text(urdf)
    if spec is None:
        spec = {"category": "tongs", "human": {"links": ["grip", "stop"]}}
    path = folder / f"{stem}.json"
    if isinstance(spec, bytes):
        path.write_bytes(spec)
    elif isinstance(spec, str):
        path.write_text(spec)
    else:
        path.write_text(json.dumps(spec))
    return path


def write_slab(folder: Path, **extra: Any) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "meshes").mkdir(exist_ok=True)
    (folder / "meshes" / "slab.obj").write_text(slab_obj())
    (folder / "slab.urdf").write_text(SLAB_URDF)
    path = folder / "slab.json"
    path.write_text(json.dumps({"category": "slab", "human": {"box": SLAB_BOX}, **extra}))
    return path


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# --- the example set -------------------------------------------------------------------------

def test_example_set_loads() -> None:
    objects = load_object_set(EXAMPLES)
    assert objects.folder == EXAMPLES
    assert objects.warnings == ()
    # file-name order: long_spatula, mallet, red_cup
    assert [o.name for o in objects.objects] == ["long_spatula", "mallet", "red_cup"]
    assert objects.categories == ("spatula", "hammer", "mug")
    cup = objects.get("mug")
    assert cup.name == "red_cup" and cup.urdf == EXAMPLES / "red_cup.urdf"
    assert cup.links == ("body", "handle") and cup.human_links == ("handle",)
    assert cup.human_box is None and cup.human_part == "handle"
    assert cup.resting_rpy == (0.0, 0.0, 0.0)
    mallet = objects.get("Hammer", 0)
    assert mallet.links == ("grip", "head") and mallet.human_links == ("grip",)
    spatula = objects.get("spatula")
    assert spatula.links == ("spatula",) and spatula.human_links == ()
    assert spatula.human_box == HumanBox((-0.065, 0.0, 0.011), (0.14, 0.04, 0.04))
    assert spatula.human_part == "box at [-0.065, 0.0, 0.011] m"
    assert "one mesh" in spatula.description


def test_get_names_the_category_and_the_instance_range() -> None:
    objects = load_object_set(EXAMPLES)
    with pytest.raises(ObjectSetError, match=r"no object of category 'teapot'; it has "
                                             r"spatula, hammer, mug"):
        objects.get("teapot")
    for bad in (1, -1, True):
        with pytest.raises(ObjectSetError) as info:
            objects.get("mug", bad)
        assert str(info.value).startswith(str(EXAMPLES))
        assert "category 'mug' has 1 instance(s) (0..0)" in str(info.value)
        assert f"got instance {bad}" in str(info.value)


def test_instances_are_in_file_name_order_and_categories_normalised(tmp_path: Path) -> None:
    folder = tmp_path / "set"
    for stem, category in (("b_tongs", "Kitchen tongs"), ("a_tongs", "kitchen-tongs"),
                           ("c_tongs", "KITCHEN_TONGS")):
        write_tongs(folder, {"category": category, "human": {"links": ["grip"]}}, stem=stem)
    objects = load_object_set(folder)
    assert objects.categories == ("kitchen_tongs",)
    assert [o.name for o in objects.instances("kitchen tongs")] == ["a_tongs", "b_tongs",
                                                                    "c_tongs"]
    assert objects.get("Kitchen Tongs", 2).name == "c_tongs"
    assert objects.get("kitchen_tongs", 1).urdf == (folder / "b_tongs.urdf").resolve()
    with pytest.raises(ObjectSetError, match=r"has 3 instance\(s\) \(0\.\.2\); got instance 3"):
        objects.get("kitchen_tongs", 3)


def test_defaults_and_optional_keys(tmp_path: Path) -> None:
    folder = tmp_path / "set"
    write_tongs(folder, {"category": "tongs", "human": {"links": ["grip", "grip"]},
                         "urdf": "tongs.urdf", "resting_rpy": [0, 0, 1],
                         "description": "steel tongs"}, stem="mine")
    (folder / "mine.urdf").rename(folder / "tongs.urdf")
    objects = load_object_set(folder)
    assert objects.warnings == ()
    obj = objects.get("tongs")
    assert obj.name == "mine" and obj.urdf.name == "tongs.urdf"
    assert obj.links == ("arm", "grip", "stop")
    assert obj.human_links == ("grip",)  # duplicates dropped
    assert obj.resting_rpy == (0.0, 0.0, 1.0) and obj.description == "steel tongs"


# --- validation --------------------------------------------------------------------------------

def test_missing_folder_and_folder_without_json(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    with pytest.raises(ObjectSetError, match=r"is not a folder") as info:
        load_object_set(missing)
    assert str(missing) in str(info.value)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "lonely.urdf").write_text(TONGS_URDF)
    with pytest.raises(ObjectSetError, match=r"holds no <name>\.json") as info:
        load_object_set(empty)
    assert str(empty) in str(info.value)
    a_file = tmp_path / "file.json"
    a_file.write_text("{}")
    with pytest.raises(ObjectSetError, match="is not a folder"):
        load_object_set(a_file)


_GOOD = {"category": "tongs", "human": {"links": ["grip"]}}


def _spec(**changes: Any) -> dict[str, Any]:
    out = dict(_GOOD)
    for key, value in changes.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


def _box(**changes: Any) -> dict[str, Any]:
    return {"box": {**SLAB_BOX, **changes}}


JSON_ERRORS = [
    ("not utf-8", b'\xff\xfe{"category": "tongs"}', ["is not UTF-8 text"]),
    ("bad json", '{"category": "tongs",', ["is not valid JSON"]),
    ("not an object", "[1, 2]", ["must hold a JSON object, got list"]),
    ("unknown key", _spec(colour="red"), ["unknown key(s) ['colour']", "'category'"]),
    ("bad category", _spec(category="mug!"), ["category must be", "'mug!'"]),
    ("empty category", _spec(category="  "), ["category must be"]),
    ("number category", _spec(category=7), ["category must be", "got 7"]),
    ("missing category", _spec(category=None), ["category must be", "got None"]),
    ("missing urdf", _spec(urdf="other.urdf"), ["urdf 'other.urdf' does not exist beside it"]),
    ("urdf not a name", _spec(urdf=3), ["urdf must be a file name, got 3"]),
    ("missing human", _spec(human=None), ["human must be", "got None"]),
    ("human neither", _spec(human={"hand": ["grip"]}), ["human must be", "'hand'"]),
    ("human both", _spec(human={"links": ["grip"], **_box()}), ["human must be"]),
    ("human a list", _spec(human=["grip"]), ["human must be"]),
    ("links empty", _spec(human={"links": []}), ["human.links must be a non-empty list"]),
    ("links not names", _spec(human={"links": [1]}), ["human.links must be a non-empty list"]),
    ("links unknown", _spec(human={"links": ["grip", "lid"]}),
     ["human.links ['lid'] are not links of tongs.urdf", "'arm', 'grip', 'stop'"]),
    ("links all", _spec(human={"links": ["stop", "arm", "grip"]}),
     ["human.links covers every link"]),
    ("box no size", _spec(human={"box": {"center": [0, 0, 0]}}),
     ["human.box needs exactly center and size"]),
    ("box extra", _spec(human=_box(colour=1)), ["human.box needs exactly center and size"]),
    ("box zero size", _spec(human=_box(size=[0.1, 0.0, 0.1])),
     ["human.box.size must be positive"]),
    ("box negative size", _spec(human=_box(size=[0.1, -0.02, 0.1])),
     ["human.box.size must be positive"]),
    ("box nan centre", _spec(human=_box(center=[float("nan"), 0, 0])),
     ["human.box.center must be finite"]),
    ("box inf size", _spec(human=_box(size=[float("inf"), 0.1, 0.1])),
     ["human.box.size must be finite"]),
    ("box 2 numbers", _spec(human=_box(center=[0.0, 0.0])),
     ["human.box.center must be a list of 3 numbers"]),
    ("box bool", _spec(human=_box(size=[True, 0.1, 0.1])),
     ["human.box.size must be a list of 3 numbers"]),
    ("box in mm", _spec(human=_box(size=[120, 40, 30])),
     ["human.box is larger or farther than 1.0 m", "give metres"]),
    ("box far", _spec(human=_box(center=[0.0, -1.5, 0.0])),
     ["human.box is larger or farther than 1.0 m"]),
    ("rpy 2", _spec(resting_rpy=[0.0, 0.0]), ["resting_rpy must be a list of 3 numbers"]),
    ("rpy 4", _spec(resting_rpy=[0, 0, 0, 0]), ["resting_rpy must be a list of 3 numbers"]),
    ("rpy text", _spec(resting_rpy="0 0 0"), ["resting_rpy must be a list of 3 numbers"]),
    ("rpy nan", _spec(resting_rpy=[0, float("nan"), 0]), ["resting_rpy must be finite"]),
    ("description", _spec(description=["a", "b"]), ["description must be text"]),
]


@pytest.mark.parametrize(("spec", "fragments"), [c[1:] for c in JSON_ERRORS],
                         ids=[c[0] for c in JSON_ERRORS])
def test_each_json_error_names_the_file_and_the_field(tmp_path: Path, spec: Any,
                                                      fragments: list[str]) -> None:
    folder = tmp_path.resolve() / "set"
    write_tongs(folder, {"category": "fine", "human": {"links": ["grip"]}}, stem="a_fine")
    path = write_tongs(folder, spec, stem="tongs")
    with pytest.raises(ObjectSetError) as info:
        load_object_set(folder)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    for fragment in fragments:
        assert fragment in message, message


_ARM = '<link name="arm"/>'
_JOINT = '<joint name="{n}" type="{t}"><parent link="{a}"/><child link="{b}"/></joint>'
URDF_ERRORS = [
    ("not xml", "<robot><link name='arm'></robot", ["not valid XML"]),
    ("not robot", '<model name="tongs"><link name="arm"/></model>',
     ["the root element must be <robot>, got <model>"]),
    ("no links", '<robot name="tongs"/>', ["needs at least one <link>"]),
    ("unnamed link", f'<robot name="t">{_ARM}<link/></robot>', ["each with a name"]),
    ("duplicate links", f'<robot name="t">{_ARM}<link name="grip"/>{_ARM}'
                        f'{_JOINT.format(n="j", t="fixed", a="arm", b="grip")}</robot>',
     ["link names must be unique"]),
    ("two roots", f'<robot name="t">{_ARM}<link name="grip"/></robot>',
     ["needs exactly one root link, found ['arm', 'grip']"]),
    ("no root", f'<robot name="t">{_ARM}<link name="grip"/>'
                f'{_JOINT.format(n="j1", t="fixed", a="arm", b="grip")}'
                f'{_JOINT.format(n="j2", t="fixed", a="grip", b="arm")}</robot>',
     ["needs exactly one root link, found []"]),
    ("revolute", f'<robot name="t">{_ARM}<link name="grip"/>'
                 f'{_JOINT.format(n="hinge", t="revolute", a="arm", b="grip")}</robot>',
     ["joint 'hinge' is 'revolute'", "fixed joints only"]),
    ("package mesh", '<robot name="t"><link name="arm"><visual><geometry><mesh '
                     'filename="package://tongs/arm.obj"/></geometry></visual></link>'
                     '<link name="grip"/>'
                     f'{_JOINT.format(n="j", t="fixed", a="arm", b="grip")}</robot>',
     ["mesh 'package://tongs/arm.obj'", "package:// paths are not supported"]),
    ("missing mesh", '<robot name="t"><link name="arm"><collision><geometry><mesh '
                     'filename="meshes/nothing.obj"/></geometry></collision></link>'
                     '<link name="grip"/>'
                     f'{_JOINT.format(n="j", t="fixed", a="arm", b="grip")}</robot>',
     ["mesh file 'meshes/nothing.obj' does not exist"]),
]


@pytest.mark.parametrize(("urdf", "fragments"), [c[1:] for c in URDF_ERRORS],
                         ids=[c[0] for c in URDF_ERRORS])
def test_each_urdf_error_names_the_urdf(tmp_path: Path, urdf: str,
                                        fragments: list[str]) -> None:
    folder = tmp_path.resolve() / "set"
    write_tongs(folder, urdf=urdf)
    with pytest.raises(ObjectSetError) as info:
        load_object_set(folder)
    message = str(info.value)
    assert message.startswith(f"{folder / 'tongs.urdf'}: "), message
    for fragment in fragments:
        assert fragment in message, message


def test_a_mesh_that_exists_is_accepted(tmp_path: Path) -> None:
    folder = tmp_path / "set"
    write_slab(folder)
    absolute = str((folder / "meshes" / "slab.obj").resolve())
    (folder / "abs.urdf").write_text(SLAB_URDF.replace("meshes/slab.obj", f"file://{absolute}"))
    (folder / "abs.json").write_text(json.dumps({"category": "slab", "urdf": "abs.urdf",
                                                 "human": {"box": SLAB_BOX}}))
    objects = load_object_set(folder)
    assert [o.name for o in objects.instances("slab")] == ["abs", "slab"]
    assert objects.get("slab", 1).human_box == HumanBox((0.1, 0.0, 0.01), (0.1, 0.05, 0.03))


def test_an_urdf_without_json_is_a_warning_not_an_error(tmp_path: Path) -> None:
    folder = tmp_path / "set"
    write_tongs(folder, {"category": "tongs", "urdf": "shared.urdf",
                         "human": {"links": ["grip"]}}, stem="first")
    (folder / "shared.urdf").write_text(TONGS_URDF)
    (folder / "orphan.urdf").write_text("not even xml")  # never parsed
    objects = load_object_set(folder)
    assert [o.name for o in objects.objects] == ["first"]
    assert objects.get("tongs").urdf.name == "shared.urdf"
    # first.urdf (written beside first.json, but not the one it names) and orphan.urdf
    assert objects.warnings == ("first.urdf has no JSON description and is not used",
                                "orphan.urdf has no JSON description and is not used")


# --- paths stay inside the set -----------------------------------------------------------------

def _outside_mesh(tmp_path: Path) -> Path:
    """A real mesh file beside (not inside) the set folder ``tmp_path / "set"``."""
    outside = tmp_path.resolve() / "elsewhere"
    outside.mkdir(parents=True, exist_ok=True)
    (outside / "slab.obj").write_text(slab_obj())
    return outside / "slab.obj"


def _refused(folder: Path, file: Path, *fragments: str) -> None:
    with pytest.raises(ObjectSetError) as info:
        load_object_set(folder)
    message = str(info.value)
    assert message.startswith(f"{file}: ") and "\n" not in message, message
    for fragment in fragments:
        assert fragment in message, message


def test_an_absolute_mesh_path_outside_the_set_is_refused(tmp_path: Path) -> None:
    folder = tmp_path.resolve() / "set"
    write_slab(folder)
    mesh = _outside_mesh(tmp_path)
    (folder / "slab.urdf").write_text(SLAB_URDF.replace("meshes/slab.obj", str(mesh)))
    _refused(folder, folder / "slab.urdf", f"link 'slab' mesh {str(mesh)!r} resolves to {mesh}",
             f"outside the set's folder {folder}")
    (folder / "slab.urdf").write_text(SLAB_URDF.replace("meshes/slab.obj", f"file://{mesh}"))
    _refused(folder, folder / "slab.urdf", "outside the set's folder")


def test_a_dotdot_mesh_path_outside_the_set_is_refused(tmp_path: Path) -> None:
    folder = tmp_path.resolve() / "set"
    write_slab(folder)
    _outside_mesh(tmp_path)
    (folder / "slab.urdf").write_text(SLAB_URDF.replace("meshes/slab.obj",
                                                        "meshes/../../elsewhere/slab.obj"))
    _refused(folder, folder / "slab.urdf", "link 'slab' mesh 'meshes/../../elsewhere/slab.obj'",
             f"resolves to {tmp_path.resolve() / 'elsewhere' / 'slab.obj'}", "outside")


def test_a_dotdot_path_that_stays_inside_is_accepted(tmp_path: Path) -> None:
    folder = tmp_path / "set"
    write_slab(folder)
    (folder / "slab.urdf").write_text(SLAB_URDF.replace("meshes/slab.obj",
                                                        "meshes/../meshes/slab.obj"))
    assert load_object_set(folder).get("slab").name == "slab"


def test_a_texture_outside_the_set_is_refused(tmp_path: Path) -> None:
    folder = tmp_path.resolve() / "set"
    write_slab(folder)
    texture = '<material name="m"><texture filename="../elsewhere/skin.png"/></material>'
    (folder / "slab.urdf").write_text(SLAB_URDF.replace(
        "</geometry></visual>", f"</geometry>{texture}</visual>"))
    _refused(folder, folder / "slab.urdf", "link 'slab' texture '../elsewhere/skin.png'",
             "outside the set's folder")


@pytest.mark.parametrize("how", ["absolute", "dotdot"])
def test_a_urdf_key_outside_the_set_is_refused(tmp_path: Path, how: str) -> None:
    folder = tmp_path.resolve() / "set"
    outside = tmp_path.resolve() / "elsewhere"
    write_tongs(outside)  # a perfectly good URDF, just not the set's
    name = str(outside / "tongs.urdf") if how == "absolute" else "../elsewhere/tongs.urdf"
    path = write_tongs(folder, _spec(urdf=name))
    _refused(folder, path, f"urdf {name!r} resolves to {outside / 'tongs.urdf'}",
             f"outside the set's folder {folder}")


def test_a_symlinked_urdf_pointing_outside_is_refused(tmp_path: Path) -> None:
    folder = tmp_path.resolve() / "set"
    outside = tmp_path.resolve() / "elsewhere"
    write_tongs(outside)
    path = write_tongs(folder)
    (folder / "tongs.urdf").unlink()
    (folder / "tongs.urdf").symlink_to(outside / "tongs.urdf")
    _refused(folder, path, f"urdf 'tongs.urdf' resolves to {outside / 'tongs.urdf'}", "outside")


def test_a_symlinked_mesh_pointing_outside_is_refused(tmp_path: Path) -> None:
    folder = tmp_path.resolve() / "set"
    write_slab(folder)
    mesh = _outside_mesh(tmp_path)
    (folder / "meshes" / "slab.obj").unlink()
    (folder / "meshes" / "slab.obj").symlink_to(mesh)
    _refused(folder, folder / "slab.urdf", f"mesh 'meshes/slab.obj' resolves to {mesh}",
             "outside")
    # a whole symlinked meshes folder is the same escape
    (folder / "meshes" / "slab.obj").unlink()
    (folder / "meshes").rmdir()
    (folder / "meshes").symlink_to(mesh.parent, target_is_directory=True)
    _refused(folder, folder / "slab.urdf", f"resolves to {mesh}", "outside")


def test_a_symlink_inside_the_set_is_accepted(tmp_path: Path) -> None:
    folder = tmp_path / "set"
    write_slab(folder)
    (folder / "meshes" / "copy.obj").symlink_to(folder.resolve() / "meshes" / "slab.obj")
    (folder / "slab.urdf").write_text(SLAB_URDF.replace("slab.obj", "copy.obj"))
    assert load_object_set(folder).get("slab").name == "slab"


def test_a_symlinked_json_pointing_outside_is_refused(tmp_path: Path) -> None:
    folder = tmp_path.resolve() / "set"
    outside = tmp_path.resolve() / "elsewhere"
    spec = write_tongs(outside)
    write_tongs(folder)
    (folder / "tongs.json").unlink()
    (folder / "tongs.json").symlink_to(spec)
    _refused(folder, folder / "tongs.json", f"resolves to {spec}", "outside the set's folder")


def test_a_symlink_loop_is_an_object_set_error(tmp_path: Path) -> None:
    folder = tmp_path.resolve() / "set"
    path = write_tongs(folder)
    (folder / "tongs.urdf").unlink()
    (folder / "loop.urdf").symlink_to(folder / "tongs.urdf")
    (folder / "tongs.urdf").symlink_to(folder / "loop.urdf")
    _refused(folder, path, "urdf 'tongs.urdf' cannot be resolved", "Symlink loop")


# --- physically valid URDFs --------------------------------------------------------------------

_ARM_INERTIA = 'ixx="1e-5" ixy="0" ixz="0" iyy="3e-4" iyz="0" izz="3e-4"'


def _tongs(old: str, new: str) -> str:
    """TONGS_URDF with the first ``old`` (in the arm link, or the first joint) replaced."""
    assert old in TONGS_URDF, old
    return TONGS_URDF.replace(old, new, 1)


PHYSICS_ERRORS = [
    ("nan mass", _tongs('value="0.10"', 'value="nan"'),
     ["link 'arm' inertial mass value must be finite, got 'nan'"]),
    ("nan mass and inertia", _tongs('value="0.10"', 'value="NaN"').replace(
        _ARM_INERTIA, _ARM_INERTIA.replace('"1e-5"', '"nan"')),
     ["link 'arm' inertial mass value must be finite"]),
    ("nan inertia", _tongs('izz="3e-4"', 'izz="nan"'),
     ["link 'arm' inertia izz must be finite, got 'nan'"]),
    ("inf inertia", _tongs('ixy="0"', 'ixy="-inf"'), ["link 'arm' inertia ixy must be finite"]),
    ("heavy", _tongs('value="0.10"', 'value="heavy"'),
     ["link 'arm' inertial mass value must be a number, got 'heavy'"]),
    ("underscore number", _tongs('value="0.10"', 'value="1_0"'),
     ["inertial mass value must be a number, got '1_0'"]),
    ("negative mass", _tongs('value="0.10"', 'value="-0.1"'),
     ["link 'arm' inertial mass value must be > 0 and at most 50.0 kg, got -0.1"]),
    ("zero mass", _tongs('value="0.10"', 'value="0"'), ["mass value must be > 0"]),
    ("mass in grams", _tongs('value="0.10"', 'value="100"'), ["at most 50.0 kg, got 100"]),
    ("no mass", _tongs('<mass value="0.10"/>', ""), ["link 'arm' inertial mass value is missing"]),
    ("no inertia", _tongs(f"<inertia {_ARM_INERTIA}/>", ""),
     ["link 'arm' inertial has no <inertia>"]),
    ("inertia key missing", _tongs('iyz="0" ', ""), ["link 'arm' inertia iyz is missing"]),
    ("no inertial", _tongs('<inertial><mass value="0.05"/>\n      <inertia ixx="1e-5" ixy="0" '
                           'ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>', ""),
     ["link 'grip' has no <inertial>"]),
    ("not positive-definite", _tongs('ixy="0"', 'ixy="1e-3"'),
     ["link 'arm' inertia is not positive-definite (principal moments"]),
    ("negative moment", _tongs('ixx="1e-5"', 'ixx="-1e-5"'),
     ["link 'arm' inertia is not positive-definite"]),
    ("triangle", _tongs(_ARM_INERTIA, 'ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="3e-4"'),
     ["link 'arm' inertia ixx + iyy < izz (1e-05 + 1e-05 < 0.0003): no rigid body has it"]),
    # diag(1, 1, 3) turned 45 degrees about x: the diagonal (1, 2, 2) passes, the moments do not
    ("triangle rotated", _tongs(_ARM_INERTIA,
                                'ixx="1e-4" ixy="0" ixz="0" iyy="2e-4" iyz="1e-4" izz="2e-4"'),
     ["link 'arm' inertia principal moments", "break the triangle inequality"]),
    ("nan origin", _tongs('<origin xyz="0 0 0.01"/>', '<origin xyz="nan 0 0.01"/>'),
     ["link 'arm' inertial origin xyz must be finite, got 'nan'"]),
    ("origin 2 numbers", _tongs('<origin xyz="0 0 0.01"/>', '<origin xyz="0 0.01"/>'),
     ["link 'arm' inertial origin xyz must be 3 numbers, got '0 0.01'"]),
    ("origin far", _tongs('<origin xyz="0 0 0.01"/>', '<origin xyz="0 0 10"/>'),
     ["link 'arm' inertial origin xyz '0 0 10' is farther than 2.0 m"]),
    ("rpy degrees", _tongs('<visual><origin xyz="0 0 0.01"/>',
                           '<visual><origin xyz="0 0 0.01" rpy="0 0 90"/>'),
     ["link 'arm' visual origin rpy '0 0 90' is beyond 2 pi"]),
    ("rpy text", _tongs('<visual><origin xyz="0 0 0.01"/>',
                        '<visual><origin xyz="0 0 0.01" rpy="a b c"/>'),
     ["link 'arm' visual origin rpy must be a number, got 'a'"]),
    ("joint origin nan", _tongs('<origin xyz="-0.13 0 0.01"/>', '<origin xyz="-0.13 0 inf"/>'),
     ["joint 'arm_to_grip' origin xyz must be finite"]),
    ("huge box", _tongs('<collision><origin xyz="0 0 0.01"/><geometry><box size="0.18 0.03 0.02"/>',
                        '<collision><origin xyz="0 0 0.01"/><geometry><box size="180 30 20"/>'),
     ["link 'arm' collision box size must be > 0 and at most 2.0 m, got '180 30 20'"]),
    ("zero box", _tongs('<box size="0.18 0.03 0.02"/>', '<box size="0.18 0 0.02"/>'),
     ["link 'arm' visual box size must be > 0"]),
    ("box 2 numbers", _tongs('<box size="0.18 0.03 0.02"/>', '<box size="0.18 0.03"/>'),
     ["link 'arm' visual box size must be 3 numbers"]),
    ("cylinder radius", _tongs('<box size="0.18 0.03 0.02"/>',
                               '<cylinder radius="0" length="0.1"/>'),
     ["link 'arm' visual cylinder radius must be > 0"]),
    ("cylinder no length", _tongs('<box size="0.18 0.03 0.02"/>', '<cylinder radius="0.01"/>'),
     ["link 'arm' visual cylinder length is missing"]),
    ("sphere inf", _tongs('<box size="0.18 0.03 0.02"/>', '<sphere radius="inf"/>'),
     ["link 'arm' visual sphere radius must be finite"]),
    ("sphere text", _tongs('<box size="0.18 0.03 0.02"/>', '<sphere radius="big"/>'),
     ["link 'arm' visual sphere radius must be a number, got 'big'"]),
]


@pytest.mark.parametrize(("urdf", "fragments"), [c[1:] for c in PHYSICS_ERRORS],
                         ids=[c[0] for c in PHYSICS_ERRORS])
def test_each_physics_error_names_the_urdf_the_link_and_the_field(
        tmp_path: Path, urdf: str, fragments: list[str]) -> None:
    folder = tmp_path.resolve() / "set"
    write_tongs(folder, urdf=urdf)
    _refused(folder, folder / "tongs.urdf", *fragments)


@pytest.mark.parametrize(("scale", "fragment"), [
    ("0.001 0.001 0.001", None), ("1 -1 1", "must be > 0 and at most 2.0, got '1 -1 1'"),
    ("10 10 10", "at most 2.0"), ("1 nan 1", "must be finite"), ("1", "must be 3 numbers")])
def test_mesh_scale(tmp_path: Path, scale: str, fragment: str | None) -> None:
    folder = tmp_path.resolve() / "set"
    write_slab(folder)
    (folder / "slab.urdf").write_text(SLAB_URDF.replace(
        'filename="meshes/slab.obj"/></geometry></collision>',
        f'filename="meshes/slab.obj" scale="{scale}"/></geometry></collision>'))
    if fragment is None:
        load_object_set(folder)
    else:
        _refused(folder, folder / "slab.urdf", "link 'slab' collision mesh scale", fragment)


def test_the_example_urdfs_are_physically_valid() -> None:
    # every example carries inertials, and the off-diagonal-free ones pass the triangle check
    assert len(load_object_set(EXAMPLES).objects) == 3


def _numeric_attributes(urdf: str) -> list[tuple[int, str]]:
    """(element index in document order, attribute) for every number the validator reads."""
    keys = {"mass": ("value",), "inertia": ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
            "origin": ("xyz", "rpy"), "box": ("size",), "cylinder": ("radius", "length"),
            "sphere": ("radius",), "mesh": ("scale",)}
    out = []
    for index, element in enumerate(ET.fromstring(urdf).iter()):
        out += [(index, key) for key in keys.get(element.tag, ()) if key in element.attrib]
    return out


_MESHED_TONGS = TONGS_URDF.replace(
    '<visual><geometry><box size="0.02 0.04 0.02"/></geometry></visual>',
    '<visual><geometry><mesh filename="meshes/slab.obj" scale="0.1 0.1 0.1"/></geometry>'
    '</visual>').replace(
    '<visual><geometry><box size="0.08 0.04 0.02"/></geometry></visual>',
    '<visual><origin rpy="0 0 1.5"/><geometry><cylinder radius="0.01" length="0.08"/>'
    '</geometry></visual><visual><geometry><sphere radius="0.01"/></geometry></visual>')
_ATTRIBUTES = _numeric_attributes(_MESHED_TONGS)
_float_text = st.floats(allow_nan=True, allow_infinity=True).map(repr)
_junk_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
_value = st.one_of(_float_text, _junk_text,
                   st.lists(_float_text, min_size=1, max_size=4).map(" ".join),
                   st.sampled_from(["nan", "inf", "-inf", "1e400", "-0", "heavy", "", " ",
                                    "1_0", "0x10", "1,2,3", "nan nan nan", "1e-300 1 1"]))


@settings(max_examples=150, deadline=None)
@given(changes=st.dictionaries(st.sampled_from(_ATTRIBUTES), _value, min_size=1, max_size=4))
def test_mutated_numbers_load_or_raise_object_set_error(
        changes: dict[tuple[int, str], str]) -> None:
    assert len(_ATTRIBUTES) > 25  # the mutation reaches mass, inertia, origins and shapes
    root = ET.fromstring(_MESHED_TONGS)
    elements = list(root.iter())
    for (index, key), value in changes.items():
        elements[index].set(key, value)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "set"
        write_slab(folder)
        write_tongs(folder, urdf=ET.tostring(root, encoding="unicode"))
        try:
            load_object_set(folder)
        except ObjectSetError as exc:
            assert "\n" not in str(exc) and str(exc).startswith(str(folder))


# --- HumanBox ----------------------------------------------------------------------------------

_coord = st.floats(-1.0, 1.0, allow_nan=False)
_extent = st.floats(1e-3, 1.0, allow_nan=False)
_unit = st.floats(-0.999, 0.999, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(center=st.tuples(_coord, _coord, _coord), size=st.tuples(_extent, _extent, _extent),
       inside=st.lists(st.tuples(_unit, _unit, _unit), min_size=1, max_size=20),
       axis=st.integers(0, 2), sign=st.sampled_from([-1.0, 1.0]),
       push=st.floats(2e-9, 0.5, allow_nan=False))
def test_human_box_contains(center: tuple[float, float, float],
                            size: tuple[float, float, float],
                            inside: list[tuple[float, float, float]], axis: int, sign: float,
                            push: float) -> None:
    box = HumanBox(center, size)
    c, half = np.asarray(center), np.asarray(size) / 2.0
    pts = c + np.asarray(inside) * half
    got = box.contains(pts)
    assert got.shape == (len(inside),) and got.dtype == bool and got.all()
    beyond = pts.copy()
    beyond[:, axis] = c[axis] + sign * (half[axis] + push)
    assert not box.contains(beyond).any()
    assert box.contains(np.asarray([center])).tolist() == [True]


# --- in pybullet -------------------------------------------------------------------------------

@pytest.fixture
def table() -> Iterator[int]:
    """A DIRECT client with gravity and a 1 m table whose top is z = 0."""
    client = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.setTimeStep(1.0 / 240.0, physicsClientId=client)
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.5, 0.5, 0.02],
                                   physicsClientId=client)
    p.createMultiBody(0, shape, basePosition=[0.3, 0.0, -0.02], physicsClientId=client)
    yield client
    p.disconnect(client)


def test_links_mode_object_settles_with_labels_and_centroid(tmp_path: Path, table: int) -> None:
    write_tongs(tmp_path / "set")
    obj = load_object_set(tmp_path / "set").get("tongs")
    xy, yaw = (0.25, 0.1), 0.7
    spawned = spawn_external(table, obj, xy, yaw, 0.0)
    assert spawned.name == "tongs" and spawned.model is None and spawned.human_box is None
    body = spawned.body_id
    names = {-1: p.getBodyInfo(body, physicsClientId=table)[0].decode()}
    for j in range(p.getNumJoints(body, physicsClientId=table)):
        names[j] = p.getJointInfo(body, j, physicsClientId=table)[12].decode()
    assert sorted(names.values()) == ["arm", "grip", "stop"]
    assert spawned.link_labels == {li: ("robot" if name == "arm" else "human")
                                   for li, name in names.items()}
    # settled: at rest, flat, where it was put
    lin, ang = p.getBaseVelocity(body, physicsClientId=table)
    assert np.linalg.norm(lin) < 0.01 and np.linalg.norm(ang) < 0.1
    T = base_link_pose(table, spawned)
    np.testing.assert_allclose(T[:3, :3], rot_z(yaw), atol=2e-3)
    np.testing.assert_allclose(T[:3, 3], [*xy, 0.0], atol=3e-3)
    # the mass-weighted centre of mass of grip and stop, in the world
    expected = sum(TONGS_MASS[n] * (np.array([*xy, 0.0]) + rot_z(yaw) @ TONGS_OFFSET[n])
                   for n in TONGS_MASS) / sum(TONGS_MASS.values())
    centroid = human_region_centroid(table, spawned)
    np.testing.assert_allclose(centroid, expected, atol=3e-3)
    by_name = {name: li for li, name in names.items()}
    coms = {n: np.asarray(p.getLinkState(body, by_name[n], computeForwardKinematics=True,
                                         physicsClientId=table)[0]) for n in TONGS_MASS}
    exact = (0.05 * coms["grip"] + 0.02 * coms["stop"]) / 0.07
    np.testing.assert_allclose(centroid, exact, atol=1e-9)


def test_human_base_link_centroid_is_its_centre_of_mass(tmp_path: Path, table: int) -> None:
    write_tongs(tmp_path / "set", {"category": "tongs", "human": {"links": ["arm"]}})
    spawned = spawn_external(table, load_object_set(tmp_path / "set").get("tongs"),
                             (0.3, -0.1), -1.2, 0.0)
    assert spawned.link_labels[-1] == "human"
    assert sorted(spawned.link_labels.values()) == ["human", "robot", "robot"]
    com = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=table)[0]
    np.testing.assert_allclose(human_region_centroid(table, spawned), com, atol=1e-12)
    np.testing.assert_allclose(com, [0.3, -0.1, 0.01], atol=3e-3)


@pytest.mark.parametrize(("rpy", "origin_z"), [((0.0, 0.0, 0.0), 0.0),
                                               ((math.pi, 0.0, 0.0), 0.02)])
def test_box_mode_centroid_follows_the_base_link(tmp_path: Path, table: int,
                                                 rpy: tuple[float, float, float],
                                                 origin_z: float) -> None:
    write_slab(tmp_path / "set", resting_rpy=list(rpy))
    obj = load_object_set(tmp_path / "set").get("slab")
    xy, yaw = (0.4, -0.15), 0.7
    spawned = spawn_external(table, obj, xy, yaw, 0.0)
    assert spawned.link_labels == {-1: "robot"}
    assert spawned.human_box == HumanBox((0.1, 0.0, 0.01), (0.1, 0.05, 0.03))
    # turned to resting_rpy first, then by the yaw about the vertical
    R = rot_z(yaw) @ rot_x(rpy[0])
    T = base_link_pose(table, spawned)
    np.testing.assert_allclose(T[:3, :3], R, atol=2e-3)
    np.testing.assert_allclose(T[:3, 3], [*xy, origin_z], atol=3e-3)
    np.testing.assert_allclose(T[3], [0.0, 0.0, 0.0, 1.0])
    # pybullet's base pose is the inertial frame: the link frame moved by the inertial origin
    com = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=table)[0]
    # (to 1e-7 m: the pose it comes to rest in carries float32-sized rounding in pybullet)
    np.testing.assert_allclose(com, T[:3, :3] @ [0.05, 0.0, 0.01] + T[:3, 3], atol=1e-7)
    expected = np.array([*xy, origin_z]) + R @ np.asarray(SLAB_BOX["center"])
    np.testing.assert_allclose(human_region_centroid(table, spawned), expected, atol=3e-3)
    np.testing.assert_allclose(human_region_centroid(table, spawned),
                               T[:3, :3] @ SLAB_BOX["center"] + T[:3, 3], atol=1e-12)


def test_a_resting_rpy_that_does_not_rest_falls_to_the_rest_it_finds(tmp_path: Path,
                                                                       table: int) -> None:
    write_slab(tmp_path / "set", resting_rpy=[0.6, 0.0, 0.0])  # on its long edge: falls flat
    obj = load_object_set(tmp_path / "set").get("slab")
    spawned = spawn_external(table, obj, (0.3, 0.0), 0.0, 0.0)
    # kept in the pose it came to rest in: flat, about 0.6 rad from the pose it was dropped in
    assert spawned.settled_tilt == pytest.approx(0.6, abs=0.05)
    assert spawned.settle_time is not None and 0.0 < spawned.settle_time < 3.0
    T = base_link_pose(table, spawned)
    assert abs(T[2, 2]) > math.cos(math.radians(2.0))
    lin, ang = p.getBaseVelocity(spawned.body_id, physicsClientId=table)
    assert np.linalg.norm(lin) < 0.005 and np.linalg.norm(ang) < 0.05


def test_check_physics(tmp_path: Path) -> None:
    assert check_physics(load_object_set(EXAMPLES)) == []
    folder = tmp_path / "set"
    write_tongs(folder)
    write_slab(folder, resting_rpy=[0.0, -0.7, 0.0])  # on its short edge: tips over
    assert check_physics(load_object_set(folder)) == []  # tipping over is how it rests
    results = {r.name: r for r in settle_objects(load_object_set(folder))}
    assert results["slab"].problem is None and results["tongs"].problem is None
    assert results["slab"].tilt_deg == pytest.approx(math.degrees(0.7), abs=3.0)
    assert results["tongs"].tilt_deg < 1.0
    assert all(0.0 < r.settle_s < 3.0 for r in results.values())  # type: ignore[operator]


# --- in the simulated cell ------------------------------------------------------------------

@pytest.mark.integration
def test_box_mode_part_labels_in_the_platform_and_observe_scene() -> None:
    from executive.config import SimConfig
    from executive.sim.platform import PyBulletPlatform
    from executive.sim.snapshot import capture_settled, observe_scene
    from motion.robot import RobotModel
    from perception.types import LABEL_HUMAN, LABEL_ROBOT

    sim = SimConfig(objects_dir=EXAMPLES)
    seed = 3
    with PyBulletPlatform(sim, "spatula", 0, seed, q_start=RobotModel().observe) as platform:
        frame = capture_settled(platform)
        T_world_base = base_link_pose(platform.client, platform.object)
        body = platform.object.body_id
        box = platform.object.human_box
    assert box == HumanBox((-0.065, 0.0, 0.011), (0.14, 0.04, 0.04))
    assert frame.part_labels is not None and frame.segmentation is not None
    on_object = (frame.segmentation == body) & (frame.depth > 0)
    rows, cols = np.nonzero(on_object)
    K = frame.intrinsics
    z = frame.depth[rows, cols].astype(float)
    camera = np.column_stack([(cols - K.cx) * z / K.fx, (rows - K.cy) * z / K.fy, z])
    T = np.linalg.inv(T_world_base) @ frame.T_world_camera
    pts = camera @ T[:3, :3].T + T[:3, 3]
    labels = frame.part_labels[rows, cols]
    assert set(np.unique(labels)) == {LABEL_HUMAN, LABEL_ROBOT}
    assert np.all(frame.part_labels[~(frame.segmentation == body)] == 0)
    # every object point lies on the mesh in the base link frame (x -0.13..0.09, |y| <= 0.035)
    assert np.all(pts.min(axis=0) > [-0.135, -0.04, -0.005])
    assert np.all(pts.max(axis=0) < [0.095, 0.04, 0.027])
    # signed distance outside the box: <= 0 inside
    outside = np.max(np.abs(pts - box.center) - np.asarray(box.size) / 2.0, axis=1)
    human, robot = labels == LABEL_HUMAN, labels == LABEL_ROBOT
    assert human.sum() > 500 and robot.sum() > 500
    assert outside[human].max() < 0.003
    assert outside[robot].min() > -0.003
    assert np.all(pts[human, 0] < 0.01)  # the handle side
    assert np.mean(pts[robot, 0] > 0.0) > 0.99  # the blade side

    obs = observe_scene("spatula", 0, seed, sim)
    assert obs.frame.part_labels is not None
    np.testing.assert_array_equal(obs.frame.part_labels, frame.part_labels)
    obs_labels = obs.frame.part_labels[obs.pixels[:, 0], obs.pixels[:, 1]]
    inv = np.linalg.inv(T_world_base)
    base_pts = obs.cloud_world @ inv[:3, :3].T + inv[:3, 3]
    obs_out = np.max(np.abs(base_pts - box.center) - np.asarray(box.size) / 2.0, axis=1)
    assert (obs_labels == LABEL_HUMAN).sum() > 500 and (obs_labels == LABEL_ROBOT).sum() > 500
    assert obs_out[obs_labels == LABEL_HUMAN].max() < 0.003
    assert obs_out[obs_labels == LABEL_ROBOT].min() > -0.003


def test_example_set_copy_with_extra_instance(tmp_path: Path) -> None:
    folder = tmp_path / "copy"
    shutil.copytree(EXAMPLES, folder)
    spec = json.loads((folder / "red_cup.json").read_text())
    spec["urdf"] = "red_cup.urdf"
    (folder / "blue_cup.json").write_text(json.dumps(spec))
    objects = load_object_set(folder)
    assert [o.name for o in objects.instances("mug")] == ["blue_cup", "red_cup"]
    assert objects.get("mug", 0).urdf == objects.get("mug", 1).urdf
    assert objects.warnings == ()
