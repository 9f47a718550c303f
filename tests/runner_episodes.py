"""Cheap episodes for the campaign runner's tests, importable by spawned children and Ray
workers (no pybullet)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class FakeSpec:
    """One fake episode: ``mode`` says how it behaves.

    ``ok`` returns a value computed from the seed (after ``sleep`` s); ``raise`` raises;
    ``exit`` ends its process with ``os._exit(3)``; ``exit_once`` does so unless ``marker``
    exists (and makes it), so a retry succeeds; ``hang`` sleeps ``sleep`` s (writing its process
    id to ``marker`` first, when given).
    """

    name: str
    seed: int
    mode: str = "ok"
    sleep: float = 0.0
    marker: str = ""


def fake_episode(spec: FakeSpec) -> dict[str, object]:
    """Behave as ``spec.mode`` says; the value depends on the spec only."""
    if spec.mode == "raise":
        raise RuntimeError(f"boom {spec.seed}")
    if spec.mode == "exit":
        os._exit(3)
    if spec.mode == "exit_once":
        marker = Path(spec.marker)
        if not marker.exists():
            marker.write_text("x")
            os._exit(3)
    if spec.mode == "hang":
        if spec.marker:  # say which process hangs
            Path(spec.marker).write_text(str(os.getpid()))
        time.sleep(spec.sleep)
    if spec.sleep:
        time.sleep(spec.sleep)
    return {"name": spec.name, "seed": spec.seed, "square": spec.seed * spec.seed,
            "outcome": "even" if spec.seed % 2 == 0 else "odd"}
