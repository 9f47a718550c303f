"""Tree renderings (text, Graphviz source and images, xml hand-off) and transition replays."""

from __future__ import annotations

import os
import re
import shutil
import stat
import sys
import types
from pathlib import Path

import py_trees
import pytest
from py_trees.common import Status

from executive import tree_view
from executive.config import SessionConfig
from executive.transitions import Transition, TransitionLog, statuses_at
from executive.tree_shape import TreeShape, TreeShapeError, tree_shape
from executive.tree_view import (
    FORMATS,
    GraphvizMissingError,
    render_structure,
    render_tree,
    replay_at,
    replay_frames,
)
from trees.handover import create_tree

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
NODE_RE = re.compile(r"^\s+(n\d+) \[(.*)\];$")
EDGE_RE = re.compile(r"^\s+(n\d+) -> (n\d+);$")

# the look-and-pick sequence
PICK = "Handover/Deliver handover/Fetch/Pick and carry/Pick/Look and pick"


@pytest.fixture
def root() -> py_trees.behaviour.Behaviour:
    return create_tree(SessionConfig())


def _depth_first(node: py_trees.behaviour.Behaviour, depth: int = 0):
    yield node, depth
    for child in node.children:
        yield from _depth_first(child, depth + 1)


def _dot_nodes(dot: str) -> dict[str, str]:
    """node id -> its attribute text."""
    return {m.group(1): m.group(2) for line in dot.splitlines() if (m := NODE_RE.match(line))}


def _dot_node_for(dot: str, name: str) -> str:
    """The attribute text of the node whose tooltip path ends with ``name``."""
    hits = [attrs for attrs in _dot_nodes(dot).values()
            if re.search(r'tooltip="(?:[^"]*/)?' + re.escape(name) + r" \(", attrs)]
    assert len(hits) == 1, (name, hits)
    return hits[0]


# --------------------------------------------------------------------------- unicode

def test_unicode_lists_every_node_depth_first_indented_by_depth(root):
    text = render_tree(root, "unicode")
    assert isinstance(text, str)
    lines = text.splitlines()
    nodes = list(_depth_first(root))
    assert len(lines) == len(nodes)
    for line, (node, depth) in zip(lines, nodes, strict=True):
        # the name starts at column 4 * depth, after the tree-drawing prefix
        assert line[4 * depth:].startswith(f"{node.name} ({type(node).__name__})"), line
        assert line[:4 * depth].strip(" │├└─") == ""
    assert "\x1b" not in text  # no colour codes


def test_unicode_statuses_mark_the_right_nodes(root):
    statuses = {
        "Handover": ("RUNNING", ""),
        "Handover/Deliver handover": ("RUNNING", ""),
        f"{PICK}/Find object/Look/Perceive": ("SUCCESS", "9827 points in the mask"),
        f"{PICK}/Ground regions": ("FAILURE", "no region\nnamed"),
    }
    text = render_tree(root, "unicode", statuses)
    by_name = {line.split(" (")[0].lstrip(" │├└─"): line for line in text.splitlines()}
    assert by_name["Handover"].endswith("* RUNNING")
    assert by_name["Perceive"].endswith("✓ SUCCESS — 9827 points in the mask")
    assert by_name["Ground regions"].endswith("✕ FAILURE — no region named")  # one line
    assert by_name["Select grasp"].endswith("- INVALID")  # missing from the map
    assert by_name["Retreat holding"].endswith("- INVALID")
    # the status column lines up
    assert len({line.index(" RUNNING") for line in text.splitlines() if "RUNNING" in line}) == 1


def test_live_statuses_after_a_tick(root):
    root.tick_once()  # leaves fail: no setup()
    statuses = tree_view.live_statuses(root)
    assert set(statuses) == set(tree_shape(root).paths)
    # the first leaf, going to the observation pose, fails: nothing was set up
    assert statuses[f"{PICK}/Go to observe"][0] == "FAILURE"
    assert "setup" in statuses[f"{PICK}/Go to observe"][1]
    text = render_tree(root, "unicode", statuses)
    assert "✕ FAILURE — RuntimeError" in text


