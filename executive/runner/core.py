"""What every back end shares: the row an episode ends as, its failure, and the worker side.

An episode is a spec (a picklable, frozen dataclass) and a function that runs it; the function
is module-level, so a worker process or a Ray worker on another machine imports it by name. A
back end yields one `EpisodeRow` per spec as the episode ends, whatever happened to it: an
exception, a worker that died, a wall-clock timeout are the episode's failed row, never the
runner's end.
"""

from __future__ import annotations

import os
import resource
import socket
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

S = TypeVar("S")

# Traceback lines kept in a failure: enough to locate the fault, not the whole stack
TRACEBACK_LINES = 20
# Characters kept of a failure's message (Ray's system errors run to pages)
MESSAGE_CHARS = 500


class RunnerError(RuntimeError):
    """The runner itself cannot go on (not one episode's failure): a back end that cannot
    start, a bad option."""


class BackendUnavailableError(RunnerError):
    """The back end's package is not installed (``ray`` for the Ray back end)."""


@dataclass(frozen=True)
class Failure:
    """Why an episode has no result.

    Parameters
    ----------
    type
        The exception's class name when the episode raised; else what happened to its worker
        (``EpisodeTimeout``, ``WorkerDied``, ``ResultUnreadable``, or Ray's error class, such
        as ``WorkerCrashedError`` or ``OutOfMemoryError``).
    message
        One line (at most `MESSAGE_CHARS` characters).
    raised
        True when the episode's own code raised (the message is the exception's); False when
        its process or worker failed around it.
    traceback
        The last `TRACEBACK_LINES` lines of the traceback when the episode raised, else "".
    """

    type: str
    message: str
    raised: bool = False
    traceback: str = ""

    @property
    def reason(self) -> str:
        """``"Type: message"`` for an exception the episode raised, else the message."""
        return f"{self.type}: {self.message}" if self.raised else self.message

    def to_json(self) -> dict[str, Any]:
        """The failure as a plain dict."""
        return {"type": self.type, "message": self.message, "raised": self.raised,
                "traceback": self.traceback}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Failure:
        """Rebuild a failure from `to_json`'s dict."""
        return cls(str(data["type"]), str(data["message"]), bool(data.get("raised", False)),
                   str(data.get("traceback", "")))


def short(text: str, limit: int = MESSAGE_CHARS) -> str:
    """``text`` on one line, cut at ``limit`` characters."""
    line = " ".join(text.split())
    return line if len(line) <= limit else line[:limit - 3] + "..."


@dataclass(frozen=True)
class Report:
    """What a worker sends back for one episode (small: the driver keeps every one).

    Parameters
    ----------
    value
        What the episode function returned; None when it raised.
    failure
        Why there is no value; None when the episode returned.
    wall_s
        Wall-clock time of the episode function in the worker, s.
    peak_rss_mib
        Peak resident memory of the worker process, MiB; None where it cannot be read.
    host
        ``hostname:pid`` of the worker.
    """

    value: Any
    failure: Failure | None
    wall_s: float
    peak_rss_mib: float | None
    host: str


@dataclass(frozen=True)
class EpisodeRow(Generic[S]):
    """One episode as it ended.

    Parameters
    ----------
    index
        The spec's position in the list given to the runner.
    spec
        The spec.
    seed
        The spec's ``seed`` attribute, None when it has none.
    value
        What the episode function returned; None when the episode failed.
    failure
        Why it failed; None when it returned.
    wall_s
        Wall-clock time, s: the worker's measure of the episode function when the worker
        reported; else the driver's, from the episode's start (local) or submission (Ray).
    peak_rss_mib
        Peak resident memory of the episode's worker process, MiB; None when unknown (a worker
        that died before it could say).
    attempts
        How many times the episode was started (more than 1 only where a back end retried a
        lost worker).
    host
        ``hostname:pid`` of the worker that ran it ("" when unknown).
    backend
        ``"local"`` or ``"ray"``.
    """

    index: int
    spec: S
    seed: int | None
    value: Any
    failure: Failure | None
    wall_s: float
    peak_rss_mib: float | None
    attempts: int = 1
    host: str = ""
    backend: str = "local"

    @property
    def ok(self) -> bool:
        """True when the episode function returned."""
        return self.failure is None

    def runner_json(self) -> dict[str, Any]:
        """What the runner knows about the episode (not its value), as a plain dict."""
        return {"index": self.index, "seed": self.seed, "ok": self.ok,
                "failure": None if self.failure is None else self.failure.to_json(),
                "wall_s": self.wall_s, "peak_rss_mib": self.peak_rss_mib,
                "attempts": self.attempts, "host": self.host, "backend": self.backend}


def spec_seed(spec: object) -> int | None:
    """The spec's integer ``seed`` attribute, or None."""
    seed = getattr(spec, "seed", None)
    return seed if isinstance(seed, int) and not isinstance(seed, bool) else None


def make_row(index: int, spec: S, report: Report | None, failure: Failure | None,
             wall_s: float, attempts: int, backend: str) -> EpisodeRow[S]:
    """A row from a worker's report, or from a failure the driver saw (``report`` None)."""
    if report is None:
        return EpisodeRow(index, spec, spec_seed(spec), None, failure, wall_s, None, attempts,
                          "", backend)
    return EpisodeRow(index, spec, spec_seed(spec), report.value,
                      report.failure if failure is None else failure, report.wall_s,
                      report.peak_rss_mib, attempts, report.host, backend)


def peak_rss_mib(pid: int | str = "self") -> float | None:
    """Peak resident memory of a process, MiB (Linux's VmHWM), or None where it cannot be read.

    VmHWM belongs to the process's current address space, so a spawned worker's figure is its
    own; ``getrusage``'s ru_maxrss can carry over the parent's peak through fork and exec.
    """
    try:
        with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except (OSError, ValueError, IndexError):
        pass
    if pid == "self":
        scale = 1.0 if sys.platform == "darwin" else 1024.0  # bytes on macOS, else KiB
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale / 2**20
    return None


def host_id() -> str:
    """``hostname:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def execute(fn: Callable[[Any], Any], spec: Any) -> Report:
    """Run one episode here (in the worker) and describe what came of it.

    An ``Exception`` from ``fn`` becomes the report's failure; a ``BaseException`` (SystemExit,
    KeyboardInterrupt) goes on and ends the worker, which the back end reports.
    """
    t0 = time.perf_counter()
    value: Any = None
    failure: Failure | None = None
    try:
        value = fn(spec)
    except Exception as exc:  # any failure of the episode is its row, not the campaign's end
        lines = "".join(traceback.format_exception(exc)).rstrip().splitlines()
        failure = Failure(type(exc).__name__, short(str(exc)), raised=True,
                          traceback="\n".join(lines[-TRACEBACK_LINES:]))
    return Report(value, failure, time.perf_counter() - t0, peak_rss_mib(), host_id())


class Backend(Protocol):
    """Runs episodes and yields each one's row as it ends."""

    name: str

    def run(self, specs: Sequence[tuple[int, Any]],
            fn: Callable[[Any], Any]) -> Iterator[EpisodeRow[Any]]:
        """Run ``fn(spec)`` for each ``(index, spec)``; yield one row per spec, in the order
        they end. Closing the iterator early stops the episodes still running."""
        ...
