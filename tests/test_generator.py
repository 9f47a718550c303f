"""The procedural object generator (executive/sim/generator.py) and how its objects settle."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections import deque
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from executive.sim.gen_families import (  # noqa: E402 - after the importorskip
    FAMILIES,
    HEAVY_HEAD_FAMILIES,
    family_of,
    parse_families,
)
from executive.sim.gen_model import MATERIALS  # noqa: E402
from executive.sim.generator import generate_object, generate_set  # noqa: E402
from executive.sim.object_sets import load_object_set  # noqa: E402

# seeds 0..14 draw one object of each family (family = FAMILIES[seed % 15]); tuning seeds
N = len(FAMILIES)
HOLLOW = {"cup": ("body", "rim"), "mug": ("body",), "saucepan": ("pot",), "lid": ("lid",),
          "magnifier": ("frame",), "key": ("bow",)}


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One object of each family, with V-HACD decompositions: tests that use it run in the
    integration lane (the decompositions take most of a minute)."""
    folder = tmp_path_factory.mktemp("generated") / "set"
    generate_set(folder, N, 0)
    return folder


def links_of(urdf: Path) -> dict[str, ET.Element]:
    return {str(link.get("name")): link for link in ET.parse(urdf).getroot().findall("link")}


def mass_of(link: ET.Element) -> float:
    return float(link.find("inertial/mass").get("value"))  # type: ignore[union-attr]


@pytest.mark.integration
def test_every_family_generates_and_loads_as_an_object_set(generated: Path) -> None:
    found = load_object_set(generated)
    assert found.warnings == ()
    assert sorted(found.categories) == sorted(FAMILIES)
    assert [o.name for o in found.objects] == sorted(f"{family_of(s)}_{s}" for s in range(N))
    for obj in found.objects:
        spec = json.loads((generated / f"{obj.name}.json").read_text())
        assert set(spec) == {"category", "human", "description"}
        assert spec["category"] == obj.category == obj.name.rsplit("_", 1)[0]
        assert obj.human_links and set(obj.human_links) < set(obj.links)
        assert obj.description.startswith(f"{obj.category} (generated, seed ")
        # the person's part is the handle (a body for cups and bottles, a bow for loops)
        assert obj.human_links[0] in ("handle", "body", "bow", "bows")


@pytest.mark.integration
def test_masses_are_positive_and_heavy_heads_are_heavy(generated: Path) -> None:
    for urdf in sorted(generated.glob("*.urdf")):
        links = links_of(urdf)
        masses = {name: mass_of(link) for name, link in links.items()}
        assert all(m > 0.0 for m in masses.values()), (urdf.name, masses)
        assert 0.005 < sum(masses.values()) < 5.0, (urdf.name, masses)
        family = urdf.stem.rsplit("_", 1)[0]
        if family in HEAVY_HEAD_FAMILIES:
            heads = sum(masses[h] for h in HEAVY_HEAD_FAMILIES[family])
            assert heads > masses["handle"], (urdf.name, masses)


def test_heavy_heads_hold_over_many_seeds() -> None:
    for seed in range(0, 300):
        for family in HEAVY_HEAD_FAMILIES:
            obj = generate_object(seed, (family,))
            heads = sum(obj.link(h).mass for h in HEAVY_HEAD_FAMILIES[family])
            assert heads > obj.link("handle").mass, obj.name


@pytest.mark.integration
def test_meshes_are_watertight_and_masses_come_from_their_volume(generated: Path) -> None:
    meshes = 0
    for urdf in sorted(generated.glob("*.urdf")):
        for link in links_of(urdf).values():
            visuals = link.findall("visual")
            files = [v.find("geometry/mesh") for v in visuals]
            for visual, mesh in zip(visuals, files, strict=True):
                if mesh is None:
                    continue
                meshes += 1
                loaded = trimesh.load(generated / mesh.get("filename"), force="mesh")
                assert loaded.is_watertight and loaded.is_volume, mesh.get("filename")
                if len(visuals) == 1:  # the link's mass is this mesh's volume x its density
                    density = MATERIALS[str(visual.find("material").get("name"))][0]
                    assert mass_of(link) == pytest.approx(loaded.volume * density, rel=1e-4)
    assert meshes >= N


