"""The node types a handover tree file may use: the project's leaves and the standard control
nodes, with their ports and attributes.

A leaf's **ports** are derived from its class's ``reads`` / ``writes`` (``reads`` only: an input
port, ``writes`` only: an output port, both: an inout port), each bound to the blackboard key of
the same name under ``behaviours.common.NAMESPACE``; the port's type string is the type named in
``behaviours.common.KEYS``. Its **parameters** (plain attributes with a literal value, e.g.
``Retreat back_off="0.08"``) are derived from the constructor's signature; the few that need
more than their annotation says (an enumeration, a bound, the instance attribute that holds
the value) are refined in ``_PARAM_REFINEMENTS``. Nothing here is written twice, so the registry
cannot drift from the classes: a constructor parameter the registry cannot type fails at import.

The control nodes are BehaviorTree.CPP v4's, mapped onto py_trees:

=========================  ===============================================================
``Sequence``               ``py_trees.composites.Sequence(memory=True)``
``Fallback``               ``py_trees.composites.Selector(memory=True)``
``ReactiveSequence``       ``py_trees.composites.Sequence(memory=False)``
``ReactiveFallback``       ``py_trees.composites.Selector(memory=False)``
``RetryUntilSuccessful``   ``py_trees.decorators.Retry(num_failures=num_attempts)``
``Timeout``                ``py_trees.decorators.Timeout(duration=msec / 1000)``
``SubTree``                inlined (no node of its own); needs ``_autoremap="true"``
``Switch2`` ... ``Switch6``  resolved when the tree is loaded (see ``trees/loader.py``)
=========================  ===============================================================

BT.CPP v4's ``Sequence`` and ``Fallback`` resume at the child that was running, like py_trees'
memory composites; its ``Reactive*`` variants re-tick from the first child every tick, like
py_trees' memory-less ones. The handover tree uses only the memory kind.
"""

from __future__ import annotations

import inspect
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import py_trees

from behaviours.common import KEYS, HandoverLeaf
from behaviours.compute_handover_pose import ComputeHandoverPose
from behaviours.deliver import Deliver
from behaviours.execute_grasp import ExecuteGrasp, VerifyHeld
from behaviours.frame_object import FrameObject
from behaviours.ground_regions import OFFLINE_GROUNDERS, GroundWith, MakePrompt, QueryVLM
from behaviours.look_where_dropped import LookWhereDropped
from behaviours.may_fetch import MayFetch
from behaviours.may_serve import MayServe
from behaviours.perceive import Perceive
from behaviours.plan_grasp import PlanGrasp
from behaviours.release_on_pull import ReleaseOnPull
from behaviours.retreat import Retreat
from behaviours.select_grasp import SelectGrasp
from behaviours.track_human import TrackHuman

Direction = Literal["input", "output", "inout"]
Category = Literal["Action", "Control", "Decorator", "SubTree"]

_INT = re.compile(r"[+-]?\d+")


@dataclass(frozen=True)
class ValueType:
    """The type of a literal attribute value: how it is parsed, described and written."""

    kind: Literal["int", "number", "enum", "string"]
    cpp: str  # the type string shown by Groot2 (BT.CPP's names)
    minimum: float | None = None
    exclusive: bool = False  # minimum itself is not allowed
    choices: tuple[str, ...] = ()

    def describe(self) -> str:
        if self.kind == "enum":
            return "one of " + ", ".join(self.choices)
        what = {"int": "an integer", "number": "a number", "string": "a string"}[self.kind]
        if self.minimum is not None:
            bound = int(self.minimum) if float(self.minimum).is_integer() else self.minimum
            what += f" {'>' if self.exclusive else '>='} {bound}"
        return what

    def parse(self, text: str) -> Any:
        """The value of ``text``; ValueError with the expectation when it is not one."""
        text = text.strip()
        value: Any
        if self.kind == "int":
            if not _INT.fullmatch(text):
                raise ValueError(f"needs {self.describe()}")
            value = int(text)
        elif self.kind == "number":
            try:
                value = float(text)
            except ValueError:
                raise ValueError(f"needs {self.describe()}") from None
            if not math.isfinite(value):
                raise ValueError(f"needs {self.describe()} (finite)")
        elif self.kind == "enum":
            if text not in self.choices:
                raise ValueError(f"needs {self.describe()}")
            return text
        else:
            return text
        if self.minimum is not None and (
            value < self.minimum or (self.exclusive and value == self.minimum)
        ):
            raise ValueError(f"needs {self.describe()}")
        return value

    def format(self, value: Any) -> str:
        """``value`` as the attribute text ``parse`` reads back."""
        if self.kind == "number":
            return format_number(float(value))
        return str(value)

    def accepts(self, other: ValueType) -> bool:
        """Whether every value of ``other`` (a configuration placeholder's type) has this
        type's kind (bounds are checked when the value is known, at load time)."""
        if self.kind == "string":
            return True
        if self.kind == "number":
            return other.kind in ("int", "number")
        if self.kind == "enum":
            return other.kind == "enum" and set(other.choices) <= set(self.choices)
        return other.kind == self.kind


