"""The handover tree's shape read straight from ``trees/handover.xml``, without building it.

Building the tree (`trees.handover.create_tree`) imports every leaf, and with them pinocchio,
coal, toppra, scipy and OpenCV: seconds before ``handover tree`` could print anything. The
shape alone needs only the file and the configuration's placeholder values, so
`outline_structure` reads the packaged file (trusted, already checked by `trees.loader` in
the tests) with the standard library and gives the `TreeShape` that
`executive.tree_shape.tree_shape` gives for the built tree; ``tests/test_tree_outline.py``
keeps the two equal.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any

import trees
from executive.config import SessionConfig
from executive.tree_shape import TreeNode, TreeShape

#: The packaged tree file (the same file `trees.handover.TREE_FILE` names; the ``trees``
#: package itself imports nothing).
TREE_FILE = Path(str(trees.__file__)).with_name("handover.xml")

#: Tree-file control and decorator IDs -> the py_trees class the loader builds for them
#: (trees/registry.py CONTROLS); a leaf's ID is its class name.
PY_TREES_TYPES = {
    "Sequence": "Sequence", "ReactiveSequence": "Sequence",
    "Fallback": "Selector", "ReactiveFallback": "Selector",
    "RetryUntilSuccessful": "Retry", "Timeout": "Timeout",
}

#: ``$(name)`` -> its value for a configuration, as trees/loader.py PLACEHOLDERS gives it.
PLACEHOLDERS: dict[str, Callable[[SessionConfig], str]] = {
    "grounder": lambda c: c.resolved_grounder,
    "vlm.attempts": lambda c: str(c.vlm.attempts),
    "vlm.timeout_msec": lambda c: repr(round(c.vlm.timeout * 1000.0, 6)),
    "tree.grasp_attempts": lambda c: str(c.tree.grasp_attempts),
    "tree.pick_attempts": lambda c: str(c.tree.pick_attempts),
    "tree.fetch_attempts": lambda c: str(c.tree.fetch_attempts),
    "tree.serve_attempts": lambda c: str(c.tree.serve_attempts),
    "tree.perceive_attempts": lambda c: str(c.tree.perceive_attempts),
}

_EXPLICIT = ("Action", "Condition", "Control", "Decorator")
_PLACEHOLDER = re.compile(r"\s*\$\(([^()]*)\)\s*")
_SWITCH = re.compile(r"Switch([2-6])")


def _value(text: str, config: SessionConfig) -> str:
    m = _PLACEHOLDER.fullmatch(text)
    return PLACEHOLDERS[m.group(1).strip()](config) if m else text.strip()


def node_params(type_id: str, attrs: dict[str, str], config: SessionConfig) -> dict[str, Any]:
    """What a decorator's node shows beside its name: a retry's tries in all, a timeout's
    bound in seconds (the loader's ``num_attempts`` and ``msec / 1000``)."""
    if type_id == "RetryUntilSuccessful" and "num_attempts" in attrs:
        return {"num_attempts": int(_value(attrs["num_attempts"], config))}
    if type_id == "Timeout" and "msec" in attrs:
        return {"timeout_s": float(_value(attrs["msec"], config)) / 1000.0}
    return {}


def outline_structure(config: SessionConfig | None = None, path: Path = TREE_FILE,
                      tree_id: str | None = None) -> TreeShape:
    """The shape of the tree the file builds for ``config``: depth first, with a retry's
    tries and a timeout's bound, as `executive.tree_shape.tree_shape` gives it for the built
    tree."""
    config = config or SessionConfig()
    root = ET.parse(path).getroot()
    trees = {t.get("ID", ""): t for t in root.iter("BehaviorTree")}
    out: list[TreeNode] = []

    def visit(el: ET.Element, parent: str | None) -> str:
        attrs = dict(el.attrib)
        type_id = attrs.pop("ID", "") if el.tag in _EXPLICIT else el.tag
        if _SWITCH.fullmatch(type_id):
            chosen = _value(attrs["variable"], config)
            kids = list(el)
            cases = [attrs[f"case_{i}"].strip() for i in range(1, len(kids))]
            return visit(kids[cases.index(chosen) if chosen in cases else len(cases)], parent)
        if type_id == "SubTree":
            return visit(list(trees[attrs["ID"]])[0], parent)
        name = attrs.get("name") or type_id
        node_path = name if parent is None else f"{parent}/{name}"
        params = node_params(type_id, attrs, config)
        index = len(out)
        out.append(TreeNode(node_path, name, PY_TREES_TYPES.get(type_id, type_id), parent))
        children = tuple(visit(child, node_path) for child in el)
        out[index] = TreeNode(node_path, name, out[index].type, parent, children,
                              params.get("num_attempts"), params.get("timeout_s"))
        return node_path

    main = tree_id or root.get("main_tree_to_execute") or next(iter(trees))
    visit(list(trees[main])[0], None)
    return TreeShape(tuple(out))
