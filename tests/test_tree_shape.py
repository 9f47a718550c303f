"""The tree's shape as a typed record: built from a live tree, written to and read back from
``tree.json``, and refused with a line naming the entry when it is not one tree."""

from __future__ import annotations

import json

import py_trees
import pytest
from hypothesis import given
from hypothesis import strategies as st

from executive.config import SessionConfig, VLMConfig
from executive.tree_shape import TreeNode, TreeShape, TreeShapeError, tree_shape
from trees.handover import create_tree


def _random_tree(parents: list[int]) -> py_trees.behaviour.Behaviour:
    """A tree whose node i > 0 hangs under node parents[i - 1] < i (names unique)."""
    nodes: list[py_trees.behaviour.Behaviour] = [py_trees.composites.Sequence("n0", memory=True)]
    for i, p in enumerate(parents, start=1):
        parent = nodes[p % len(nodes)]
        if not isinstance(parent, py_trees.composites.Composite):
            # a leaf cannot take children: give this one to the root
            parent = nodes[0]
        node: py_trees.behaviour.Behaviour = (
            py_trees.composites.Selector(f"n{i}", memory=False) if i % 2
            else py_trees.behaviours.Success(f"n{i}"))
        parent.add_child(node)
        nodes.append(node)
    return nodes[0]


@given(st.lists(st.integers(0, 50), max_size=30))
def test_any_tree_round_trips_through_json(parents: list[int]) -> None:
    shape = tree_shape(_random_tree(parents))
    assert len(shape) == len(parents) + 1
    back = TreeShape.from_json(json.loads(json.dumps(shape.to_json())))
    assert back == shape
    # depth first, parents before children
    seen: set[str] = set()
    for node in shape:
        assert node.parent is None or node.parent in seen
        seen.add(node.path)


def test_the_handover_trees_decorators_keep_their_bounds() -> None:
    config = SessionConfig(vlm=VLMConfig(base_url="http://127.0.0.1:9/v1", attempts=4,
                                         timeout=2.5))
    shape = tree_shape(create_tree(config))
    by_name = {n.name: n for n in shape}
    assert by_name["Ask VLM"].num_attempts == 4
    assert by_name["VLM timeout"].timeout_s == 2.5
    assert TreeShape.from_json(shape.to_json()) == shape
    assert shape.root.parent is None and shape.node(shape.root.path) is shape.root
    with pytest.raises(KeyError, match="no node 'Nowhere'"):
        shape.node("Nowhere")


ROOT = {"path": "R", "name": "R", "type": "Sequence", "parent": None, "children": ["R/a"]}
LEAF = {"path": "R/a", "name": "a", "type": "Success", "parent": "R", "children": []}


@pytest.mark.parametrize(("data", "match"), [
    ([], "non-empty"),
    ("tree", "non-empty"),
    ({"path": "R"}, "non-empty"),
    ([ROOT, "leaf"], "entry 1 is not a dict"),
    ([{"path": "R"}], "entry 0 lacks 'name'"),
    ([{**ROOT, "path": 3}], "entry 0: path and name must be strings"),
    ([{**ROOT, "children": "R/a"}], "children of 'R' must be a list"),
    ([LEAF, ROOT], "the first entry, and only it, is the root"),
    ([ROOT, LEAF, LEAF], "duplicate path 'R/a'"),
    ([ROOT], "child 'R/a' of 'R' is not a node"),
    ([{**ROOT, "children": []}, LEAF], "'R/a' does not follow a parent 'R'"),
    ([{**ROOT, "params": {"num_attempts": -1}}, LEAF], "num_attempts must be a count"),
    ([{**ROOT, "params": {"num_attempts": True}}, LEAF], "num_attempts must be a count"),
    ([{**ROOT, "params": {"timeout_s": float("nan")}}, LEAF], "timeout_s must be a finite"),
    ([{**ROOT, "params": []}, LEAF], "params must be a dict"),
])
def test_what_is_not_one_tree_is_refused_naming_the_entry(data: object, match: str) -> None:
    with pytest.raises(TreeShapeError, match=match):
        TreeShape.from_json(data)


def test_nodes_are_frozen_and_shapes_compare_by_value() -> None:
    shape = TreeShape.from_json([ROOT, LEAF])
    with pytest.raises(AttributeError):
        shape.root.name = "x"  # type: ignore[misc]
    assert shape == TreeShape((TreeNode("R", "R", "Sequence", None, ("R/a",)),
                               TreeNode("R/a", "a", "Success", "R")))
    assert "R/a" in shape and "R/b" not in shape
    assert [n.is_leaf for n in shape] == [False, True]
