"""The project's version and, from a git checkout, its commit: for ``handover --version`` and
for the reports of long jobs (what ran, so a figure can be traced to its code)."""

from __future__ import annotations

import subprocess
from functools import cache
from pathlib import Path

PACKAGE = "handover-executive"
ROOT = Path(__file__).resolve().parent.parent


@cache
def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(PACKAGE)
    except PackageNotFoundError:
        return "unknown"


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@cache
def git_commit() -> str | None:
    """The checkout's commit, with ``+modified`` when tracked files differ from it; None
    outside a git checkout (an installed package) or without git."""
    commit = _git("rev-parse", "--short=12", "HEAD")
    if not commit:
        return None
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return commit + ("+modified" if dirty else "")


def version_info() -> dict[str, str | None]:
    return {"version": package_version(), "commit": git_commit()}


def version_line() -> str:
    commit = git_commit()
    return f"{PACKAGE} {package_version()}" + (f" (commit {commit})" if commit else "")