def format_number(value: float) -> str:
    """A number as short text: ``20000`` rather than ``20000.0``."""
    return str(int(value)) if value.is_integer() else repr(value)


INT = ValueType("int", "int")
NUMBER = ValueType("number", "double")
STRING = ValueType("string", "std::string")

_MISSING: Any = inspect.Parameter.empty


@dataclass(frozen=True)
class Port:
    """A leaf's port: bound in the tree file to the blackboard key of the same name."""

    name: str
    direction: Direction
    type: str  # from KEYS, e.g. "ObjectObservation"
    key: str  # the blackboard key, under behaviours.common.NAMESPACE
    description: str

    @property
    def xml_tag(self) -> str:
        """The element that declares it in a ``<TreeNodesModel>``."""
        return f"{self.direction}_port"


@dataclass(frozen=True)
class Param:
    """A literal attribute: a constructor argument (leaves) or a decorator's setting."""

    name: str
    type: ValueType
    default: Any = _MISSING
    attr: str = ""  # the instance attribute that holds the value (for writing a tree back)
    description: str = ""

    @property
    def required(self) -> bool:
        return self.default is _MISSING


@dataclass(frozen=True)
class NodeSpec:
    """One node type a tree file may name."""

    id: str
    category: Category
    description: str
    ports: tuple[Port, ...] = ()
    params: tuple[Param, ...] = ()
    cls: type[py_trees.behaviour.Behaviour] | None = None
    min_children: int = 0
    max_children: int | None = 0  # None: any number
    memory: bool | None = None  # composites
    build: Callable[..., py_trees.behaviour.Behaviour] | None = field(default=None, repr=False)

    @property
    def is_leaf(self) -> bool:
        return self.category == "Action"

    def port(self, name: str) -> Port | None:
        return next((p for p in self.ports if p.name == name), None)

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)


def key_type(key: str) -> tuple[str, str]:
    """The type string and the description of a blackboard key, from ``KEYS``."""
    kind, _, description = KEYS[key].partition(":")
    return kind.strip(), description.strip()


def leaf_ports(cls: type[HandoverLeaf]) -> tuple[Port, ...]:
    """The ports of a leaf class, from its ``reads`` and ``writes``, reads first."""
    ports = []
    for key in dict.fromkeys((*cls.reads, *cls.writes)):
        if key not in KEYS:
            raise ValueError(f"{cls.__name__} uses blackboard key {key!r}, not in KEYS")
        direction: Direction = (
            "inout" if key in cls.reads and key in cls.writes
            else "input" if key in cls.reads else "output"
        )
        kind, description = key_type(key)
        ports.append(Port(key, direction, kind, key, description))
    return tuple(ports)


# A constructor parameter's annotation -> its type, unless refined below.
_ANNOTATION_TYPES = {"float": NUMBER, "int": INT, "str": STRING}

# (class, parameter) -> (type, instance attribute, description)
_PARAM_REFINEMENTS: dict[tuple[str, str], tuple[ValueType, str, str]] = {
    ("GroundWith", "grounder"): (
        ValueType("enum", "std::string", choices=OFFLINE_GROUNDERS), "grounder_name",
        "the offline grounder: " + ", ".join(OFFLINE_GROUNDERS)),
    ("Retreat", "back_off"): (
        ValueType("number", "double", minimum=0.0), "back_off",
        "m, along the tool axis away from the object, before going home"),
}


def leaf_params(cls: type[HandoverLeaf]) -> tuple[Param, ...]:
    """The constructor parameters of a leaf class but ``name``."""
    params = []
    for p in list(inspect.signature(cls.__init__).parameters.values())[2:]:  # self, name
        if p.kind not in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
            raise TypeError(f"{cls.__name__}({p.name}): only named parameters can be attributes")
        refined = _PARAM_REFINEMENTS.get((cls.__name__, p.name))
        if refined is not None:
            kind, attr, description = refined
        else:
            annotation = p.annotation if isinstance(p.annotation, str) else getattr(
                p.annotation, "__name__", repr(p.annotation))
            if annotation not in _ANNOTATION_TYPES:
                raise TypeError(f"{cls.__name__}({p.name}: {annotation}): add it to "
                                "trees.registry._PARAM_REFINEMENTS")
            kind, attr, description = _ANNOTATION_TYPES[annotation], p.name, ""
        if p.default is not _MISSING:
            kind.parse(kind.format(p.default))  # the default itself must be a valid value
        params.append(Param(p.name, kind, p.default, attr, description))
    return tuple(params)