@pytest.mark.integration
def test_hollow_bodies_have_walls_and_a_convex_decomposition(generated: Path) -> None:
    for family, names in HOLLOW.items():
        urdf = next(generated.glob(f"{family}_*.urdf"))
        links = links_of(urdf)
        for name in names:
            visual = generated / links[name].find("visual/geometry/mesh").get("filename")
            collision = links[name].find("collision/geometry/mesh").get("filename")
            mesh = trimesh.load(visual, force="mesh")
            # a wall, not a solid: far less volume than its convex hull
            assert mesh.volume < 0.6 * mesh.convex_hull.volume, (urdf.name, name)
            assert collision.endswith("_vhacd.obj"), collision
            text = (generated / collision).read_text()
            assert text.count("\no ") + text.startswith("o ") >= 2, collision  # several hulls


@pytest.mark.integration
def test_inertias_are_written_in_principal_axes(generated: Path) -> None:
    for urdf in sorted(generated.glob("*.urdf")):
        for link in links_of(urdf).values():
            inertia = link.find("inertial/inertia")
            assert inertia is not None
            assert all(float(inertia.get(k)) == 0.0 for k in ("ixy", "ixz", "iyz"))
            i = [float(inertia.get(k)) for k in ("ixx", "iyy", "izz")]
            assert min(i) > 0.0 and max(i) <= sum(i) - max(i) + 1e-6 * sum(i)


@pytest.mark.integration
def test_same_seed_gives_byte_identical_files(generated: Path, tmp_path: Path) -> None:
    seeds = (5, 9, 13)  # a cup, a key and a mug: revolved, looped and swept meshes, V-HACD
    for seed in seeds:
        generate_set(tmp_path / f"again_{seed}", 1, seed)
    for seed in seeds:
        again = tmp_path / f"again_{seed}"
        written = sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
        assert any(str(p).endswith("_vhacd.obj") for p in written)
        for rel in written:
            assert (again / rel).read_bytes() == (generated / rel).read_bytes(), rel
    a, b = generate_object(1003), generate_object(1003)
    assert a.description == b.description and a.mass == b.mass
    assert generate_object(1003).description != generate_object(1018).description


def test_family_filter_and_naming(tmp_path: Path) -> None:
    assert parse_families(None) == FAMILIES and parse_families(" ") == FAMILIES
    assert parse_families("mug, Cup,box") == ("cup", "box", "mug")  # FAMILIES order
    with pytest.raises(ValueError, match="unknown family spoon; known: spatula"):
        parse_families("mug,spoon")
    assert [family_of(s, ("cup", "mug")) for s in range(1000, 1004)] == ["cup", "mug"] * 2
    made = generate_set(tmp_path / "two", 3, 1000, ("fork", "spatula"))
    assert [o.name for o in made] == ["fork_1000", "spatula_1001", "fork_1002"]
    assert sorted(p.name for p in (tmp_path / "two").glob("*.json")) == [
        "fork_1000.json", "fork_1002.json", "spatula_1001.json"]
    with pytest.raises(ValueError, match="already holds object descriptions"):
        generate_set(tmp_path / "two", 1, 5)
    with pytest.raises(ValueError, match="n must be a positive integer"):
        generate_set(tmp_path / "none", 0, 5)


def test_cli_generates_a_set_and_refuses_a_used_folder(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from executive.cli import app

    monkeypatch.setenv("COLUMNS", "300")
    runner = CliRunner()
    out = tmp_path / "cli"
    result = runner.invoke(app, ["objects", "generate", "--n", "2", "--seed", "1000", "--out",
                                 str(out), "--families", "box,fork"])
    assert result.exit_code == 0, result.output
    # the families in FAMILIES order, taken in turn by seed
    assert "[1/2] fork_1000: fork (generated, seed 1000)" in result.output
    assert "[2/2] box_1001: box (generated, seed 1001)" in result.output
    assert "2 objects written to" in result.output and "fork 1, box 1" in result.output
    assert "tuning" not in result.output  # seeds >= 1000 are reporting seeds
    assert len(load_object_set(out).objects) == 2
    again = runner.invoke(app, ["objects", "generate", "--n", "1", "--seed", "3", "--out",
                                str(out)])
    assert again.exit_code == 2 and "is not empty" in again.output, again.output
    bad = runner.invoke(app, ["objects", "generate", "--n", "1", "--seed", "3", "--out",
                              str(tmp_path / "x"), "--families", "spoon"])
    assert bad.exit_code == 2 and "unknown family spoon" in bad.output, bad.output
    listed = runner.invoke(app, ["objects", "--objects", str(out)])
    assert listed.exit_code == 0 and "box_1001 (box_1001.urdf), a person holds handle" \
        in listed.output, listed.output


# --- in pybullet -------------------------------------------------------------------------------


@pytest.fixture
def table() -> Iterator[int]:
    """A DIRECT client with gravity and a 1 m table whose top is z = 0, centred at x = 0.3."""
    import pybullet as p

    from executive.sim import quiet_stdout

    with quiet_stdout():
        client = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.setTimeStep(1.0 / 240.0, physicsClientId=client)
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.5, 0.5, 0.02],
                                   physicsClientId=client)
    p.createMultiBody(0, shape, basePosition=[0.3, 0.0, -0.02], physicsClientId=client)
    yield client
    p.disconnect(client)


