"""Renderings of a behaviour tree: indented text, Graphviz source and images, and replays.

Everything is drawn from a tree's shape (`executive.tree_shape.TreeShape`, what
``tree.json`` holds), so a live tree and a recorded one replayed from its
``transitions.jsonl`` render identically. Statuses, when given, map a node's path (as
`executive.tree_shape.node_path` gives it) to ``(status, feedback message)``; a node missing
from the map is drawn INVALID.

Formats: ``unicode`` (text, no colour codes), ``dot`` (Graphviz source, top down), ``svg`` and
``png`` (that source through Graphviz's ``dot`` program) and ``xml`` (the tree as the tree
loader reads it; `trees.loader.tree_to_xml`).
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import py_trees

from executive.transitions import Transition, apply_tick, statuses_at
from executive.tree_shape import TreeNode, TreeShape, node_path, tree_shape

FORMATS = ("unicode", "dot", "svg", "png", "xml")
STRUCTURE_FORMATS = ("unicode", "dot")

Statuses = Mapping[str, tuple[str, str]]

#: Status -> its mark in the text tree (py_trees' own symbols, no colour).
STATUS_MARKS = {"SUCCESS": "✓", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}
#: Status -> (fill, border) colour of its node in the Graphviz rendering.
STATUS_COLOURS = {
    "SUCCESS": ("#b7e1a1", "#2e7d32"),
    "FAILURE": ("#f4a6a6", "#c62828"),
    "RUNNING": ("#ffe08a", "#b8860b"),
    "INVALID": ("#eeeeee", "#9e9e9e"),
}
#: Kind -> (dot shape, extra style, label symbol, fill colour without statuses).
_KIND_STYLE = {
    "sequence": ("box", "", "→", "#ffcc80"),
    "selector": ("octagon", "", "?", "#80deea"),
    "parallel": ("parallelogram", "", "⇉", "#fff59d"),
    "composite": ("box", "", "", "#e0e0e0"),
    "decorator": ("ellipse", "", "", "#f8f8ff"),
    "leaf": ("box", "rounded,", "", "#ffffff"),
}
DOT_TIMEOUT = 30.0  # [s] for one run of Graphviz's dot


class GraphvizMissingError(RuntimeError):
    """Graphviz's ``dot`` program is not on the PATH."""

    def __init__(self, message: str | None = None) -> None:
        super().__init__(message or (
            "rendering svg/png needs Graphviz's `dot` program, which is not on the PATH; "
            "install Graphviz (Debian/Ubuntu: sudo apt-get install graphviz; macOS: "
            "brew install graphviz) or use the 'dot' format and render it elsewhere"))


# --------------------------------------------------------------------------- node kinds

def _subclass_names(*bases: type) -> set[str]:
    names: set[str] = set()
    todo = list(bases)
    while todo:
        cls = todo.pop()
        if cls.__name__ not in names:
            names.add(cls.__name__)
            todo.extend(cls.__subclasses__())
    return names


def node_kind(type_name: str, n_children: int) -> str:
    """``sequence``, ``selector``, ``parallel``, ``composite``, ``decorator`` or ``leaf``
    for a node of class ``type_name``: by the py_trees class (or any imported subclass) of
    that name; an unknown class by its number of children."""
    if type_name in _subclass_names(py_trees.composites.Sequence):
        return "sequence"
    if type_name in _subclass_names(py_trees.composites.Selector) | {"Fallback"}:
        return "selector"
    if type_name in _subclass_names(py_trees.composites.Parallel):
        return "parallel"
    if type_name in _subclass_names(py_trees.composites.Composite):
        return "composite"
    if type_name in _subclass_names(py_trees.decorators.Decorator):
        return "decorator"
    if n_children == 0:
        return "leaf"
    return "decorator" if n_children == 1 else "composite"


# --------------------------------------------------------------------------- structure

