"""The behaviour tree's shape as a typed record: what ``tree.json`` holds.

A `TreeShape` is the tree's nodes in depth-first order, parents before children, each a
`TreeNode` (path, name, type, parent path, children paths, and a retry's tries or a
timeout's bound). It is built once from a live tree (`tree_shape`) or from the tree file
without building it (`executive.tree_outline`), and read back from a recorded ``tree.json``
(`TreeShape.from_json`), so a log can be replayed and drawn without the tree.

``tree.json``: a list of ``{"path", "name", "type", "parent", "children"}`` (``parent`` is
None for the root; ``children`` are paths); retries carry ``"params": {"num_attempts": N}``
and timeouts ``"params": {"timeout_s": T}``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import py_trees


class TreeShapeError(ValueError):
    """A tree shape (or its JSON) that is not a tree: the message names the entry and field."""


def node_path(node: py_trees.behaviour.Behaviour) -> str:
    """The node's names from the root, joined by '/' (unique in the handover tree)."""
    names = []
    n: py_trees.behaviour.Behaviour | None = node
    while n is not None:
        names.append(n.name)
        n = n.parent
    return "/".join(reversed(names))


@dataclass(frozen=True)
class TreeNode:
    """One node of the tree.

    Attributes
    ----------
    path
        The names from the root joined by '/'.
    name, type
        The node's name and its py_trees class name.
    parent
        The parent's path; None for the root.
    children
        The children's paths, in tick order.
    num_attempts
        A retry decorator's tries in all; None for other nodes.
    timeout_s
        A timeout decorator's bound [s]; None for other nodes.
    """

    path: str
    name: str
    type: str
    parent: str | None
    children: tuple[str, ...] = ()
    num_attempts: int | None = None
    timeout_s: float | None = None

    @property
    def is_leaf(self) -> bool:
        return not self.children

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"path": self.path, "name": self.name, "type": self.type,
                               "parent": self.parent, "children": list(self.children)}
        if self.num_attempts is not None:
            out["params"] = {"num_attempts": self.num_attempts}
        elif self.timeout_s is not None:
            out["params"] = {"timeout_s": self.timeout_s}
        return out

    @classmethod
    def from_json(cls, data: object, index: int = 0) -> TreeNode:
        """One ``tree.json`` entry; `TreeShapeError` names the entry and field that is wrong."""
        where = f"tree structure entry {index}"
        if not isinstance(data, Mapping):
            raise TreeShapeError(f"{where} is not a dict: {data!r:.80}")
        for key in ("path", "name", "parent", "children"):
            if key not in data:
                raise TreeShapeError(f"{where} lacks {key!r}")
        path, name, parent = data["path"], data["name"], data["parent"]
        if not isinstance(path, str) or not path or not isinstance(name, str):
            raise TreeShapeError(f"{where}: path and name must be strings")
        if parent is not None and not isinstance(parent, str):
            raise TreeShapeError(f"{where}: parent must be a path or null")
        kids = data["children"]
        if not isinstance(kids, (list, tuple)) or not all(isinstance(k, str) for k in kids):
            raise TreeShapeError(f"tree structure: children of {path!r} must be a list of paths")
        type_name = data.get("type", "")
        if not isinstance(type_name, str):
            raise TreeShapeError(f"{where}: type must be a string")
        params = data.get("params")
        params = {} if params is None else params
        if not isinstance(params, Mapping):
            raise TreeShapeError(f"{where}: params must be a dict")
        attempts, timeout = params.get("num_attempts"), params.get("timeout_s")
        if attempts is not None and (isinstance(attempts, bool) or not isinstance(attempts, int)
                                     or attempts < 0):
            raise TreeShapeError(f"{where}: params.num_attempts must be a count, got "
                                 f"{attempts!r:.40}")
        if timeout is not None and (isinstance(timeout, bool)
                                    or not isinstance(timeout, (int, float))
                                    or not math.isfinite(timeout) or timeout < 0):
            raise TreeShapeError(f"{where}: params.timeout_s must be a finite duration [s], "
                                 f"got {timeout!r:.40}")
        return cls(path, name, type_name, parent, tuple(kids), attempts,
                   None if timeout is None else float(timeout))


