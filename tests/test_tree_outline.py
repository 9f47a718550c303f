"""The tree's shape read from the file (for a fast ``handover tree``) is the built tree's."""

from __future__ import annotations

import pytest

from executive.config import SessionConfig, TreeConfig, VLMConfig
from executive.tree_outline import PLACEHOLDERS, TREE_FILE, outline_structure
from executive.tree_shape import tree_shape
from trees.handover import TREE_FILE as LOADER_FILE
from trees.handover import create_tree
from trees.loader import PLACEHOLDERS as LOADER_PLACEHOLDERS

VLM = VLMConfig(base_url="http://127.0.0.1:9/v1", attempts=4, timeout=2.5)


@pytest.mark.parametrize("config", [
    SessionConfig(),
    SessionConfig(grounder="oracle"),
    SessionConfig(grounder="geometric"),
    SessionConfig(vlm=VLM),
    SessionConfig(tree=TreeConfig(grasp_attempts=7, pick_attempts=1, perceive_attempts=5)),
], ids=["default", "oracle", "geometric", "vlm", "attempts"])
def test_outline_equals_the_built_tree(config: SessionConfig) -> None:
    assert outline_structure(config) == tree_shape(create_tree(config))


def test_outline_reads_the_loaders_file_and_placeholders() -> None:
    assert TREE_FILE.resolve() == LOADER_FILE.resolve()
    assert set(PLACEHOLDERS) == set(LOADER_PLACEHOLDERS)


def test_decorators_carry_their_bounds() -> None:
    by_name = {n.name: n for n in outline_structure(SessionConfig(vlm=VLM))}
    assert by_name["Ask VLM"].num_attempts == 4
    assert by_name["VLM timeout"].timeout_s == 2.5
    assert by_name["Perceive"].num_attempts is None and by_name["Perceive"].timeout_s is None
    assert by_name["Ask VLM"].to_json()["params"] == {"num_attempts": 4}
    assert "params" not in by_name["Perceive"].to_json()
