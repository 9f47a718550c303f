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