@dataclass(frozen=True)
class TreeShape:
    """The tree's nodes, depth first with parents before children; checked to be one tree.

    Raises
    ------
    TreeShapeError
        When the nodes are not one tree in that order (no root first, a duplicate path, a
        child that does not name its parent back, ...).
    """

    nodes: tuple[TreeNode, ...]
    _by_path: dict[str, TreeNode] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.nodes:
            raise TreeShapeError("tree structure must be a non-empty list of nodes")
        seen: dict[str, TreeNode] = {}
        for i, node in enumerate(self.nodes):
            if not isinstance(node, TreeNode):
                raise TreeShapeError(f"tree structure entry {i} is not a TreeNode: {node!r:.80}")
            if node.path in seen:
                raise TreeShapeError(f"tree structure: duplicate path {node.path!r}")
            if (node.parent is None) != (i == 0):
                raise TreeShapeError(
                    "tree structure: the first entry, and only it, is the root (parent None); "
                    f"entry {i} {node.path!r} has parent {node.parent!r}")
            if node.parent is not None and (node.parent not in seen
                                            or node.path not in seen[node.parent].children):
                raise TreeShapeError(f"tree structure: {node.path!r} does not follow a parent "
                                     f"{node.parent!r} that lists it as a child")
            seen[node.path] = node
        for node in self.nodes:
            for child in node.children:
                if child not in seen or seen[child].parent != node.path:
                    raise TreeShapeError(f"tree structure: child {child!r} of {node.path!r} "
                                         "is not a node whose parent it is")
        object.__setattr__(self, "_by_path", seen)

    @property
    def root(self) -> TreeNode:
        return self.nodes[0]

    def __iter__(self) -> Iterator[TreeNode]:
        return iter(self.nodes)

    def __len__(self) -> int:
        return len(self.nodes)

    def __contains__(self, path: object) -> bool:
        return path in self._by_path

    def node(self, path: str) -> TreeNode:
        """The node at ``path``; KeyError names it when the tree has none."""
        try:
            return self._by_path[path]
        except KeyError:
            raise KeyError(f"no node {path!r} in the tree") from None

    def get(self, path: str | None) -> TreeNode | None:
        return None if path is None else self._by_path.get(path)

    @property
    def paths(self) -> list[str]:
        return [n.path for n in self.nodes]

    def to_json(self) -> list[dict[str, Any]]:
        return [n.to_json() for n in self.nodes]

    @classmethod
    def from_json(cls, data: object) -> TreeShape:
        """A ``tree.json`` list; `TreeShapeError` names the entry and field that is wrong."""
        if isinstance(data, (str, bytes)) or not isinstance(data, Sequence) or not data:
            raise TreeShapeError("tree structure must be a non-empty list of node dicts")
        return cls(tuple(TreeNode.from_json(entry, i) for i, entry in enumerate(data)))


def tree_shape(root: py_trees.behaviour.Behaviour) -> TreeShape:
    """The shape of a live tree (a retry's tries in all, a timeout's bound included)."""
    import py_trees  # here, so that reading a recorded shape does not import py_trees

    out: list[TreeNode] = []
    # iterative pre-order, so a deep tree does not reach the recursion limit
    stack = [root]
    while stack:
        node = stack.pop()
        attempts = timeout = None
        if isinstance(node, py_trees.decorators.Retry):
            attempts = int(node.num_failures)
        elif isinstance(node, py_trees.decorators.Timeout):
            timeout = float(node.duration)
        out.append(TreeNode(node_path(node), node.name, type(node).__name__,
                            None if node.parent is None else node_path(node.parent),
                            tuple(node_path(c) for c in node.children), attempts, timeout))
        stack.extend(reversed(node.children))
    return TreeShape(tuple(out))