def _walk(shape: TreeShape) -> list[tuple[TreeNode, int, list[bool]]]:
    """(node, depth, for each ancestor level below the root and the node itself: whether it
    is its parent's last child) in depth-first order from the root."""
    out: list[tuple[TreeNode, int, list[bool]]] = []
    # iterative pre-order: a deep tree must not reach the recursion limit
    stack: list[tuple[TreeNode, list[bool]]] = [(shape.root, [])]
    while stack:
        node, lasts = stack.pop()
        out.append((node, len(lasts), lasts))
        n = len(node.children)
        stack.extend((shape.node(child), [*lasts, i == n - 1])
                     for i, child in reversed(list(enumerate(node.children))))
    return out


def _status(statuses: Statuses | None, path: str) -> tuple[str, str]:
    status, message = (statuses or {}).get(path, ("INVALID", ""))
    status = str(getattr(status, "value", status))  # a py_trees Status or its value
    return status, str(message or "")


def live_statuses(root: py_trees.behaviour.Behaviour) -> dict[str, tuple[str, str]]:
    """Each node's current (status, feedback message), keyed by node path."""
    return {node_path(node): (node.status.value, str(node.feedback_message or ""))
            for node in root.iterate()}


def bounds_text(node: TreeNode) -> str:
    """A retry's tries and a timeout's bound: ``"up to 3 tries"``, ``"20 s bound"``; "" for
    other nodes."""
    if node.num_attempts is not None:
        n = node.num_attempts
        return f"up to {n} {'try' if n == 1 else 'tries'}"
    if node.timeout_s is not None:
        return f"{node.timeout_s:g} s bound"
    return ""


def activity_text(a: NodeActivity | None) -> str:
    """``"2 runs, 6.30 s"``: how often a node ran and its simulated time RUNNING."""
    if a is None or not a.runs:
        return ""
    return f"{a.runs} {'run' if a.runs == 1 else 'runs'}, {a.sim_s:.2f} s"


def _unicode(shape: TreeShape, statuses: Statuses | None,
             activity: Mapping[str, NodeActivity] | None = None) -> str:
    rows = []
    for entry, depth, lasts in _walk(shape):
        prefix = "".join("    " if last else "│   " for last in lasts[:-1])
        if depth:
            prefix += "└── " if lasts[-1] else "├── "
        bounds = bounds_text(entry)
        rows.append((entry.path, f"{prefix}{entry.name} ({entry.type})"
                                    + (f" {bounds}" if bounds else "")))
    if statuses is None:
        return "\n".join(text for _, text in rows) + "\n"
    width = max(len(text) for _, text in rows)
    # how often each node ran, in a column of its own before the status
    ran = {path: activity_text((activity or {}).get(path)) for path, _ in rows}
    ran_width = max(len(r) for r in ran.values())
    lines = []
    for path, text in rows:
        status, message = _status(statuses, path)
        mark = STATUS_MARKS.get(status, "?")
        line = f"{text.ljust(width)}  "
        if ran_width:
            line += f"{ran[path].rjust(ran_width)}  "
        line += f"{mark} {status}"
        if message:
            line += f" — {' '.join(message.split())}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def _dot_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _dot(shape: TreeShape, statuses: Statuses | None,
         activity: Mapping[str, NodeActivity] | None = None, legend: bool = True) -> str:
    walk = _walk(shape)
    ids = {entry.path: f"n{i}" for i, (entry, _, _) in enumerate(walk)}
    root_name = walk[0][0].name
    lines = [
        f"digraph {_dot_string(root_name)} {{",
        '    graph [rankdir=TB, ordering=out, nodesep=0.3, ranksep=0.45, '
        'fontname="Helvetica"];',
        '    node [fontname="Helvetica", fontsize=11, style=filled, penwidth=1.2];',
        "    edge [arrowsize=0.6];",
    ]
    for entry, _, _ in walk:
        kind = node_kind(entry.type, len(entry.children))
        box, style, symbol, fill = _KIND_STYLE[kind]
        name, type_name = entry.name, entry.type
        bounds = bounds_text(entry)
        if symbol:
            label = f"{symbol} {name}"
        elif kind == "leaf" and type_name == name:
            label = name
        elif bounds:
            label = f"{name}\n({type_name}, {bounds})"
        else:
            label = f"{name}\n({type_name})"
        ran = activity_text((activity or {}).get(entry.path))
        if ran:
            label += f"\n{ran}"
        attrs = [f"label={_dot_string(label)}", f"shape={box}",
                 f'style="{style}filled"']
        tooltip = f"{entry.path} ({type_name})"
        if statuses is None:
            attrs += [f'fillcolor="{fill}"', 'color="#555555"']
        else:
            status, message = _status(statuses, entry.path)
            fill, border = STATUS_COLOURS.get(status, ("#ffffff", "#000000"))
            attrs += [f'fillcolor="{fill}"', f'color="{border}"']
            tooltip += f": {status}" + (f" — {message}" if message else "")
        if ran:
            tooltip += f" ({ran} running)"
        attrs.append(f"tooltip={_dot_string(tooltip)}")
        lines.append(f"    {ids[entry.path]} [{', '.join(attrs)}];")
    for entry, _, _ in walk:
        for child in entry.children:
            lines.append(f"    {ids[entry.path]} -> {ids[child]};")
    if legend:
        deepest = max(walk, key=lambda w: w[1])[0].path
        lines += _dot_legend(statuses is not None, below=ids[deepest])
    lines.append("}")
    return "\n".join(lines) + "\n"


