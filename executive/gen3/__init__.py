"""The real Kinova Gen3 behind the platform seam, over Kinova's ``kortex_api``.

Importing this package never imports ``kortex_api`` (an optional wheel, see `INSTALL_STEPS`)
and connects to nothing; `Gen3Platform` itself is loaded on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from executive.gen3.config import Gen3Config
from executive.gen3.kortex import INSTALL_STEPS, KortexUnavailableError, load_kortex

if TYPE_CHECKING:
    from executive.gen3.platform import Gen3Platform
    from executive.gen3.sources import CameraSource, PeopleSource

__all__ = [
    "INSTALL_STEPS",
    "CameraSource",
    "Gen3Config",
    "Gen3Platform",
    "KortexUnavailableError",
    "PeopleSource",
    "load_kortex",
]


def __getattr__(name: str) -> Any:
    # the platform module (threads, kinematics workspace) only when it is asked for
    if name == "Gen3Platform":
        from executive.gen3 import platform

        return platform.Gen3Platform
    if name in ("CameraSource", "PeopleSource"):
        from executive.gen3 import sources

        return getattr(sources, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
