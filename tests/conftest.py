"""Shared fixtures."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

# tests/ has no __init__.py; put the repository root on the path so test helpers import as
# ``tests.<module>`` under a bare ``pytest`` as they do under ``python -m pytest``.
_ROOT = str(Path(__file__).resolve().parent.parent)
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

from tests.vlm_server import ScriptedVLMServer  # noqa: E402 - needs the path above


@pytest.fixture
def vlm_server() -> Iterator[ScriptedVLMServer]:
    """A fresh scripted chat-completions server (one good reply until a test sets a script)."""
    with ScriptedVLMServer() as server:
        yield server


@pytest.fixture(autouse=True)
def _simulated_worlds_are_integration(request: pytest.FixtureRequest,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """A simulated handover world belongs to the integration lane: the unit lane stays fast.

    Building a `PyBulletPlatform` (a whole world with a table, the arm, an object and a person)
    in a test without the ``integration`` marker fails that test, so the marker cannot drift.
    Plain pybullet use (loading one URDF to cross-check kinematics) stays allowed.
    """
    if request.node.get_closest_marker("integration") is not None:
        return
    from executive.sim import platform

    def refuse(*args: object, **kwargs: object) -> None:
        pytest.fail("this test builds a simulated world: mark it @pytest.mark.integration",
                    pytrace=False)

    monkeypatch.setattr(platform.PyBulletPlatform, "__init__", refuse)
