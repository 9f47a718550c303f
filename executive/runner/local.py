"""The local back end: each episode in a fresh child process on this machine.

Each episode runs in a new process (the "spawn" start method): a segfault, hang or stray
``os._exit`` in pybullet or a native library is that episode's failed row while the rest go on,
and no native state (pybullet's, a leak) reaches the next episode.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Any

from executive.runner.core import (
    EpisodeRow,
    Failure,
    Report,
    execute,
    make_row,
    peak_rss_mib,
    spec_seed,
)

# Grace between terminate() and kill() for a child that will not stop, s
_KILL_GRACE = 5.0
_PR_SET_PDEATHSIG = 1  # prctl(2): the signal this process gets when its parent ends


def _die_with(parent: int) -> None:
    """End this process when ``parent`` does (Linux): a driver or Ray worker killed outright
    (SIGKILL, an OOM kill) would otherwise leave its episode running with nobody to report
    to. Elsewhere nothing is done."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the request was made
        os._exit(1)


def _child(fn: Callable[[Any], Any], spec: Any, conn: Connection, parent: int) -> None:
    """Run one episode in the child and send its `Report`."""
    _die_with(parent)
    report = execute(fn, spec)
    try:
        try:
            conn.send(report)
        except Exception as exc:  # a value that does not pickle: send why instead
            conn.send(Report(None, Failure("ResultUnreadable", f"result not readable: "
                                           f"{type(exc).__name__}: {exc}"),
                             report.wall_s, report.peak_rss_mib, report.host))
    finally:
        conn.close()


def exit_reason(exitcode: int | None) -> str:
    """Why a child that sent nothing ended, in words."""
    if exitcode is None:
        return "process ended without a result (exit code unknown)"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"process killed by {name} (exit code {exitcode}) without a result"
    return f"process exited with code {exitcode} without a result"


def _stop(process: BaseProcess, grace: float = _KILL_GRACE) -> None:
    """Terminate a child, kill it if it outlives `grace`, and reap it."""
    if process.is_alive():
        process.terminate()
        process.join(grace)
    if process.is_alive():
        process.kill()
    process.join()


@dataclass
class _Job:
    index: int
    spec: Any
    process: BaseProcess
    conn: Connection
    start: float
    deadline: float


class LocalBackend:
    """Episodes in child processes on this machine, at most ``workers`` at once.

    Parameters
    ----------
    workers
        Most child processes at once (>= 1; one still runs in a child).
    episode_timeout
        Wall-clock limit per episode, s; a child over it is stopped and its row fails with
        ``EpisodeTimeout``.
    start_method
        The multiprocessing start method; "spawn" gives each episode a fresh interpreter.

    Raises
    ------
    ValueError
        If ``workers`` < 1 or ``episode_timeout`` <= 0.
    """

    name = "local"

    def __init__(self, workers: int = 1, episode_timeout: float = 600.0,
                 start_method: str = "spawn") -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers!r}")
        if not episode_timeout > 0:
            raise ValueError(f"episode_timeout must be positive, got {episode_timeout!r}")
        self.workers = workers
        self.episode_timeout = float(episode_timeout)
        self._ctx = multiprocessing.get_context(start_method)

    def _finish(self, job: _Job) -> EpisodeRow[Any]:
        """The row of a job whose pipe or process is ready; reaps the process."""
        wall = time.monotonic() - job.start
        message: Any = None
        failure: Failure | None = None
        if job.conn.poll():
            try:
                message = job.conn.recv()
            except EOFError:  # the child closed its end without sending
                message = None
            except Exception as exc:  # a report that does not unpickle is the episode's failure
                failure = Failure("ResultUnreadable",
                                  f"result not readable: {type(exc).__name__}: {exc}")
        # Let the child exit on its own (the exit code is known only then); one that sent its
        # report but hangs on the way out is stopped, and the report stands
        job.process.join(_KILL_GRACE)
        _stop(job.process)
        job.conn.close()
        exitcode = job.process.exitcode
        job.process.close()
        if isinstance(message, Report):
            return make_row(job.index, job.spec, message, None, wall, 1, self.name)
        if failure is None:
            failure = Failure("WorkerDied", exit_reason(exitcode))
        return make_row(job.index, job.spec, None, failure, wall, 1, self.name)

    def _timed_out(self, job: _Job, now: float) -> EpisodeRow[Any]:
        peak = peak_rss_mib(job.process.pid) if job.process.pid else None
        _stop(job.process)
        job.conn.close()
        job.process.close()
        failure = Failure("EpisodeTimeout", f"no end within {self.episode_timeout:g} s (wall)")
        return EpisodeRow(job.index, job.spec, spec_seed(job.spec), None, failure,
                          now - job.start, peak, backend=self.name)

    def run(self, specs: Sequence[tuple[int, Any]],
            fn: Callable[[Any], Any]) -> Iterator[EpisodeRow[Any]]:
        """Run ``fn(spec)`` for each ``(index, spec)`` in its own child; yield rows as they end.

        Parameters
        ----------
        specs
            The episodes, each with its index (carried into its row).
        fn
            Runs one episode; module-level (picklable), called in the child.

        Yields
        ------
        EpisodeRow
            One per spec, in the order they end. Closing the generator early (or an exception
            in the consumer) stops the children still running; their episodes yield nothing.
        """
        pending = list(specs)[::-1]  # popped from the end, so started in the given order
        running: list[_Job] = []
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    index, spec = pending.pop()
                    receiver, sender = self._ctx.Pipe(duplex=False)
                    # typeshed types get_context(str) as BaseContext, which has no Process;
                    # at run time it is always a concrete context (spawn, fork, forkserver)
                    process = self._ctx.Process(  # type: ignore[attr-defined]
                        target=_child, args=(fn, spec, sender, os.getpid()),
                        name=f"episode-{index}", daemon=True)
                    process.start()
                    sender.close()  # else the parent's copy keeps the pipe open past its death
                    start = time.monotonic()
                    running.append(_Job(index, spec, process, receiver, start,
                                        start + self.episode_timeout))
                timeout = max(0.0, min(job.deadline for job in running) - time.monotonic())
                ready = set(wait([job.conn for job in running]
                                 + [job.process.sentinel for job in running], timeout))
                now = time.monotonic()
                for job in list(running):
                    if job.conn in ready or job.process.sentinel in ready:
                        running.remove(job)
                        yield self._finish(job)
                    elif now >= job.deadline:
                        running.remove(job)
                        yield self._timed_out(job, now)
        finally:
            # Reached with children still running only when the consumer stopped early
            for job in running:
                if job.process.is_alive():
                    job.process.terminate()
            for job in running:
                _stop(job.process)
                job.conn.close()
