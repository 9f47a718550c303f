"""Handover trees from BehaviorTree.CPP v4 XML files (the format Groot2 edits), checked
against ``trees/registry.py`` and built as py_trees trees; and trees written back as XML.

Why our own loader, not ``py_trees.parsers``
--------------------------------------------
py_trees 2.6 ships an experimental BT.CPP-style parser
(``py_trees.parsers.behaviour_tree_xml.parse_behaviour_tree_xml``). It does not fit here:

* it builds only ``py_trees.ports.PortsMixin`` nodes (ports declared as ``INPUT_PORTS`` /
  ``OUTPUT_PORTS``, data through ``get_input``); our leaves are ``HandoverLeaf`` subclasses
  with blackboard clients on fixed keys under ``/handover``;
* its decorators are py_trees' own classes by name (``<Retry num_failures>``,
  ``<Timeout duration>``), so BT.CPP's ``<RetryUntilSuccessful num_attempts>`` is an
  "unsupported tag" and ``<Timeout msec>`` fails in the constructor: a file it reads is not
  one Groot2 knows, and the reverse;
* it renames every node after its parents (``Perceive`` becomes ``Deliver handover.Perceive``),
  and gives each subtree its own blackboard namespace, where the session, the recordings and
  the tests need the names as they are and one ``/handover`` namespace;
* it stops at the first problem with an exception and no line number (``xml.etree`` keeps
  none), passes unknown attributes on as constructor arguments, and has no way to make parts
  of a tree depend on the session configuration.

So this module parses with ``xml.parsers.expat`` (standard library; lxml is not installed and
not needed), which gives the line of every element and, from the source text, of every
attribute.

The file format
---------------
A BT.CPP v4 document: ``<root BTCPP_format="4" main_tree_to_execute="...">`` holding
``<BehaviorTree ID="...">`` elements (one root node each) and a ``<TreeNodesModel>`` that
declares the project's leaves and their ports for Groot2 (``tree_to_xml`` writes it; the
checker compares it with the registry). Nodes are written compactly, ``<Perceive .../>``, or
explicitly, ``<Action ID="Perceive" .../>``. Node types and how they map onto py_trees: see
``trees/registry.py``. On top of BT.CPP:

* **Ports.** A leaf's every port is given, bound to the blackboard key of its own name:
  ``observation="{observation}"``. The leaves' keys are fixed, so remapping a port to another
  key is an error, as are a key that is not in ``behaviours.common.KEYS`` and a literal value.
* **Configuration placeholders.** An attribute value ``$(name)`` is replaced, when the tree is
  loaded, by a value of the session configuration (``PLACEHOLDERS``)::

      $(grounder)            config.resolved_grounder: vlm, geometric or oracle
      $(vlm.attempts)        config.vlm.attempts
      $(vlm.timeout_msec)    config.vlm.timeout, in ms
      $(tree.grasp_attempts) config.tree.grasp_attempts
      $(tree.pick_attempts)  config.tree.pick_attempts
      $(tree.fetch_attempts) config.tree.fetch_attempts
      $(tree.serve_attempts) config.tree.serve_attempts
      $(tree.perceive_attempts) config.tree.perceive_attempts

  A placeholder is always the whole value; the checker makes sure its type suits the attribute
  (``num_attempts="$(grounder)"`` is an error). Groot2 shows and keeps it as text.
* **Load-time switches.** ``<SwitchN variable="$(...)" case_1="..." ... case_N="...">`` with
  N + 1 children (BT.CPP's SwitchN, the last child the default) is resolved when the tree is
  loaded: the child whose case equals the placeholder's value (else the default) takes the
  switch's place, and the switch leaves no node in the py_trees tree. Its variable must be a
  placeholder; a blackboard switch at run time is not supported.
* **Subtrees.** ``<SubTree ID="..." _autoremap="true"/>`` is replaced by a fresh copy of that
  BehaviorTree's root node (no node of its own). ``_autoremap="true"`` is required, as the
  tree and its subtrees share one blackboard; port remapping on a SubTree is not supported.
* BT.CPP scripting attributes (``_skipIf``, ``_onSuccess``, ...) are not supported;
  ``_description`` is allowed and ignored.

``check_tree`` reports every problem it finds with its line and never raises for bad content;
``load_tree`` raises ``TreeFileError`` (a ``ValueError``) listing them.

One module over 500 lines: parsing, checking (every problem with its line) and building
share one walk over the XML and one table of node types; the checker and the builder must agree
node by node, which is easiest to keep true when they sit together.
"""