# --------------------------------------------------------------------------- dot

def test_dot_is_well_formed_and_deterministic(root):
    dot = render_tree(root, "dot")
    assert isinstance(dot, str)
    assert dot.startswith("digraph ")
    assert "rankdir=TB" in dot
    assert dot.count("{") == dot.count("}") and dot.rstrip().endswith("}")
    nodes = list(_depth_first(root))
    ids = _dot_nodes(dot)
    assert len(ids) == len(nodes)
    edges = [m.groups() for line in dot.splitlines() if (m := EDGE_RE.match(line))]
    assert len(edges) == len(nodes) - 1
    assert all(a in ids and b in ids for a, b in edges)
    assert render_tree(create_tree(SessionConfig()), "dot") == dot


def test_dot_shapes_by_kind(root):
    dot = render_tree(root, "dot")
    assert 'label="→ Deliver handover", shape=box,' in _dot_node_for(dot, "Deliver handover")
    assert 'label="? Handover", shape=octagon' in _dot_node_for(dot, "Handover")
    assert "shape=ellipse" in _dot_node_for(dot, "Grasp and lift")  # Retry decorator
    assert "(Retry)" in _dot_node_for(dot, "Grasp and lift")
    perceive = _dot_node_for(dot, "Perceive")
    assert "shape=box" in perceive and 'style="rounded,filled"' in perceive


def test_dot_colours_by_status(root):
    statuses = {
        f"{PICK}/Find object/Look/Perceive": ("SUCCESS", 'said "hi"'),
        f"{PICK}/Select grasp": ("FAILURE", ""),
        "Handover/Deliver handover": ("RUNNING", ""),
    }
    dot = render_tree(root, "dot", statuses)
    for name, status in [("Perceive", "SUCCESS"), ("Select grasp", "FAILURE"),
                         ("Deliver handover", "RUNNING"), ("Track human", "INVALID")]:
        fill, border = tree_view.STATUS_COLOURS[status]
        attrs = _dot_node_for(dot, name)
        assert f'fillcolor="{fill}"' in attrs and f'color="{border}"' in attrs, name
        assert f": {status}" in attrs
    assert '\\"hi\\"' in _dot_node_for(dot, "Perceive")  # quotes escaped
    assert dot.count("{") == dot.count("}")


def test_dot_escapes_names():
    structure = TreeShape.from_json([
        {"path": 'a"b', "name": 'a"b', "type": "Sequence", "parent": None,
         "children": ['a"b/c\\d']},
        {"path": 'a"b/c\\d', "name": "c\\d", "type": "Thing", "parent": 'a"b', "children": []},
    ])
    dot = render_structure(structure, None, "dot")
    assert dot.startswith('digraph "a\\"b" {')
    assert 'label="c\\\\d\\n(Thing)"' in dot


# --------------------------------------------------------------------------- svg / png

def _fake_dot(tmp_path: Path, monkeypatch, script: str) -> None:
    exe = tmp_path / "bin" / "dot"
    exe.parent.mkdir()
    exe.write_text("#!/bin/sh\n" + script)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", str(exe.parent) + os.pathsep + os.environ.get("PATH", ""))


@pytest.mark.parametrize("fmt", ["svg", "png"])
def test_images_need_graphviz(root, fmt, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda *a, **k: None)
    with pytest.raises(GraphvizMissingError) as info:
        render_tree(root, fmt)
    assert "apt-get install graphviz" in str(info.value)
    assert "brew install graphviz" in str(info.value)
    assert isinstance(info.value, RuntimeError)


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz's dot is not installed")
def test_images_with_real_graphviz(root):
    statuses = {f"{PICK}/Find object/Look/Perceive": ("SUCCESS", "ok")}
    svg = render_tree(root, "svg", statuses)
    assert isinstance(svg, str)
    assert svg.startswith("<?xml") or "<svg" in svg
    assert "Perceive" in svg
    png = render_tree(root, "png")
    assert isinstance(png, bytes) and png.startswith(PNG_MAGIC)