#: The legend's node kinds, in the order drawn.
LEGEND_KINDS = (("sequence", "Sequence"), ("selector", "Fallback (Selector)"),
                ("parallel", "Parallel"), ("decorator", "Decorator (Retry, Timeout)"),
                ("leaf", "Leaf"))


def _dot_legend(with_statuses: bool, below: str) -> list[str]:
    """A boxed key of node shapes (and of status colours when the nodes are coloured), in a
    row of its own under node ``below``; its node ids are ``legend_*``, never ``n<i>``."""
    items = []
    for kind, text in LEGEND_KINDS:
        shape, style, symbol, fill = _KIND_STYLE[kind]
        label = f"{symbol} {text}" if symbol else text
        # coloured by status, the tree's fills are no longer the kinds'
        items.append((f"legend_{kind}", label, shape, style,
                      "#ffffff" if with_statuses else fill, "#555555"))
    if with_statuses:
        for status, (fill, border) in STATUS_COLOURS.items():
            label = f"{STATUS_MARKS[status]} {status}"
            items.append((f"legend_{status.lower()}", label, "box", "rounded,", fill, border))
    out = ['    subgraph cluster_legend {',
           '        label="legend"; fontsize=10; style="rounded"; color="#bbbbbb";',
           '        node [fontsize=9, height=0.3, margin="0.08,0.03"];']
    for node_id, label, shape, style, fill, border in items:
        out.append(f'        {node_id} [label={_dot_string(label)}, shape={shape}, '
                   f'style="{style}filled", fillcolor="{fill}", color="{border}"];')
    out.append(f"        {{rank=same; {'; '.join(i[0] for i in items)};}}")
    out.append("        " + " -> ".join(i[0] for i in items) + " [style=invis];")
    out.append("    }")
    out.append(f"    {below} -> {items[0][0]} [style=invis];")  # the key below the tree
    return out


def render_structure(shape: TreeShape, statuses: Statuses | None = None,
                     fmt: str = "unicode",
                     activity: Mapping[str, NodeActivity] | None = None) -> str:
    """Render a tree's shape as ``unicode`` text or ``dot`` source (with a legend
    of the shapes and colours), with each node's status when ``statuses`` is given, and how
    often it ran and for how long with ``activity`` (`node_activity`)."""
    if fmt == "unicode":
        return _unicode(shape, statuses, activity)
    if fmt == "dot":
        return _dot(shape, statuses, activity)
    raise ValueError(f"unknown format {fmt!r} for a tree structure; known formats: "
                     f"{', '.join(STRUCTURE_FORMATS)}")


