"""The threads one session's leaves run their jobs on: a small thread pool for computation and
one asyncio loop for network requests.

Each session owns one `LeafWorkers` and closes it when it ends, so a process can run sessions
one after another (a campaign worker, a Ray actor) or side by side (the operator service) with
no thread, job or wait shared between them.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import threading
from collections.abc import Callable, Coroutine
from typing import Any

__all__ = ["LeafWorkers", "WorkersClosedError"]


class WorkersClosedError(RuntimeError):
    """A job was submitted after the session's workers were closed."""


class LeafWorkers:
    """A thread pool for computation and an I/O event loop, both started on first use.

    Parameters
    ----------
    max_workers
        Threads for computation jobs (a leaf's planning or perception).
    name
        Prefix of the threads' names (seen in a debugger and in ``threading.enumerate()``).
    """

    def __init__(self, max_workers: int = 2, name: str = "handover-leaf") -> None:
        if max_workers < 1:
            raise ValueError(f"max_workers must be at least 1, got {max_workers!r}")
        self.max_workers = max_workers
        self.name = name
        self._lock = threading.Lock()
        self._executor: cf.ThreadPoolExecutor | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: threading.Thread | None = None
        self._in_flight: set[cf.Future[Any]] = set()
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def submit(self, work: Callable[[], Any] | Coroutine[Any, Any, Any]) -> cf.Future[Any]:
        """Run ``work``: a coroutine on the I/O loop (cancelling its future really stops it),
        a plain callable on a pool thread."""
        with self._lock:
            if self._closed:
                if asyncio.iscoroutine(work):
                    work.close()
                raise WorkersClosedError("the session's workers are closed: no job may start")
            if asyncio.iscoroutine(work):
                future = asyncio.run_coroutine_threadsafe(work, self._io_loop())
            else:
                if self._executor is None:
                    self._executor = cf.ThreadPoolExecutor(
                        max_workers=self.max_workers, thread_name_prefix=self.name)
                future = self._executor.submit(work)  # type: ignore[arg-type]
            self._in_flight.add(future)
        future.add_done_callback(self._done)
        return future

    def _io_loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            self._loop = asyncio.new_event_loop()
            self._loop_thread = threading.Thread(target=_serve, args=(self._loop,),
                                                 name=f"{self.name}-io", daemon=True)
            self._loop_thread.start()
        return self._loop

    def _done(self, future: cf.Future[Any]) -> None:
        with self._lock:
            self._in_flight.discard(future)

    def forget(self, future: cf.Future[Any]) -> None:
        """Stop waiting for ``future`` (a cancelled job whose thread may still be running)."""
        self._done(future)

    def in_flight(self) -> int:
        """How many jobs have started and not ended."""
        with self._lock:
            return sum(1 for f in self._in_flight if not f.done())

    def wait(self, timeout: float) -> bool:
        """Block until every job in flight is done, or ``timeout`` s pass (then False).

        A simulation calls this between ticks so simulated time stands still while the robot
        thinks, which makes episodes repeatable whatever the machine's speed.
        """
        with self._lock:
            pending = [f for f in self._in_flight if not f.done()]
        if not pending:
            return True
        _, not_done = cf.wait(pending, timeout=timeout)
        return not not_done

    def close(self, timeout: float = 5.0) -> None:
        """Cancel what has not started, stop the I/O loop and let the pool's threads end.

        A computation already running cannot be interrupted: its thread ends when the job
        does (its result is dropped). Closing twice is harmless.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            pending = list(self._in_flight)
            executor, loop, thread = self._executor, self._loop, self._loop_thread
            self._executor = self._loop = self._loop_thread = None
        for future in pending:
            future.cancel()
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)
        if loop is not None and thread is not None:
            loop.call_soon_threadsafe(loop.stop)
            thread.join(timeout)

    def __enter__(self) -> LeafWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _serve(loop: asyncio.AbstractEventLoop) -> None:
    """The I/O thread: run the loop until stopped, then let every unfinished request see
    its cancellation (its connection closes) and close the loop."""
    try:
        loop.run_forever()
    finally:
        tasks = asyncio.all_tasks(loop)
        for task in tasks:
            task.cancel()
        if tasks:
            loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
        loop.close()