from __future__ import annotations

import bisect
import difflib
import re
import xml.etree.ElementTree as ET
import xml.parsers.expat as expat
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_args

import py_trees

from behaviours.common import KEYS
from behaviours.context import NAMESPACE
from executive.config import GrounderName, SessionConfig
from trees.registry import (
    CONTROLS,
    LEAVES,
    NODES,
    SWITCH,
    NodeSpec,
    ValueType,
    format_number,
    node_id,
)

__all__ = [
    "PLACEHOLDERS",
    "Issue",
    "Placeholder",
    "TreeFileError",
    "check_tree",
    "check_tree_text",
    "load_tree",
    "load_tree_text",
    "read_tree_file",
    "tree_nodes_model",
    "tree_to_xml",
]


@dataclass(frozen=True)
class Issue:
    """One problem in a tree file: its line (1-based; 0 when the file could not be read) and
    what is wrong."""

    line: int
    message: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.message}"


class TreeFileError(ValueError):
    """A tree file that cannot be loaded; ``issues`` lists why."""

    def __init__(self, source: str, issues: list[Issue]) -> None:
        self.source = source
        self.issues = issues
        lines = "\n".join(f"{source}:{i.line}: {i.message}" for i in issues)
        super().__init__(f"{source}: {len(issues)} problem(s) in the tree file\n{lines}")


@dataclass(frozen=True)
class Placeholder:
    """A session-configuration value a tree file refers to as ``$(name)``."""

    name: str
    type: ValueType
    description: str
    value: Callable[[SessionConfig], str]


_GROUNDERS = tuple(g for g in get_args(GrounderName) if g != "auto")

PLACEHOLDERS: dict[str, Placeholder] = {p.name: p for p in (
    Placeholder("grounder", ValueType("enum", "std::string", choices=_GROUNDERS),
                "the grounder asked first (config.resolved_grounder)",
                lambda c: c.resolved_grounder),
    Placeholder("vlm.attempts", ValueType("int", "int", minimum=1),
                "questions asked of the VLM before falling back (config.vlm.attempts)",
                lambda c: str(c.vlm.attempts)),
    Placeholder("vlm.timeout_msec", ValueType("number", "unsigned", minimum=0, exclusive=True),
                "each VLM question's time bound, ms (config.vlm.timeout, s)",
                lambda c: format_number(round(c.vlm.timeout * 1000.0, 6))),
    Placeholder("tree.grasp_attempts", ValueType("int", "int", minimum=1),
                "grasps tried before giving up (config.tree.grasp_attempts)",
                lambda c: str(c.tree.grasp_attempts)),
    Placeholder("tree.pick_attempts", ValueType("int", "int", minimum=1),
                "picks from a fresh look before giving up (config.tree.pick_attempts)",
                lambda c: str(c.tree.pick_attempts)),
    Placeholder("tree.serve_attempts", ValueType("int", "int", minimum=1),
                "handover poses tried per grasp; a later one only after no carry reached the "
                "last (config.tree.serve_attempts)",
                lambda c: str(c.tree.serve_attempts)),
    Placeholder("tree.fetch_attempts", ValueType("int", "int", minimum=1),
                "fetches (pick, then carry) before giving up; a later one only after a drop in "
                "the carry (config.tree.fetch_attempts)",
                lambda c: str(c.tree.fetch_attempts)),
    Placeholder("tree.perceive_attempts", ValueType("int", "int", minimum=1),
                "detections tried per look (config.tree.perceive_attempts)",
                lambda c: str(c.tree.perceive_attempts)),
)}

# the checker and the builder recurse once per level; the handover tree is 9 deep
MAX_DEPTH = 64
_PLACEHOLDER = re.compile(r"\$\(([^()]*)\)")
_KEY_REF = re.compile(r"\{([^{}]*)\}")
_ATTRIBUTE = re.compile(rb"\s+([^\s=/>]+)\s*=\s*(?:\"[^\"]*\"|'[^']*')")
_EXPLICIT = ("Action", "Condition", "Control", "Decorator")
_SCRIPTING = ("_skipIf", "_failureIf", "_successIf", "_while", "_onHalted", "_onFailure",
              "_onSuccess", "_post")