# The project's leaves, in the order of the handover.
LEAF_CLASSES: tuple[type[HandoverLeaf], ...] = (
    Perceive, LookWhereDropped, FrameObject, MakePrompt, QueryVLM, GroundWith, SelectGrasp,
    PlanGrasp, ExecuteGrasp, VerifyHeld, TrackHuman, MayServe, ComputeHandoverPose, Deliver,
    MayFetch, ReleaseOnPull, Retreat,
)


def _first_line(cls: type) -> str:
    """The first sentence of the class's own docstring (not a base class's)."""
    doc = cls.__dict__.get("__doc__") or cls.__name__
    paragraph = " ".join(inspect.cleandoc(doc).split("\n\n", 1)[0].split())
    return paragraph.split(". ", 1)[0].rstrip(".") + "."


LEAVES: dict[str, NodeSpec] = {
    cls.__name__: NodeSpec(
        id=cls.__name__, category="Action", description=_first_line(cls),
        ports=leaf_ports(cls), params=leaf_params(cls), cls=cls, build=cls,
    )
    for cls in LEAF_CLASSES
}


def _composite(cls: type[py_trees.composites.Sequence] | type[py_trees.composites.Selector],
               memory: bool) -> Callable[..., Any]:
    def build(name: str, children: list[py_trees.behaviour.Behaviour]) -> Any:
        return cls(name, memory=memory, children=children)
    return build


def _retry(name: str, child: py_trees.behaviour.Behaviour,
           num_attempts: int) -> py_trees.behaviour.Behaviour:
    return py_trees.decorators.Retry(name, child, num_attempts)


def _timeout(name: str, child: py_trees.behaviour.Behaviour,
             msec: float) -> py_trees.behaviour.Behaviour:
    return py_trees.decorators.Timeout(name, child, duration=msec / 1000.0)


CONTROLS: dict[str, NodeSpec] = {
    "Sequence": NodeSpec(
        "Sequence", "Control", "children in order until one fails; resumes at the running one",
        cls=py_trees.composites.Sequence, min_children=1, max_children=None, memory=True,
        build=_composite(py_trees.composites.Sequence, True)),
    "Fallback": NodeSpec(
        "Fallback", "Control", "children in order until one succeeds; resumes at the running "
        "one", cls=py_trees.composites.Selector, min_children=1, max_children=None,
        memory=True, build=_composite(py_trees.composites.Selector, True)),
    "ReactiveSequence": NodeSpec(
        "ReactiveSequence", "Control", "a Sequence that re-ticks from its first child",
        cls=py_trees.composites.Sequence, min_children=1, max_children=None, memory=False,
        build=_composite(py_trees.composites.Sequence, False)),
    "ReactiveFallback": NodeSpec(
        "ReactiveFallback", "Control", "a Fallback that re-ticks from its first child",
        cls=py_trees.composites.Selector, min_children=1, max_children=None, memory=False,
        build=_composite(py_trees.composites.Selector, False)),
    "RetryUntilSuccessful": NodeSpec(
        "RetryUntilSuccessful", "Decorator", "ticks its child again after a failure",
        params=(Param("num_attempts", ValueType("int", "int", minimum=1), attr="num_failures",
                      description="tries in all (py_trees Retry num_failures)"),),
        cls=py_trees.decorators.Retry, min_children=1, max_children=1, build=_retry),
    "Timeout": NodeSpec(
        "Timeout", "Decorator", "halts its child and fails when it runs too long",
        params=(Param("msec", ValueType("number", "unsigned", minimum=0.0, exclusive=True),
                      attr="duration", description="ms (py_trees Timeout duration, s)"),),
        cls=py_trees.decorators.Timeout, min_children=1, max_children=1, build=_timeout),
    "SubTree": NodeSpec(
        "SubTree", "SubTree", "the BehaviorTree of that ID, inlined",
        params=(Param("ID", STRING), Param("_autoremap", ValueType("enum", "bool",
                                                                    choices=("true",)))),
        min_children=0, max_children=0),
}

# SwitchN: N cases, N + 1 children (the last is the default); see trees/loader.py.
SWITCH = re.compile(r"Switch([2-6])")

NODES: dict[str, NodeSpec] = {**CONTROLS, **LEAVES}


def node_id(node: py_trees.behaviour.Behaviour) -> str:
    """The tree-file ID of a py_trees node built from this registry (ValueError if none)."""
    for spec in LEAVES.values():
        if type(node) is spec.cls:
            return spec.id
    for spec in CONTROLS.values():
        if spec.cls is not None and type(node) is spec.cls and (
            spec.memory is None or getattr(node, "memory", None) == spec.memory
        ):
            return spec.id
    raise ValueError(f"{node.name!r} is a {type(node).__name__}, which no tree-file node "
                     "type builds")