def test_images_pipe_the_dot_source_through_dot(root, tmp_path, monkeypatch):
    # a stand-in dot: echoes its format and its input, so the piping is checked without Graphviz
    _fake_dot(tmp_path, monkeypatch, 'echo "format $1"\ncat\n')
    svg = render_tree(root, "svg")
    assert isinstance(svg, str)
    assert svg.startswith("format -Tsvg\n")
    assert svg.split("\n", 1)[1] == render_tree(root, "dot")
    png = render_tree(root, "png")
    assert isinstance(png, bytes) and png.startswith(b"format -Tpng\ndigraph ")


def test_dot_failure_is_reported(root, tmp_path, monkeypatch):
    _fake_dot(tmp_path, monkeypatch, 'echo "syntax error in line 3" >&2\nexit 1\n')
    with pytest.raises(RuntimeError, match="syntax error in line 3"):
        render_tree(root, "svg")


# --------------------------------------------------------------------------- xml / formats

def test_xml_uses_the_tree_loader(root, monkeypatch):
    fake = types.ModuleType("trees.loader")
    fake.tree_to_xml = lambda r: f"<root name='{r.name}'/>"  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "trees.loader", fake)
    assert render_tree(root, "xml") == "<root name='Handover'/>"


def test_xml_without_the_tree_loader(root, monkeypatch):
    monkeypatch.setitem(sys.modules, "trees.loader", None)  # import fails
    with pytest.raises(RuntimeError, match="tree_to_xml"):
        render_tree(root, "xml")


def test_unknown_formats_name_the_known_ones(root):
    with pytest.raises(ValueError) as info:
        render_tree(root, "jpeg")
    for fmt in FORMATS:
        assert fmt in str(info.value)
    with pytest.raises(ValueError, match="unicode, dot"):
        render_structure(tree_shape(root), None, "svg")


def test_live_and_structure_renderings_agree(root):
    structure = tree_shape(root)
    statuses = {"Handover/Safe abort": ("FAILURE", "x")}
    for fmt in ("unicode", "dot"):
        assert render_tree(root, fmt, statuses) == render_structure(structure, statuses, fmt)


def test_bad_structures():
    with pytest.raises(TreeShapeError, match="non-empty"):
        TreeShape.from_json([])
    with pytest.raises(TreeShapeError, match="child 'R/x' of 'R'"):
        TreeShape.from_json([{"path": "R", "name": "R", "type": "Sequence", "parent": None,
                              "children": ["R/x"]}])


# --------------------------------------------------------------------------- replay

def _ticked(root: py_trees.behaviour.Behaviour, ticks: int) -> tuple[TransitionLog, list[float]]:
    """``root`` ticked at t = 0, 0.5, 1, ... s, every tick's transitions logged; the clock's
    cell, to go on with."""
    now = [0.0]
    log = TransitionLog(lambda: now[0])
    for i in range(ticks):
        now[0] = 0.5 * i
        root.tick_once()
        log.record(root)
    return log, now


@pytest.fixture
def recorded() -> tuple[TreeShape, list[Transition]]:
    """Root (sequence) over A (RUNNING, then SUCCESS) and B (RUNNING, then FAILURE), ticked
    at t = 0, 0.5 and 1 s."""
    a = py_trees.behaviours.StatusQueue("A", [Status.RUNNING, Status.SUCCESS], None)
    b = py_trees.behaviours.StatusQueue("B", [Status.RUNNING, Status.FAILURE], None)
    root = py_trees.composites.Sequence("Root", memory=True, children=[a, b])
    log, _ = _ticked(root, 3)
    return tree_shape(root), log.transitions


