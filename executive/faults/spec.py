"""Faults declared as data: what goes wrong, when, with which parameters and seed.

A fault file (YAML or JSON) holds a list of faults, or ``{"faults": [...]}``::

    faults:
      - kind: vlm_timeout          # see `handover faults --list`
        params: {count: 2}         # the kind's parameters (defaults filled in)
      - kind: estop
        when: {step: Deliver, after: 1.0}   # 1 s after Deliver started running
      - kind: wrench_bias
        when: {at: 0.0}            # platform time, s
        seed: 3                    # draws the kind's random parameters (bias direction)

Without ``when`` a fault fires on its kind's trigger (``handover faults --list`` shows each).
``step`` is the name of any node of the tree; the fault fires once that node has been running
for ``after`` s (platform time) without a break.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

MAX_TIME = 86_400.0  # s: a trigger later than a day is a unit mistake; sessions last minutes
_MAX_MESSAGE = 1000  # characters of one field's problem (a value may be quoted in it)


class FaultFileError(ValueError):
    """A fault file that cannot be read or does not describe faults."""


class Trigger(BaseModel):
    """When a fault fires: at a platform time, or once a named tree node has run a while."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    at: float | None = Field(None, ge=0.0, le=MAX_TIME, description="platform time, s")
    step: str | None = Field(None, min_length=1, max_length=200,
                             description="a tree node's name")
    after: float = Field(0.0, ge=0.0, le=MAX_TIME, description="s the step has been running")

    @model_validator(mode="after")
    def _one_kind(self) -> Trigger:
        if self.at is not None and self.step is not None:
            raise ValueError("give either 'at' (a time) or 'step' (a node), not both")
        if self.step is None and self.after:
            raise ValueError("'after' needs 'step'")
        return self

    def describe(self) -> str:
        if self.step is not None:
            return f"{self.after:g} s into {self.step!r}"
        return f"at t = {self.at or 0.0:g} s"


class FaultSpec(BaseModel):
    """One fault: its kind (a name in the catalogue), when it fires, parameters, seed."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: str = Field(min_length=1, max_length=100)
    when: Trigger = Trigger()  # when not given: the kind's own trigger
    params: dict[str, Any] = Field(default_factory=dict)
    seed: int = Field(0, ge=0, le=2**31 - 1)  # as the scene seed

    @model_validator(mode="before")
    @classmethod
    def _kinds_trigger(cls, data: Any) -> Any:
        from executive.faults.catalogue import CATALOGUE

        if isinstance(data, dict) and data.get("when") is None \
                and isinstance(data.get("kind"), str) and data["kind"] in CATALOGUE:
            data = {**data, "when": CATALOGUE[data["kind"]].when}
        return data

    @model_validator(mode="after")
    def _known_kind(self) -> FaultSpec:
        from executive.faults.catalogue import CATALOGUE

        kind = CATALOGUE.get(self.kind)
        if kind is None:
            raise ValueError(f"unknown fault kind {self.kind!r} (known: {', '.join(CATALOGUE)})")
        kind.check_params(self.params)
        return self


def _short(message: str) -> str:
    """One line, cut to ``_MAX_MESSAGE`` characters (a quoted value can be any size)."""
    line = " ".join(message.split())
    return line if len(line) <= _MAX_MESSAGE else line[:_MAX_MESSAGE] + "…"


def parse_faults(data: Any, source: str = "faults") -> list[FaultSpec]:
    """Faults from already-parsed YAML/JSON data (a list, or a mapping with ``faults``)."""
    if isinstance(data, dict) and set(data) == {"faults"}:
        data = data["faults"]
    if not isinstance(data, list):
        raise FaultFileError(f"{source}: expected a list of faults or {{faults: [...]}}, "
                             f"got {type(data).__name__}")
    faults = []
    for i, item in enumerate(data):
        try:
            faults.append(FaultSpec.model_validate(item))
        except ValidationError as exc:
            problems = "; ".join(
                f"{'.'.join(str(x) for x in e['loc']) or 'fault'}: {_short(e['msg'])}"
                for e in exc.errors())
            raise FaultFileError(f"{source}: fault {i + 1}: {problems}") from None
    return faults


def load_faults(path: Path) -> list[FaultSpec]:
    """Read a fault file: ``.json``, or YAML (``.yaml``, ``.yml``), within the bounds of
    `executive.safe_load` (size, nesting, number range)."""
    from executive.safe_load import ConfigFileError, load_data

    try:
        data = load_data(path, what="fault file")
    except ConfigFileError as exc:
        raise FaultFileError(str(exc)) from None
    return parse_faults(data, str(path))


@dataclass(frozen=True)
class FiredFault:
    """What one injected fault did in a session.

    Parameters
    ----------
    kind
        The fault kind's name.
    when
        When it was declared to fire, in words.
    fired_at_s
        When it fired, platform time, s; None when it never did.
    occurrences
        How many times it acted (frames dropped, replies garbled, ...).
    params
        Its parameters, as declared or drawn.
    """

    kind: str
    when: str
    fired_at_s: float | None
    occurrences: int
    params: dict[str, Any] = dataclass_field(default_factory=dict)

    @property
    def fired(self) -> bool:
        return self.fired_at_s is not None

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "when": self.when, "fired": self.fired,
                "fired_at_s": self.fired_at_s, "occurrences": self.occurrences,
                "params": dict(self.params)}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> FiredFault:
        at = data.get("fired_at_s")
        return cls(str(data["kind"]), str(data.get("when", "")),
                   None if at is None else float(at), int(data.get("occurrences", 0)),
                   dict(data.get("params") or {}))
