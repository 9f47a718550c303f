"""The Ray back end: each episode a Ray task, its episode in a process of its own, on any node.

Each task asks for ``num_cpus`` (1) and ``memory_mib`` of the cluster and returns the small
`Report` to the driver as data. A session owns its blackboard keys and threads, but a crash or
hang in pybullet takes its whole process down, so an episode never shares its process with
another: by default (``isolation="child"``) a Ray worker,
reused from task to task, runs each episode in a child process it spawns (as the local back
end does, with the same wall-clock timeout, enforced on the node); ``"worker"`` gives every
task a fresh Ray worker instead (``max_calls=1``), which costs a Ray worker start per episode.

Tasks whose process is lost (the episode's child or the Ray worker died: a crash, an OOM kill,
a node that went away) are resubmitted by the driver up to ``max_retries`` times, then become
failed rows. Ray's own task retries are off (``max_retries=0``): retrying here counts every
attempt in the row, and OOM kills, which Ray retries under a separate and by default unbounded
budget, come under the same bound.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

from executive.runner.core import (
    BackendUnavailableError,
    EpisodeRow,
    Failure,
    Report,
    RunnerError,
    execute,
    make_row,
    short,
)

INSTALL_HINT = "pip install -e '.[cluster]'"
# How often the driver re-reads the cluster's CPUs to size what it keeps in flight, s
_RESIZE_PERIOD = 5.0


def load_ray() -> Any:
    """The ``ray`` module.

    Raises
    ------
    BackendUnavailableError
        When Ray is not installed.
    """
    try:
        import ray
    except ImportError:
        raise BackendUnavailableError(
            f"--backend ray needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


Isolation = Literal["child", "worker", "shared"]
ISOLATIONS: tuple[str, ...] = ("child", "worker", "shared")
# Time the driver waits past the episode timeout for a task whose node enforces that timeout
# (isolation "child") before it cancels the task itself, s: a worker and a child to start
_DRIVER_GRACE = 120.0


def _task(fn: Callable[[Any], Any], spec: Any) -> Report:
    """A Ray task that runs its episode in the Ray worker itself."""
    return execute(fn, spec)


@contextmanager
def _without_main_path() -> Iterator[None]:
    """Hide ``__main__.__file__`` while a child is spawned.

    A spawned child first runs its parent's main script (to find what was pickled from it);
    a Ray worker's is Ray's ``default_worker.py``, which imports Ray: about 1 s of each child's
    start, for nothing, since episode functions come from importable modules.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or path is None:
        yield
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


def _task_in_child(fn: Callable[[Any], Any], spec: Any, episode_timeout: float) -> Report:
    """A Ray task that runs its episode in a child process of the Ray worker (the local back
    end, one worker), so the Ray worker can be reused and the timeout holds on the node."""
    from executive.runner.local import LocalBackend

    with _without_main_path():
        row = next(iter(LocalBackend(1, episode_timeout).run([(0, spec)], fn)))
    return Report(row.value, row.failure, row.wall_s, row.peak_rss_mib, row.host)


def _retryable_types(ray: Any) -> tuple[type[BaseException], ...]:
    e = ray.exceptions
    return (e.WorkerCrashedError, e.OutOfMemoryError, e.NodeDiedError, e.LocalRayletDiedError,
            e.ObjectLostError, e.RaySystemError, e.RpcError, e.ObjectStoreFullError)


@dataclass
class _Task:
    index: int
    spec: Any
    attempts: int
    submitted: float
    deadline: float