@pytest.mark.integration
def test_one_object_of_each_family_comes_to_rest_on_the_table(generated: Path) -> None:
    from executive.sim.object_sets import settle_objects

    results = settle_objects(load_object_set(generated))
    assert len(results) == N
    for r in results:
        assert r.problem is None, r.problem
        assert r.tilt_deg is not None and 0.0 <= r.tilt_deg < 45.0, r
        assert r.settle_s is not None and 0.0 < r.settle_s < 3.0, r


@pytest.mark.integration
def test_settling_refuses_an_object_off_the_table_edge(generated: Path, table: int) -> None:
    import pybullet as p

    from executive.sim.spawning import spawn_external

    obj = load_object_set(generated).get("box")
    bodies = p.getNumBodies(physicsClientId=table)
    with pytest.raises(RuntimeError, match=r"^box_11 left the table: its centre of mass went "
                                           r"over the edge at \(0\.9\d\d, "):
        spawn_external(table, obj, (0.95, 0.0), 0.3, 0.0)  # the table ends at x = 0.8
    assert p.getNumBodies(physicsClientId=table) == bodies  # removed before raising


@pytest.mark.integration
def test_settling_refuses_an_exploding_or_restless_object(generated: Path, table: int) -> None:
    import pybullet as p

    from executive.sim.spawning import settle_until_rest, spawn_external

    obj = load_object_set(generated).get("mug")
    spawned = spawn_external(table, obj, (0.3, 0.0), 0.0, 0.0)
    body = spawned.body_id
    p.resetBaseVelocity(body, [0.0, 0.0, 40.0], [0.0, 0.0, 0.0], physicsClientId=table)
    with pytest.raises(RuntimeError, match=r"^mug_13 explodes: a link moved at \d+\.\d m/s "
                                           r"\(over 5 m/s\)"):
        settle_until_rest(table, body, obj.name, 0.0)
    with pytest.raises(p.error):
        p.getBasePositionAndOrientation(body, physicsClientId=table)  # removed

    spawned = spawn_external(table, obj, (0.3, 0.0), 0.0, 0.0)
    pos, orn = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=table)
    p.resetBasePositionAndOrientation(spawned.body_id, [pos[0], pos[1], pos[2] + 0.2], orn,
                                      physicsClientId=table)
    with pytest.raises(RuntimeError, match=r"^mug_13 did not come to rest within 0\.1 s "
                                           r"\(still moving at \d+ mm/s"):
        settle_until_rest(table, spawned.body_id, obj.name, 0.0, max_settle_s=0.1)


@pytest.mark.integration
def test_a_tool_that_rests_tilted_is_kept_tilted(tmp_path: Path, table: int) -> None:
    """A knife whose blade sits on its handle's middle plane rests on the handle and the
    blade's tip, tilted as a real one does, where the old rule refused anything over 5 deg."""
    import pybullet as p

    from executive.sim.spawning import base_link_pose, spawn_external

    generate_set(tmp_path / "tilted", 1, 21, ("knife",))  # a tuning seed that tilts ~10 deg
    obj = load_object_set(tmp_path / "tilted").objects[0]
    spawned = spawn_external(table, obj, (0.3, 0.0), 0.4, 0.0)
    assert spawned.settled_tilt is not None and spawned.settle_time is not None
    assert 5.0 < math.degrees(spawned.settled_tilt) < 25.0
    lin, ang = p.getBaseVelocity(spawned.body_id, physicsClientId=table)
    assert np.linalg.norm(lin) < 0.005 and np.linalg.norm(ang) < 0.05
    T = base_link_pose(table, spawned)  # it stays in the pose it came to rest in
    assert math.degrees(math.acos(min(1.0, T[2, 2]))) == pytest.approx(
        math.degrees(spawned.settled_tilt), abs=0.5)