_ANY_NODE = ("name", "_description")


# ---------------------------------------------------------------------------------------------
# Parsing with line numbers


@dataclass
class _Element:
    tag: str
    attrs: dict[str, str]
    line: int
    attr_lines: dict[str, int]
    children: list[_Element] = field(default_factory=list)

    def at(self, attr: str) -> int:
        """The line of an attribute (of the element when unknown)."""
        return self.attr_lines.get(attr, self.line)


class _Malformed(Exception):
    def __init__(self, line: int, message: str) -> None:
        super().__init__(message)
        self.line = line
        self.message = message


class _TooDeep(_Malformed):
    """Elements nested deeper than ``MAX_DEPTH``: the checker and builder recurse per level."""


def _parse(data: bytes) -> _Element:
    """The document's element tree, each element and attribute with its line."""
    line_starts = [0] + [m.end() for m in re.finditer(b"\n", data)]

    def line_of(offset: int) -> int:
        return bisect.bisect_right(line_starts, offset)

    parser = expat.ParserCreate()
    stack: list[_Element] = []
    roots: list[_Element] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        line = parser.CurrentLineNumber
        if len(stack) >= MAX_DEPTH:  # raised through expat, which stops parsing
            raise _TooDeep(line, f"elements nested deeper than {MAX_DEPTH} levels")
        attr_lines: dict[str, int] = {}
        offset = parser.CurrentByteIndex
        name = tag.encode("utf-8")
        if data[offset:offset + 1 + len(name)] == b"<" + name:
            pos = offset + 1 + len(name)
            while (m := _ATTRIBUTE.match(data, pos)) is not None:
                attr_lines[m.group(1).decode("utf-8", "replace")] = line_of(m.start(1))
                pos = m.end()
        element = _Element(tag, dict(attrs), line, attr_lines)
        (stack[-1].children if stack else roots).append(element)
        stack.append(element)

    def end(tag: str) -> None:
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        reason = expat.ErrorString(exc.code) if exc.code is not None else str(exc)
        raise _Malformed(exc.lineno or 1,
                         f"malformed XML: {reason} (column {exc.offset + 1})") from None
    return roots[0]