class RayBackend:
    """Episodes as Ray tasks, locally or on a cluster.

    Parameters
    ----------
    address
        Where the cluster is: None for ``RAY_ADDRESS`` if set, else a new local instance;
        ``"auto"`` for the cluster this machine belongs to (``ray start``); ``"ray://HOST:10001"``
        for a remote head through Ray Client.
    num_cpus
        CPUs each task asks for.
    memory_mib
        Memory each task asks for, MiB (scheduling only: Ray places no more tasks on a node than
        its memory holds); None asks for none.
    max_retries
        Times an episode whose worker was lost is started again before its row fails.
    episode_timeout
        Wall-clock limit per episode, s; its row fails with ``EpisodeTimeout``. With isolation
        "child" the node stops the episode's child that long after it started (the driver
        cancels the task only `_DRIVER_GRACE` s later); otherwise the driver counts from
        submission and cancels the task (its worker killed).
    max_in_flight
        Most tasks submitted and unfinished at once; None: the cluster's CPUs over
        ``num_cpus``, re-read every few seconds (nodes that join are used). Keeping no more in
        flight than can run makes a timeout counted from submission count running time.
    isolation
        Where an episode runs: "child" (default), a child process that a reused Ray worker
        spawns for it; "worker", a fresh Ray worker per task (Ray's ``max_calls=1``);
        "shared", the Ray worker itself, reused (quickest for trivial episodes, but one
        episode's process state reaches the next: only for episodes that keep none).
    init_kwargs
        Extra arguments to ``ray.init`` when this back end starts a local instance.

    Raises
    ------
    ValueError
        For a bad count or limit.
    """

    name = "ray"

    def __init__(self, address: str | None = None, *, num_cpus: float = 1.0,
                 memory_mib: float | None = None, max_retries: int = 2,
                 episode_timeout: float = 600.0, max_in_flight: int | None = None,
                 isolation: Isolation = "child",
                 init_kwargs: dict[str, Any] | None = None) -> None:
        if not num_cpus > 0:
            raise ValueError(f"num_cpus must be positive, got {num_cpus!r}")
        if memory_mib is not None and not memory_mib > 0:
            raise ValueError(f"memory_mib must be positive, got {memory_mib!r}")
        if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
            raise ValueError(f"max_retries must be a non-negative integer, got {max_retries!r}")
        if not episode_timeout > 0:
            raise ValueError(f"episode_timeout must be positive, got {episode_timeout!r}")
        if isolation not in ISOLATIONS:
            raise ValueError(f"isolation must be one of {ISOLATIONS}, got {isolation!r}")
        if max_in_flight is not None and max_in_flight < 1:
            raise ValueError(f"max_in_flight must be at least 1, got {max_in_flight!r}")
        self.address = address
        self.num_cpus = float(num_cpus)
        self.memory_mib = memory_mib
        self.max_retries = max_retries
        self.episode_timeout = float(episode_timeout)
        self.max_in_flight = max_in_flight
        self.isolation = isolation
        self.init_kwargs = dict(init_kwargs or {})
        self._started = False  # this back end started the Ray instance (and shuts it down)

    def connect(self) -> Any:
        """Connect to (or start) Ray unless this process already has; returns ``ray``.

        Raises
        ------
        BackendUnavailableError
            When Ray is not installed.
        RunnerError
            When the cluster cannot be reached.
        """
        ray = load_ray()
        if ray.is_initialized():
            return ray
        local = self.address is None and not os.environ.get("RAY_ADDRESS")
        kwargs: dict[str, Any] = {"log_to_driver": False}
        if local:
            kwargs |= {"include_dashboard": False, **self.init_kwargs}
        try:
            ray.init(address=self.address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = self.address or os.environ.get("RAY_ADDRESS") or "a local instance"
            raise RunnerError(f"cannot start Ray at {where}: {short(str(exc), 300)}") from None
        self._started = True
        return ray

    def close(self) -> None:
        """Shut Ray down if this back end started it."""
        if self._started:
            import ray

            ray.shutdown()
            self._started = False

    def _capacity(self, ray: Any) -> int:
        if self.max_in_flight is not None:
            return self.max_in_flight
        cpus = float(ray.cluster_resources().get("CPU", 1.0))
        return max(1, int(cpus // self.num_cpus))

    def _classify(self, ray: Any, exc: BaseException) -> tuple[bool, Failure]:
        """(retry?, the failure) for an error ``ray.get`` raised."""
        retryable = _retryable_types(ray)
        if isinstance(exc, ray.exceptions.TaskCancelledError):
            return False, Failure("EpisodeTimeout",
                                  f"no end within {self.episode_timeout:g} s (wall)")
        if isinstance(exc, ray.exceptions.RayTaskError):
            # Raised outside the episode function (its own exceptions come back in the
            # report): a system failure in the task retries, anything else is the row's end
            cause = getattr(exc, "cause", None) or exc
            if isinstance(cause, (*retryable, MemoryError, SystemExit)):
                return True, Failure(type(cause).__name__, short(str(cause)))
            return False, Failure(type(cause).__name__, short(str(cause)), raised=True)
        return isinstance(exc, retryable), Failure(type(exc).__name__, short(str(exc)))

    def run(self, specs: Sequence[tuple[int, Any]],
            fn: Callable[[Any], Any]) -> Iterator[EpisodeRow[Any]]:
        """Run ``fn(spec)`` for each ``(index, spec)`` as a Ray task; yield rows as they end.

        Parameters
        ----------
        specs
            The episodes, each with its index (carried into its row).
        fn
            Runs one episode; module-level (picklable) and importable on every node.

        Yields
        ------
        EpisodeRow
            One per spec, in the order they end. Closing the generator early cancels the tasks
            still in flight; their episodes yield nothing.

        Raises
        ------
        BackendUnavailableError, RunnerError
            As `connect`.
        """
        ray = self.connect()
        options: dict[str, Any] = {"num_cpus": self.num_cpus, "max_retries": 0,
                                   "retry_exceptions": False}
        if self.memory_mib is not None:
            options["memory"] = int(self.memory_mib * 2**20)
        if self.isolation == "worker":
            options["max_calls"] = 1  # only ray.remote takes it, not .options()
        in_child = self.isolation == "child"
        remote = ray.remote(**options)(_task_in_child if in_child else _task)
        # the node enforces the timeout on the child; the driver's is a backstop
        limit = self.episode_timeout + (_DRIVER_GRACE if in_child else 0.0)
        pending = list(specs)[::-1]  # popped from the end, so submitted in the given order
        flight: dict[Any, _Task] = {}
        capacity, sized = self._capacity(ray), time.monotonic()

        def submit(index: int, spec: Any, attempts: int) -> None:
            now = time.monotonic()
            ref = remote.remote(fn, spec, self.episode_timeout) if in_child else \
                remote.remote(fn, spec)
            flight[ref] = _Task(index, spec, attempts, now, now + limit)

        try:
            while pending or flight:
                if time.monotonic() - sized > _RESIZE_PERIOD:
                    capacity, sized = self._capacity(ray), time.monotonic()
                while pending and len(flight) < capacity:
                    submit(*pending.pop(), 1)
                timeout = max(0.0, min(t.deadline for t in flight.values()) - time.monotonic())
                ready, _ = ray.wait(list(flight), num_returns=1, timeout=timeout)
                now = time.monotonic()
                for ref in ready:
                    task = flight.pop(ref)
                    try:
                        report = ray.get(ref)
                    except Exception as exc:  # the task's end, whatever Ray says it was
                        retry, failure = self._classify(ray, exc)
                        if retry and task.attempts <= self.max_retries:
                            submit(task.index, task.spec, task.attempts + 1)
                            continue
                        yield make_row(task.index, task.spec, None, failure,
                                       now - task.submitted, task.attempts, self.name)
                        continue
                    if not isinstance(report, Report):
                        failure = Failure("ResultUnreadable", "the task returned "
                                          f"{type(report).__name__}, not a report")
                        yield make_row(task.index, task.spec, None, failure,
                                       now - task.submitted, task.attempts, self.name)
                        continue
                    lost = report.failure is not None and report.failure.type == "WorkerDied"
                    if lost and task.attempts <= self.max_retries:
                        # the episode's child died without a result: lost as a worker is
                        submit(task.index, task.spec, task.attempts + 1)
                        continue
                    yield make_row(task.index, task.spec, report, None, report.wall_s,
                                   task.attempts, self.name)
                for ref, task in list(flight.items()):
                    if ref not in ready and now >= task.deadline:
                        flight.pop(ref)
                        ray.cancel(ref, force=True)
                        failure = Failure("EpisodeTimeout", f"no end within {limit:g} s (wall)")
                        yield make_row(task.index, task.spec, None, failure,
                                       now - task.submitted, task.attempts, self.name)
        finally:
            for ref in flight:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - a task that ended meanwhile is fine
                    pass