def _status_of(text: str, name: str) -> str:
    line = next(ln for ln in text.splitlines() if ln.lstrip(" │├└─").startswith(name + " ("))
    return line.split()[-1]


def test_replay_at_before_between_and_after(recorded):
    structure, transitions = recorded
    before = replay_at(structure, transitions, -0.1)
    assert before.splitlines()[0].startswith("t = -0.100 s, tick 0")
    assert [_status_of(before, n) for n in "Root A B".split()] == ["INVALID"] * 3

    at_first = replay_at(structure, transitions, 0.0)
    assert at_first.splitlines()[0].startswith("t = 0.000 s, tick 1")
    assert [_status_of(at_first, n) for n in "Root A B".split()] == [
        "RUNNING", "RUNNING", "INVALID"]

    between = replay_at(structure, transitions, 0.75)
    assert between.splitlines()[0].startswith("t = 0.750 s, tick 2")
    assert [_status_of(between, n) for n in "Root A B".split()] == [
        "RUNNING", "SUCCESS", "RUNNING"]

    after = replay_at(structure, transitions, 10.0)
    assert after.splitlines()[0].startswith("t = 10.000 s, tick 3")
    assert [_status_of(after, n) for n in "Root A B".split()] == [
        "FAILURE", "SUCCESS", "FAILURE"]
    assert "✕ FAILURE" in after and "✓ SUCCESS" in after


def test_replay_frames_one_per_tick_in_time_order(recorded):
    structure, transitions = recorded
    frames = replay_frames(structure, transitions)
    assert [(t, tick) for t, tick, _ in frames] == [(0.0, 1), (0.5, 2), (1.0, 3)]
    for t, _, text in frames:
        assert text == replay_at(structure, transitions, t).split("\n", 1)[1]
    # ticks without transitions give no frame; shuffled input still comes out in time order
    late = Transition(9, 4.0, "Root", "Root", "Sequence", "FAILURE", "RUNNING", "again")
    frames = replay_frames(structure, [late, *reversed(transitions)])
    assert [tick for _, tick, _ in frames] == [1, 2, 3, 9]
    assert "* RUNNING — again" in frames[-1][2]


def test_a_halted_tree_replays_as_it_was_at_the_halt():
    """An e-stop halts the whole tree (every node to INVALID in one tick): the replay keeps
    the statuses it halted, and marks the node that was running."""
    a = py_trees.behaviours.Success("A")
    b = py_trees.behaviours.Running("B")
    root = py_trees.composites.Sequence("Root", memory=True, children=[a, b])
    log, now = _ticked(root, 2)
    now[0] = 0.7
    root.stop(Status.INVALID)  # as the session's e-stop does
    log.record(root)
    structure, transitions = tree_shape(root), log.transitions
    assert {(tr.path, tr.new) for tr in transitions if tr.t == 0.7} >= {
        ("Root", "INVALID"), ("Root/B", "INVALID")}
    after = replay_at(structure, transitions, 1.0)

    def status(name: str) -> str:
        line = next(ln for ln in after.splitlines() if f"{name} (" in ln)
        found = re.search(r" [✓✕*-] (SUCCESS|FAILURE|RUNNING|INVALID)", line)
        assert found, line
        return found.group(1)

    assert [status(n) for n in "Root A B".split()] == ["RUNNING", "SUCCESS", "RUNNING"]
    line = next(ln for ln in after.splitlines() if "B (Running)" in ln)
    assert "halted here" in line
    assert "halted here" not in next(ln for ln in after.splitlines() if "Root (" in ln)
    assert replay_frames(structure, transitions)[-1][2] == after.split("\n", 1)[1]
    # a node a parent halts in an ordinary tick still goes INVALID
    assert statuses_at([Transition(1, 0.0, "Root/B", "B", "Running", "RUNNING", "INVALID",
                                   "")], 1.0) == {"Root/B": ("INVALID", "")}