def _suggest(word: str, known: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else ""


def _known(word: str, known: Iterable[str]) -> str:
    """The close match, else the whole list."""
    return _suggest(word, known) or f" (known: {', '.join(known)})"


def _placeholder(text: str) -> str | None:
    """The name in a ``$(name)`` value; ValueError for a placeholder inside other text."""
    m = _PLACEHOLDER.fullmatch(text.strip())
    if m:
        return m.group(1).strip()
    if "$(" in text:
        raise ValueError("a configuration placeholder $(...) must be the whole value")
    return None


def _node_type(el: _Element) -> tuple[str | None, dict[str, str]]:
    """The node type of a tree element and its attributes but ``ID`` (explicit form)."""
    attrs = dict(el.attrs)
    if el.tag in _EXPLICIT:
        return attrs.pop("ID", None), attrs
    return el.tag, attrs


def _label(type_id: str, attrs: dict[str, str]) -> str:
    name = attrs.get("name")
    return f'{type_id} "{name}"' if name else type_id


# ---------------------------------------------------------------------------------------------
# Checking


class _Document:
    """A parsed document: its trees by ID and the tree to load."""

    def __init__(self, root: _Element) -> None:
        self.root = root
        self.trees: dict[str, _Element] = {}
        self.models: list[_Element] = []
        self.main: str | None = None


class _Checker:
    def __init__(self) -> None:
        self.issues: list[Issue] = []
        self.doc: _Document | None = None
        self.refs: dict[str, list[tuple[str, int]]] = {}  # tree -> subtrees it names
        self.used: dict[str, int] = {}  # leaf type -> first line using it
        self._tree = ""

    def add(self, line: int, message: str) -> None:
        self.issues.append(Issue(line, message))

    def run(self, data: bytes) -> list[Issue]:
        try:
            root = _parse(data)
        except _Malformed as exc:
            self.add(exc.line, exc.message)
            return self.issues
        self.document(root)
        return sorted(self.issues, key=lambda i: i.line)

    # the document ------------------------------------------------------------------------

    def document(self, root: _Element) -> None:
        if root.tag != "root":
            self.add(root.line, f"the document element must be <root>, not <{root.tag}>")
            return
        doc = self.doc = _Document(root)
        fmt = root.attrs.get("BTCPP_format")
        if fmt is None:
            self.add(root.line, '<root> needs BTCPP_format="4"')
        elif fmt.strip() != "4":
            self.add(root.at("BTCPP_format"),
                     f'BTCPP_format is "{fmt}": only version 4 files are read')
        for attr in root.attrs:
            if attr not in ("BTCPP_format", "main_tree_to_execute"):
                self.add(root.at(attr), f"<root> has no attribute '{attr}'")
        for child in root.children:
            if child.tag == "BehaviorTree":
                tree_id = child.attrs.get("ID")
                if not tree_id:
                    self.add(child.line, "<BehaviorTree> needs an ID")
                elif tree_id in doc.trees:
                    self.add(child.at("ID"), f"a second BehaviorTree with ID '{tree_id}' "
                             f"(the first is on line {doc.trees[tree_id].line})")
                else:
                    doc.trees[tree_id] = child
            elif child.tag == "TreeNodesModel":
                doc.models.append(child)
            else:
                self.add(child.line, f"unknown element <{child.tag}> in <root> (expected "
                         "BehaviorTree or TreeNodesModel; Include is not supported)")
        main = root.attrs.get("main_tree_to_execute")
        if main is not None:
            if main not in doc.trees:
                self.add(root.at("main_tree_to_execute"), "main_tree_to_execute names no "
                         f"BehaviorTree: '{main}'{_suggest(main, doc.trees)}")
            else:
                doc.main = main
        elif len(doc.trees) == 1:
            doc.main = next(iter(doc.trees))
        elif not doc.trees:
            self.add(root.line, "the file holds no <BehaviorTree>")
        else:
            self.add(root.line, "<root> needs main_tree_to_execute: the file holds "
                     f"{len(doc.trees)} trees")
        for tree_id, tree in doc.trees.items():
            self.behavior_tree(tree_id, tree)
        self.cycles()
        self.model(root)

    def behavior_tree(self, tree_id: str, tree: _Element) -> None:
        self._tree = tree_id
        self.refs.setdefault(tree_id, [])
        for attr in tree.attrs:
            if attr not in ("ID", "_description"):
                self.add(tree.at(attr), f"BehaviorTree '{tree_id}' has no attribute '{attr}' "
                         "(subtree ports are not supported)")
        if len(tree.children) != 1:
            line = tree.children[1].line if len(tree.children) > 1 else tree.line
            self.add(line, f"BehaviorTree '{tree_id}' must hold exactly one root node, it "
                     f"holds {len(tree.children)}")
        for child in tree.children:
            self.node(child)

    def cycles(self) -> None:
        reported: set[tuple[str, int]] = set()

        def visit(tree_id: str, path: list[str]) -> None:
            for target, line in self.refs.get(tree_id, []):
                if target in path:
                    if (target, line) not in reported:
                        reported.add((target, line))
                        loop = " -> ".join([*path[path.index(target):], target])
                        self.add(line, f"SubTree '{target}' includes itself ({loop})")
                elif target in self.refs:
                    visit(target, [*path, target])

        for tree_id in self.refs:
            visit(tree_id, [tree_id])

    # nodes -------------------------------------------------------------------------------

    def node(self, el: _Element) -> None:
        type_id, attrs = _node_type(el)
        if type_id is None:
            self.add(el.line, f"<{el.tag}> needs an ID attribute (the node type)")
        elif SWITCH.fullmatch(type_id):
            self.switch(el, type_id, attrs)
        elif type_id == "SubTree":
            self.subtree(el, attrs)
        elif type_id in NODES:
            self.known(el, NODES[type_id], attrs)
        else:
            known = [*NODES, *(f"Switch{n}" for n in range(2, 7))]
            self.add(el.line, f"unknown node type '{type_id}'{_suggest(type_id, known)}")
        for child in el.children:
            self.node(child)

    def known(self, el: _Element, spec: NodeSpec, attrs: dict[str, str]) -> None:
        label = _label(spec.id, attrs)
        if el.tag in _EXPLICIT:
            wanted = ("Action", "Condition") if spec.is_leaf else (spec.category,)
            if el.tag not in wanted:
                self.add(el.line, f"{spec.id} is a {spec.category} node, not <{el.tag}>")
        if spec.is_leaf:
            self.used.setdefault(spec.id, el.line)
        names = {p.name for p in spec.ports} | {p.name for p in spec.params}
        self.unknown_attributes(el, attrs, label, names)
        for port in spec.ports:
            if port.name not in attrs:
                self.add(el.line, f"{label} is missing port '{port.name}' ({port.direction} "
                         f"{port.type}: bind it to {{{port.key}}})")
                continue
            value, line = attrs[port.name], el.at(port.name)
            m = _KEY_REF.fullmatch(value.strip())
            if m is None:
                self.add(line, f"{label}: port '{port.name}' must be bound to a blackboard "
                         f"key, {{{port.key}}}, not '{value}'")
            elif (key := m.group(1).strip()) not in KEYS:
                self.add(line, f"{label}: port '{port.name}' is bound to unknown blackboard "
                         f"key '{key}'{_suggest(key, KEYS)}")
            elif key != port.key:
                self.add(line, f"{label}: port '{port.name}' is bound to {{{key}}}, but "
                         f"{spec.id} uses the key '{port.key}' (remapping is not supported)")
        for param in spec.params:
            if param.name in attrs:
                self.value(attrs[param.name], param.type, el.at(param.name),
                           f"{label}: attribute '{param.name}'")
            elif param.required:
                self.add(el.line, f"{label} is missing attribute '{param.name}' "
                         f"({param.type.describe()})")
        self.children(el, label, spec.min_children, spec.max_children)

    def unknown_attributes(self, el: _Element, attrs: dict[str, str], label: str,
                           names: set[str]) -> None:
        for attr in attrs:
            if attr in names or attr in _ANY_NODE:
                continue
            if attr in _SCRIPTING:
                self.add(el.at(attr), f"{label}: '{attr}' (BT.CPP scripting) is not supported")
            else:
                known = ", ".join(sorted(names)) or "none but name"
                self.add(el.at(attr), f"{label} has no port or attribute '{attr}'"
                         f"{_suggest(attr, names)} (it has: {known})")

    def children(self, el: _Element, label: str, least: int, most: int | None) -> None:
        n = len(el.children)
        if n < least:
            self.add(el.line, f"{label} needs {'one child' if most == 1 else 'a child'}, it has "
                     "none")
        elif most is not None and n > most:
            allowed = "no children" if most == 0 else "one child" if most == 1 else \
                f"{most} children"
            self.add(el.children[most].line, f"{label} takes {allowed}, it has {n}")

    def value(self, text: str, kind: ValueType, line: int, what: str) -> None:
        try:
            name = _placeholder(text)
        except ValueError as exc:
            self.add(line, f"{what} is '{text}': {exc}")
            return
        if name is not None:
            placeholder = PLACEHOLDERS.get(name)
            if placeholder is None:
                self.add(line, f"{what}: unknown configuration placeholder $({name})"
                         f"{_known(name, PLACEHOLDERS)}")
            elif not kind.accepts(placeholder.type):
                self.add(line, f"{what} is $({name}), {placeholder.type.describe()}: it "
                         f"{'needs' if kind.kind != 'enum' else 'must be'} {kind.describe()}")
            return
        try:
            kind.parse(text)
        except ValueError as exc:
            self.add(line, f"{what} is '{text}': {exc}")

    def subtree(self, el: _Element, attrs: dict[str, str]) -> None:
        label = _label("SubTree", attrs)
        assert self.doc is not None
        target = attrs.get("ID")
        if not target:
            self.add(el.line, "SubTree needs an ID (the BehaviorTree it includes)")
        elif target not in self.doc.trees:
            self.add(el.at("ID"), f"SubTree: no BehaviorTree with ID '{target}'"
                     f"{_suggest(target, self.doc.trees)}")
        else:
            self.refs.setdefault(self._tree, []).append((target, el.line))
            label = f"SubTree '{target}'"
        if attrs.get("_autoremap", "").strip().lower() != "true":
            self.add(el.at("_autoremap"), f'{label} needs _autoremap="true": the tree and its '
                     f"subtrees share one blackboard ({NAMESPACE})")
        for attr in attrs:
            if attr in ("ID", "_autoremap", *_ANY_NODE):
                continue
            if attr in _SCRIPTING:
                self.add(el.at(attr), f"{label}: '{attr}' (BT.CPP scripting) is not supported")
            else:
                self.add(el.at(attr), f"{label}: port remapping on a SubTree is not supported "
                         f"('{attr}')")
        self.children(el, label, 0, 0)

    def switch(self, el: _Element, type_id: str, attrs: dict[str, str]) -> None:
        label = _label(type_id, attrs)
        cases = int(type_id[len("Switch"):])
        names = {"variable", *(f"case_{i}" for i in range(1, cases + 1))}
        self.unknown_attributes(el, attrs, label, names)
        placeholder: Placeholder | None = None
        variable = attrs.get("variable")
        if variable is None:
            self.add(el.line, f"{label} is missing attribute 'variable' (a configuration "
                     "placeholder such as $(grounder))")
        else:
            try:
                name = _placeholder(variable)
            except ValueError as exc:
                name = None
                self.add(el.at("variable"), f"{label}: variable is '{variable}': {exc}")
            else:
                if name is None:
                    self.add(el.at("variable"), f"{label}: variable must be a configuration "
                             f"placeholder such as $(grounder), not '{variable}' (switches "
                             "are resolved when the tree is loaded)")
                elif name not in PLACEHOLDERS:
                    self.add(el.at("variable"), f"{label}: unknown configuration placeholder "
                             f"$({name}){_known(name, PLACEHOLDERS)}")
                else:
                    placeholder = PLACEHOLDERS[name]
        for i in range(1, cases + 1):
            case = f"case_{i}"
            if case not in attrs:
                self.add(el.line, f"{label} is missing attribute '{case}'")
            elif placeholder is not None and placeholder.type.kind != "string":
                try:
                    placeholder.type.parse(attrs[case])
                except ValueError:
                    self.add(el.at(case), f"{label}: {case} '{attrs[case]}' is never chosen: "
                             f"$({placeholder.name}) is {placeholder.type.describe()}")
        if len(el.children) != cases + 1:
            self.add(el.line, f"{label} needs {cases + 1} children ({cases} cases and the "
                     f"default), it has {len(el.children)}")

    # the model for Groot2 ----------------------------------------------------------------

    def model(self, root: _Element) -> None:
        assert self.doc is not None
        if not self.doc.models:
            if self.used:
                self.add(root.line, "no <TreeNodesModel>: Groot2 would not know the ports of "
                         f"{', '.join(sorted(self.used))}")
            return
        for extra in self.doc.models[1:]:
            self.add(extra.line, f"a second <TreeNodesModel> (the first is on line "
                     f"{self.doc.models[0].line})")
        declared: dict[str, _Element] = {}
        for entry in self.doc.models[0].children:
            entry_id = entry.attrs.get("ID")
            if not entry_id:
                self.add(entry.line, f"<{entry.tag}> in <TreeNodesModel> needs an ID")
                continue
            if entry_id in declared:
                self.add(entry.line, f"<TreeNodesModel> declares {entry_id} twice (also on "
                         f"line {declared[entry_id].line})")
                continue
            declared[entry_id] = entry
            if entry_id in LEAVES:
                self.model_entry(entry, LEAVES[entry_id])
            elif entry.tag == "SubTree" and entry_id in self.doc.trees:
                pass  # Groot2 may list the file's own subtrees
            elif entry_id in CONTROLS or SWITCH.fullmatch(entry_id):
                self.add(entry.line, f"<TreeNodesModel> declares {entry_id}, a built-in node "
                         "(declare only the project's leaves)")
            else:
                self.add(entry.line, f"<TreeNodesModel> declares unknown node type "
                         f"'{entry_id}'{_suggest(entry_id, LEAVES)}")
        for leaf, line in sorted(self.used.items(), key=lambda kv: kv[1]):
            if leaf not in declared:
                self.add(line, f"{leaf} is not declared in <TreeNodesModel> (Groot2 would not "
                         "know its ports)")

    def model_entry(self, entry: _Element, spec: NodeSpec) -> None:
        where = f"<TreeNodesModel> {spec.id}"
        if entry.tag != spec.category:
            self.add(entry.line, f"{where} is declared as <{entry.tag}>, it is an "
                     f"<{spec.category}>")
        for attr in entry.attrs:
            if attr not in ("ID", "editable"):
                self.add(entry.at(attr), f"{where} has no attribute '{attr}'")
        expected = {name: (tag, kind, default) for name, tag, kind, default in _model_ports(spec)}
        seen: set[str] = set()
        for port in entry.children:
            name = port.attrs.get("name", "")
            if port.tag not in ("input_port", "output_port", "inout_port"):
                self.add(port.line, f"{where}: unknown element <{port.tag}>")
                continue
            if name not in expected:
                self.add(port.line, f"{where} declares port '{name}', which {spec.id} does not "
                         f"have{_suggest(name, expected)}")
                continue
            seen.add(name)
            tag, kind, default = expected[name]
            if port.tag != tag:
                self.add(port.line, f"{where}: port '{name}' is an {tag}, not an {port.tag}")
            if port.attrs.get("type", "") != kind:
                self.add(port.at("type"), f"{where}: port '{name}' has type '{kind}', not "
                         f"'{port.attrs.get('type', '')}'")
            if port.attrs.get("default") != default:
                self.add(port.at("default") if "default" in port.attrs else port.line,
                         f"{where}: port '{name}' has "
                         f"{'no default' if default is None else f'default {default!r}'}, "
                         f"not {port.attrs.get('default')!r}")
        for name in expected:
            if name not in seen:
                self.add(entry.line, f"{where} does not declare port '{name}'")


def _model_ports(spec: NodeSpec) -> list[tuple[str, str, str, str | None]]:
    """A leaf's ports as a TreeNodesModel declares them: name, element, type, default."""
    out: list[tuple[str, str, str, str | None]] = [
        (p.name, p.xml_tag, p.type, None) for p in spec.ports]
    out += [(p.name, "input_port", p.type.cpp, None if p.required else p.type.format(p.default))
            for p in spec.params]
    return out


def _read(path: str | Path) -> bytes:
    return Path(path).read_bytes()


def read_tree_file(path: str | Path) -> bytes:
    """The bytes of the tree file at ``path``, refused before any checking when they cannot be
    read safely: a folder or other non-regular file, more than 1 MiB, or elements nested deeper
    than ``MAX_DEPTH``.

    Raises
    ------
    TreeFileError
        With one issue saying why (its line: 0, or where the nesting goes too deep).
    """
    from executive.safe_load import ConfigFileError, read_bytes

    try:
        data = read_bytes(path, what="tree file")
    except ConfigFileError as exc:
        raise TreeFileError(str(path), [Issue(0, str(exc))]) from None
    try:
        _parse(data)
    except _TooDeep as exc:
        raise TreeFileError(str(path), [Issue(exc.line, exc.message)]) from None
    except _Malformed:
        pass  # reported, with the other problems, by the checker
    return data


def check_tree_text(text: str | bytes) -> list[Issue]:
    """Every problem in a tree file's text, each with its line, in line order."""
    data = text.encode("utf-8") if isinstance(text, str) else text
    return _Checker().run(data)


def check_tree(path: str | Path) -> list[Issue]:
    """Every problem in the tree file at ``path``: malformed XML, unknown node types, missing
    or mistyped ports and attributes, ports bound to unknown blackboard keys, a model that does
    not match the registry... each with its line. Never raises: a file that cannot be read is
    one issue on line 0."""
    try:
        data = read_tree_file(path)
    except TreeFileError as exc:
        return exc.issues
    return check_tree_text(data)


# ---------------------------------------------------------------------------------------------
# Building


class _Builder:
    def __init__(self, doc: _Document, config: SessionConfig) -> None:
        self.doc = doc
        self.config = config

    def tree(self, tree_id: str) -> py_trees.behaviour.Behaviour:
        return self.node(self.doc.trees[tree_id].children[0])

    def value(self, el: _Element, attr: str, kind: ValueType) -> Any:
        text = el.attrs[attr]
        name = _placeholder(text)
        if name is not None:
            text = PLACEHOLDERS[name].value(self.config)
        try:
            return kind.parse(text)
        except ValueError as exc:
            shown = f"$({name}) = '{text}'" if name is not None else f"'{text}'"
            raise TreeFileError("", [Issue(el.at(attr), f"attribute '{attr}' is {shown}: "
                                           f"{exc}")]) from None

    def node(self, el: _Element) -> py_trees.behaviour.Behaviour:
        type_id, attrs = _node_type(el)
        assert type_id is not None  # checked
        if SWITCH.fullmatch(type_id):
            chosen = self.value(el, "variable", ValueType("string", "std::string"))
            cases = [attrs[f"case_{i}"].strip() for i in range(1, len(el.children))]
            index = cases.index(chosen) if chosen in cases else len(cases)
            return self.node(el.children[index])
        if type_id == "SubTree":
            return self.tree(attrs["ID"])
        spec = NODES[type_id]
        assert spec.build is not None
        name = attrs.get("name") or type_id
        kwargs = {p.name: self.value(el, p.name, p.type) for p in spec.params if p.name in attrs}
        if spec.is_leaf:
            return spec.build(name, **kwargs)
        children = [self.node(child) for child in el.children]
        if spec.category == "Decorator":
            return spec.build(name, children[0], **kwargs)
        return spec.build(name, children)


def load_tree_text(text: str | bytes, config: SessionConfig | None = None,
                   tree_id: str | None = None,
                   source: str = "<string>") -> py_trees.behaviour.Behaviour:
    """Like ``load_tree``, from the file's text; ``source`` names it in errors."""
    data = text.encode("utf-8") if isinstance(text, str) else text
    checker = _Checker()
    issues = checker.run(data)
    if issues:
        raise TreeFileError(source, issues)
    doc = checker.doc
    assert doc is not None and doc.main is not None
    tree_id = tree_id or doc.main
    if tree_id not in doc.trees:
        raise TreeFileError(source, [Issue(0, f"no BehaviorTree with ID '{tree_id}'"
                                              f"{_suggest(tree_id, doc.trees)}")])
    try:
        return _Builder(doc, config or SessionConfig()).tree(tree_id)
    except TreeFileError as exc:
        raise TreeFileError(source, exc.issues) from None


def load_tree(path: str | Path, config: SessionConfig | None = None,
              tree_id: str | None = None) -> py_trees.behaviour.Behaviour:
    """The py_trees tree of the file at ``path`` for ``config`` (default: ``SessionConfig()``):
    its ``main_tree_to_execute``, or the BehaviorTree ``tree_id``. Raises ``TreeFileError``
    listing every problem ``check_tree`` finds (and OSError when the file cannot be read)."""
    return load_tree_text(_read(path), config, tree_id, source=str(path))


# ---------------------------------------------------------------------------------------------
# Writing


def tree_nodes_model() -> ET.Element:
    """The ``<TreeNodesModel>`` of every leaf in the registry, for Groot2."""
    model = ET.Element("TreeNodesModel")
    for spec in LEAVES.values():
        entry = ET.SubElement(model, spec.category, {"ID": spec.id})
        descriptions = [p.description for p in spec.ports] + [p.description or p.type.describe()
                                                               for p in spec.params]
        for (name, tag, kind, default), text in zip(_model_ports(spec), descriptions,
                                                    strict=True):
            port = ET.SubElement(entry, tag, {"name": name, "type": kind})
            if default is not None:
                port.set("default", default)
            port.text = text
    return model


def _xml_node(node: py_trees.behaviour.Behaviour) -> ET.Element:
    spec = NODES[node_id(node)]
    el = ET.Element(spec.id, {"name": node.name})
    for param in spec.params:
        value = getattr(node, param.attr)
        if spec.id == "Timeout":  # py_trees holds seconds, BT.CPP milliseconds
            value = round(value * 1000.0, 6)
        el.set(param.name, param.type.format(value))
    for port in spec.ports:
        el.set(port.name, f"{{{port.key}}}")
    for child in node.children:
        el.append(_xml_node(child))
    return el


def tree_to_xml(root: py_trees.behaviour.Behaviour, tree_id: str = "Handover") -> str:
    """A py_trees tree built from the registry's node types as a BehaviorTree.CPP v4 document
    (one BehaviorTree, every value literal, and the TreeNodesModel), which ``load_tree`` reads
    back to the same tree. ValueError for a node no tree-file type builds."""
    doc = ET.Element("root", {"BTCPP_format": "4", "main_tree_to_execute": tree_id})
    tree = ET.SubElement(doc, "BehaviorTree", {"ID": tree_id})
    tree.append(_xml_node(root))
    doc.append(tree_nodes_model())
    ET.indent(doc, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(doc, "unicode") + "\n"