# --------------------------------------------------------------------------- images

def render_dot(source: str, fmt: str) -> str | bytes:
    """Run Graphviz's ``dot`` on ``source``: ``svg`` gives text, ``png`` bytes."""
    if fmt not in ("svg", "png"):
        raise ValueError(f"unknown image format {fmt!r}; known formats: svg, png")
    dot = shutil.which("dot")
    if dot is None:
        raise GraphvizMissingError()
    try:
        done = subprocess.run([dot, f"-T{fmt}"], input=source.encode(), capture_output=True,
                              timeout=DOT_TIMEOUT, check=False)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"Graphviz's dot took over {DOT_TIMEOUT:g} s") from None
    except OSError as exc:
        raise GraphvizMissingError(f"could not run Graphviz's dot ({dot}): {exc}") from None
    if done.returncode != 0:
        raise RuntimeError(f"Graphviz's dot failed (exit {done.returncode}): "
                           f"{done.stderr.decode(errors='replace').strip()}")
    return done.stdout.decode() if fmt == "svg" else done.stdout


def render_outline(shape: TreeShape, fmt: str,
                   statuses: Statuses | None = None,
                   activity: Mapping[str, NodeActivity] | None = None) -> str | bytes:
    """A tree's shape in ``unicode``, ``dot``, ``svg`` or ``png`` (bytes): what `render_tree`
    gives for the built tree, from its shape alone (`executive.tree_outline`)."""
    if fmt in STRUCTURE_FORMATS:
        return render_structure(shape, statuses, fmt, activity)
    if fmt in ("svg", "png"):
        return render_dot(render_structure(shape, statuses, "dot", activity), fmt)
    raise ValueError(f"unknown format {fmt!r} for a tree structure; known formats: "
                     "unicode, dot, svg, png")


# --------------------------------------------------------------------------- live trees