def test_replay_of_the_handover_tree_shape(root):
    structure = tree_shape(root)
    transitions = [
        Transition(1, 0.1, "Handover", "Handover", "Selector", "INVALID", "RUNNING", ""),
        Transition(1, 0.1, f"{PICK}/Find object/Look/Perceive", "Perceive", "Perceive",
                   "INVALID", "RUNNING", "capturing"),
    ]
    text = replay_at(structure, transitions, 0.2)
    assert "Perceive (Perceive)" in text and "* RUNNING — capturing" in text
    assert len(text.splitlines()) == 1 + len(structure)


# ---------------------------------------------------------------- bounds, legend, activity

def test_retries_and_timeouts_show_their_bounds():
    from executive.config import VLMConfig

    root = create_tree(SessionConfig(vlm=VLMConfig(base_url="http://127.0.0.1:9/v1",
                                                   attempts=4, timeout=2.5)))
    text = render_tree(root, "unicode")
    assert "Ask VLM (Retry) up to 4 tries" in text
    assert "VLM timeout (Timeout) 2.5 s bound" in text
    assert "Grasp and lift (Retry) up to 3 tries" in text
    dot = render_tree(root, "dot")
    assert "(Retry, up to 4 tries)" in _dot_node_for(dot, "Ask VLM")
    assert "(Timeout, 2.5 s bound)" in _dot_node_for(dot, "VLM timeout")


def test_dot_has_a_legend_of_shapes_and_statuses(root):
    plain = render_tree(root, "dot")
    assert "subgraph cluster_legend" in plain and 'label="legend"' in plain
    for text in ("→ Sequence", "? Fallback (Selector)", "Decorator (Retry, Timeout)", "Leaf"):
        assert text in plain
    assert "SUCCESS" not in plain  # no statuses drawn, none explained
    coloured = render_tree(root, "dot", {"Handover": ("RUNNING", "")})
    for status, (fill, border) in tree_view.STATUS_COLOURS.items():
        assert re.search(rf'legend_{status.lower()} \[label="[^"]*{status}", shape=box, '
                         rf'style="rounded,filled", fillcolor="{fill}", color="{border}"\]',
                         coloured), status
    assert len(_dot_nodes(coloured)) == len(list(_depth_first(root)))  # the key is apart


def test_activity_counts_runs_and_time_in_renderings_and_replays(root):
    structure = tree_shape(root)
    perceive = f"{PICK}/Find object/Look/Perceive"
    log = [Transition(1, 0.0, perceive, "Perceive", "Perceive", "INVALID", "RUNNING", ""),
           Transition(4, 0.3, perceive, "Perceive", "Perceive", "RUNNING", "FAILURE", "no"),
           Transition(5, 0.4, perceive, "Perceive", "Perceive", "FAILURE", "RUNNING", ""),
           Transition(9, 0.8, perceive, "Perceive", "Perceive", "RUNNING", "SUCCESS", "ok")]
    activity = tree_view.node_activity(log)
    assert activity[perceive].runs == 2 and abs(activity[perceive].sim_s - 0.7) < 1e-9
    text = render_structure(structure, {perceive: ("SUCCESS", "ok")}, "unicode", activity)
    assert "2 runs, 0.70 s  ✓ SUCCESS — ok" in text
    dot = render_structure(structure, {perceive: ("SUCCESS", "ok")}, "dot", activity)
    assert "2 runs, 0.70 s" in _dot_node_for(dot, "Perceive")
    frames = replay_frames(structure, log)
    assert "1 run, 0.00 s  * RUNNING" in frames[0][2]
    assert "2 runs, 0.70 s  ✓ SUCCESS" in frames[-1][2]
    # still running at the asked time: counted up to it
    assert "2 runs, 0.50 s  * RUNNING" in replay_at(structure, log, 0.6)
