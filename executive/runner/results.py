"""Results that survive: one JSON line per episode, appended and synced as each one ends.

A results file starts with a header line (``{"type": "campaign", ...}``: the campaign's name,
its configuration and when it started); each later run that resumes it adds another header,
with ``"resumed": true``. Every episode is one ``{"type": "episode", ...}`` line: its key (the
spec's identity), what the runner knows (index, seed, failure, wall time, peak memory,
attempts, host, back end), the spec and the result, both as plain JSON. A line is written,
flushed and fsynced before the next episode is reported, so a campaign that is killed loses
only the episodes in flight; a torn last line (the machine died mid-write) is ignored when
read and cut off when the file is resumed.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from executive.runner.core import EpisodeRow

FORMAT = 1
# Longest line read back, bytes: an episode is a few kB; a longer line is not one of ours
MAX_LINE = 4 * 2**20


class ResultsFileError(ValueError):
    """A results file that cannot be read, is another campaign's, or cannot be continued."""


@dataclass(frozen=True)
class ResultsLog:
    """A results file as read back.

    Parameters
    ----------
    path
        The file.
    campaign
        The campaign's name (``"faults"``, ``"ablation"``).
    config
        The first header's configuration.
    lines
        Every complete line, headers (one per run that wrote to the file) and episodes, in
        file order.
    records
        The episode lines, the last one of each key only, in the order the keys were first
        written.
    torn
        True when the last line was cut short (ignored).
    """

    path: Path
    campaign: str
    config: dict[str, Any]
    lines: list[dict[str, Any]] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)
    torn: bool = False

    @property
    def headers(self) -> list[dict[str, Any]]:
        """The header lines, one per run that wrote to the file."""
        return [line for line in self.lines if line["type"] == "campaign"]

    def keys(self) -> set[str]:
        """The keys of the episodes the file holds."""
        return {r["key"] for r in self.records}

    def ordered(self, order: Iterable[str] | None = None) -> list[dict[str, Any]]:
        """The records in campaign order: the keys of ``order`` first, in its order, then the
        rest by their index in the campaign that wrote them (file order among equals)."""
        position = {k: i for i, k in enumerate(order or ())}
        ranked = sorted(enumerate(self.records), key=lambda ir: (
            (0, position[ir[1]["key"]], 0) if ir[1]["key"] in position
            else (1, int(ir[1].get("index", 0)), ir[0])))
        return [r for _, r in ranked]

    def elapsed_s(self) -> float:
        """Wall time the runs spent, s: for each run (header), from its start to its last
        episode's end, added up."""
        total, start, last = 0.0, None, None
        for line in self.lines:
            if line["type"] == "campaign":
                if start is not None and last is not None:
                    total += max(0.0, last - start)
                start, last = float(line.get("started_at", 0.0)), None
            elif "ended_at" in line:
                last = float(line["ended_at"])
        if start is not None and last is not None:
            total += max(0.0, last - start)
        return total


def _parse(path: Path) -> tuple[list[dict[str, Any]], bool]:
    """Every complete line of the file, and whether the last one was torn."""
    lines: list[dict[str, Any]] = []
    try:
        f = path.open("rb")
    except OSError as exc:
        raise ResultsFileError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    with f:
        raw = f.read().split(b"\n")
    torn = False
    for number, chunk in enumerate(raw, 1):
        if not chunk.strip():
            continue
        last = number == len(raw)  # no newline after it: written in part
        if len(chunk) > MAX_LINE:
            if last:
                torn = True
                continue
            raise ResultsFileError(f"{path}:{number}: a line over {MAX_LINE} bytes is not a "
                                   "result")
        try:
            value = json.loads(chunk)
        except (UnicodeDecodeError, json.JSONDecodeError):
            if last:
                torn = True
                continue
            raise ResultsFileError(f"{path}:{number}: not a JSON line") from None
        if not isinstance(value, dict) or value.get("type") not in ("campaign", "episode"):
            raise ResultsFileError(f"{path}:{number}: not a results line")
        if value["type"] == "episode" and not isinstance(value.get("key"), str):
            raise ResultsFileError(f"{path}:{number}: an episode line without a key")
        lines.append(value)
    return lines, torn


def read_results(path: Path, campaign: str | None = None) -> ResultsLog:
    """Read a results file.

    Parameters
    ----------
    path
        The file.
    campaign
        The campaign it must belong to; None takes any.

    Returns
    -------
    ResultsLog

    Raises
    ------
    ResultsFileError
        When it cannot be read, holds a line that is not a result (but the last), has no
        header first, is of another format or belongs to another campaign.
    """
    lines, torn = _parse(path)
    if not lines or lines[0]["type"] != "campaign":
        raise ResultsFileError(f"{path}: not a results file (no campaign header first)")
    head = lines[0]
    if head.get("format") != FORMAT:
        raise ResultsFileError(f"{path}: results format {head.get('format')!r}, this version "
                               f"reads {FORMAT}")
    name = str(head.get("campaign", ""))
    if campaign is not None and name != campaign:
        raise ResultsFileError(f"{path}: the results of a {name!r} campaign, not {campaign!r}")
    latest: dict[str, dict[str, Any]] = {}
    for line in lines:
        if line["type"] == "episode":
            latest[line["key"]] = line  # a key seen again keeps its first place
    return ResultsLog(path, name, dict(head.get("config") or {}), lines,
                      list(latest.values()), torn)


def episode_record(row: EpisodeRow[Any], key: str, spec: dict[str, Any],
                   result: dict[str, Any] | None) -> dict[str, Any]:
    """One episode's line: its key, what the runner knows, the spec and the result as JSON."""
    return {"type": "episode", "key": key, **row.runner_json(), "spec": spec,
            "result": result, "ended_at": time.time()}


class ResultsWriter:
    """Appends result lines to a file, each flushed and fsynced.

    Parameters
    ----------
    path
        The file. A new campaign replaces it; ``resume`` appends to it.
    campaign
        The campaign's name, written in the header.
    config
        The campaign's configuration (JSON-able), written in the header.
    resume
        Append to an existing file (a torn last line is cut off first) under a header that
        says so.
    """

    def __init__(self, path: Path, campaign: str, config: dict[str, Any],
                 resume: bool = False) -> None:
        self.path = path
        if resume and path.exists():
            self._cut_torn_tail(path)
            self._file: IO[str] = path.open("a", encoding="utf-8")
        else:
            self._file = path.open("w", encoding="utf-8")
        self.write({"type": "campaign", "format": FORMAT, "campaign": campaign,
                    "config": config, "started_at": time.time(), "resumed": resume,
                    "pid": os.getpid()})

    @staticmethod
    def _cut_torn_tail(path: Path) -> None:
        with path.open("rb+") as f:
            data = f.read()
            if data and not data.endswith(b"\n"):
                f.truncate(data.rfind(b"\n") + 1)

    def write(self, record: dict[str, Any]) -> None:
        """Append one line and make it durable before returning."""
        self._file.write(json.dumps(record, default=json_default, allow_nan=True) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        """Close the file."""
        self._file.close()

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def json_default(value: Any) -> Any:
    """Paths as text and numpy values as Python's (results carry both)."""
    if isinstance(value, Path):
        return str(value)
    item = getattr(value, "tolist", None)
    if callable(item):
        return item()
    raise TypeError(f"{type(value).__name__} is not JSON-able")