def render_tree(root: py_trees.behaviour.Behaviour, fmt: str,
                statuses: Statuses | None = None) -> str | bytes:
    """Render a tree in one of `FORMATS`; ``png`` gives bytes, every other format text.

    ``statuses`` (node path -> (status, message)) marks and colours the nodes in the
    ``unicode``, ``dot``, ``svg`` and ``png`` renderings (`live_statuses` gives the tree's
    own); ``xml`` ignores them.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; known formats: {', '.join(FORMATS)}")
    if fmt == "xml":
        try:
            from trees.loader import tree_to_xml
        except ImportError as exc:
            raise RuntimeError(
                f"the xml format needs trees.loader.tree_to_xml, which is unavailable: {exc}"
            ) from None
        return str(tree_to_xml(root))
    return render_outline(tree_shape(root), fmt, statuses)


# --------------------------------------------------------------------------- replays

def replay_frames(shape: TreeShape,
                  transitions: Iterable[Transition]) -> list[tuple[float, int, str]]:
    """One frame per tick that had transitions, in time order: (platform time [s], tick,
    the unicode tree with every node's status after that tick, and how often each node had
    run by then and for how long). A tick that halts the whole tree (an e-stop) shows the
    statuses it halted, the nodes that were running marked (`statuses_at`)."""
    by_tick: dict[int, list[Transition]] = {}
    for tr in transitions:
        by_tick.setdefault(tr.tick, []).append(tr)
    ticks = sorted(by_tick, key=lambda tick: (min(tr.t for tr in by_tick[tick]), tick))
    state: dict[str, tuple[str, str]] = {}
    counter = ActivityCounter()
    frames = []
    for tick in ticks:
        apply_tick(state, by_tick[tick])  # a halt of the whole tree keeps what it halted
        counter.extend(by_tick[tick])
        t = min(tr.t for tr in by_tick[tick])
        frames.append((t, tick, render_structure(shape, state, "unicode", counter.at(t))))
    return frames


def replay_at(shape: TreeShape, transitions: Iterable[Transition],
              t: float) -> str:
    """The unicode tree as it was at platform time ``t`` [s] (after the last transition at
    or before ``t``), under a header line ``t = ... s, tick ...``."""
    ordered = sorted(transitions, key=lambda tr: (tr.t, tr.tick))
    before = [tr for tr in ordered if tr.t <= t]
    if before:
        last = before[-1]
        header = f"t = {t:.3f} s, tick {last.tick} (last transition at {last.t:.3f} s)"
    else:
        header = f"t = {t:.3f} s, tick 0 (before the first transition)"
    return header + "\n" + render_structure(shape, statuses_at(ordered, t), "unicode",
                                             node_activity(before, t_end=t))


# --------------------------------------------------------------------------- activity

@dataclass
class NodeActivity:
    """How often a node ran and for how long, from its transitions."""

    runs: int = 0  # times it started: went RUNNING, or finished in the tick it was ticked
    successes: int = 0
    failures: int = 0
    halts: int = 0  # RUNNING, then INVALID: halted by a parent, an abort or an e-stop
    sim_s: float = 0.0  # simulated time spent RUNNING, s
    first_start: float | None = None  # platform time of its first start, s
    running_since: float | None = None  # while it is RUNNING at the log's end
    status: str = "INVALID"  # after the last transition
    # how its last run ended: SUCCESS, FAILURE, HALTED, or RUNNING while it still runs (a
    # finished node that a parent resets to INVALID keeps its result here)
    outcome: str = "INVALID"
    message: str = ""

    def as_json(self) -> dict[str, Any]:
        return {"runs": self.runs, "successes": self.successes, "failures": self.failures,
                "halts": self.halts, "sim_s": self.sim_s, "first_start": self.first_start,
                "outcome": self.outcome, "running": self.running_since is not None}


class ActivityCounter:
    """`node_activity`, fed one transition at a time (a live session, a replay's frames)."""

    def __init__(self) -> None:
        self.nodes: dict[str, NodeActivity] = {}

    def add(self, tr: Transition) -> None:
        a = self.nodes.setdefault(tr.path, NodeActivity())
        running = a.running_since is not None
        if tr.new == "RUNNING" and not running:
            a.runs += 1
            a.running_since = tr.t
            a.outcome = "RUNNING"
        elif tr.new in ("SUCCESS", "FAILURE"):
            if running:
                a.sim_s += tr.t - float(a.running_since or 0.0)
            else:
                a.runs += 1
            a.running_since = None
            a.outcome = tr.new
            if tr.new == "SUCCESS":
                a.successes += 1
            else:
                a.failures += 1
        elif tr.new == "INVALID" and running:
            a.sim_s += tr.t - float(a.running_since or 0.0)
            a.running_since = None
            a.halts += 1
            a.outcome = "HALTED"
        if a.first_start is None and tr.new != "INVALID":
            a.first_start = tr.t
        a.status, a.message = tr.new, tr.message

    def extend(self, transitions: Iterable[Transition]) -> None:
        for tr in transitions:
            self.add(tr)

    def at(self, t_end: float | None = None) -> dict[str, NodeActivity]:
        """Copies of the counts; a node still RUNNING counted up to ``t_end`` when given."""
        out = {}
        for path, a in self.nodes.items():
            copy = NodeActivity(**a.__dict__)
            if t_end is not None and a.running_since is not None:
                copy.sim_s += max(0.0, t_end - a.running_since)
            out[path] = copy
        return out


def node_activity(transitions: Iterable[Transition],
                  t_end: float | None = None) -> dict[str, NodeActivity]:
    """Each node's runs and simulated time RUNNING, from a transitions log in time order.

    A run starts when a node goes RUNNING (or goes straight to SUCCESS or FAILURE from
    another status: it ran within one tick, for no simulated time) and ends at SUCCESS,
    FAILURE or INVALID (halted). A node still RUNNING at the end is counted up to ``t_end``
    (platform time [s]) when given. The log holds changes only: a node that succeeds again in
    the tick after a success leaves no entry, and is not counted again.
    """
    counter = ActivityCounter()
    counter.extend(transitions)
    return counter.at(t_end)