CUBE_URDF = """<?xml version="1.0"?>
<robot name="cube">
  <link name="block">
    <inertial><origin xyz="0 0 0"/><mass value="0.2"/>
      <inertia ixx="5.33e-5" ixy="0" ixz="0" iyy="5.33e-5" iyz="0" izz="5.33e-5"/></inertial>
    <visual><geometry><box size="0.04 0.04 0.04"/></geometry></visual>
    <collision><geometry><box size="0.04 0.04 0.04"/></geometry></collision>
  </link>
  <link name="grip">
    <inertial><origin xyz="0 0 0"/><mass value="0.001"/>
      <inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/></inertial>
  </link>
  <joint name="block_to_grip" type="fixed">
    <parent link="block"/><child link="grip"/><origin xyz="0 0 0"/>
  </joint>
</robot>
"""


@pytest.mark.integration
def test_an_object_dropped_balanced_on_an_edge_falls_before_it_counts_as_resting(
        tmp_path: Path, table: int) -> None:
    """A cube dropped on one edge with its centre of mass right above it can stay balanced
    for a while in pybullet; the nudge after its first rest tips it over there and then, so
    it does not tip later, in the session."""
    import pybullet as p

    from executive.sim.spawning import spawn_external

    folder = tmp_path / "cube"
    folder.mkdir()
    (folder / "cube.urdf").write_text(CUBE_URDF)
    (folder / "cube.json").write_text(json.dumps({
        "category": "cube", "human": {"links": ["grip"]}, "resting_rpy": [math.pi / 4, 0, 0]}))
    spawned = spawn_external(table, load_object_set(folder).objects[0], (0.3, 0.0), 0.0, 0.0)
    assert spawned.settled_tilt == pytest.approx(math.pi / 4, abs=math.radians(2.0))  # flat
    _, q0 = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=table)
    for _ in range(480):
        p.stepSimulation(physicsClientId=table)
    _, q1 = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=table)
    assert abs(float(np.dot(q0, q1))) > math.cos(math.radians(0.5) / 2.0)  # stays put


def _window(kicked_share: float, drift: float, n: int = 61, dt: float = 1.0 / 240.0):
    """A settle window of ``n`` steps: link centres drifting ``drift`` m/s, the base not
    turning, and ``kicked_share`` of the steps kicked to twice the rest speed (solver
    jitter); the rest at a quarter of it."""
    from collections import deque

    steps = deque()
    for i in range(n):
        kicked = (i * kicked_share) % 1.0 + kicked_share >= 1.0
        steps.append((np.array([[0.3 + drift * i * dt, 0.0, 0.01]]), (0.0, 0.0, 0.0, 1.0),
                      2.0 if kicked else 0.25))
    return steps


def test_a_body_that_does_not_move_rests_however_often_its_contacts_kick_it() -> None:
    from executive.sim.spawning import REST_SPEED, _rested

    dt = 1.0 / 240.0
    # the paddle: 27 % of steps kicked, 0.01 mm/s of drift; refused as "still moving at 0 mm/s"
    assert _rested(_window(0.27, 1e-5), dt)
    # the same kicks on a body that creeps at half the rest speed: not at rest
    assert not _rested(_window(0.27, 0.5 * REST_SPEED), dt)
    # one step in five kicked: at rest whether it creeps or not, as before
    assert _rested(_window(0.2, 0.5 * REST_SPEED), dt)
    # the fork at seed 1013: not moving, every reading at 0.55 of the rest speeds (refused as
    # "still moving at 0 mm/s, turning at 0.03 rad/s")
    jitter = deque((c, q, 0.55) for c, q, _ in _window(0.0, 0.0))
    assert _rested(jitter, dt)
    # ... the same readings on a body that creeps at half the rest speed are not a rest
    assert not _rested(deque((c, q, 0.55) for c, q, _ in _window(0.0, 0.5 * REST_SPEED)), dt)
