"""One campaign runner for fault campaigns and the benchmark: episodes in worker processes,
locally or on a Ray cluster, each result yielded as it ends.

A campaign is a list of specs (picklable, frozen dataclasses) and a module-level function that
runs one. `run_episodes` hands them to a back end (`LocalBackend`: child processes on this
machine, the default; `RayBackend`: Ray tasks, locally or on a cluster) and yields one
`EpisodeRow` per spec, in the order they end, with its seed, wall time, peak memory and, when
it failed (raised, died, ran out of time), a `Failure`: a runner never stops because of one
episode. `results` keeps every row in a JSONL file as it ends, so a campaign can be resumed
and its report rebuilt; `progress` shows it.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator, Sequence
from typing import Any, TypeVar

from executive.runner.core import (
    Backend,
    BackendUnavailableError,
    EpisodeRow,
    Failure,
    Report,
    RunnerError,
)
from executive.runner.local import LocalBackend

S = TypeVar("S")

BACKENDS = ("local", "ray")


def run_episodes(specs: Sequence[S], fn: Callable[[S], Any], backend: Backend | None = None,
                 skip: Collection[int] = ()) -> Iterator[EpisodeRow[S]]:
    """Run ``fn(spec)`` for every spec on ``backend``; yield each row as the episode ends.

    Parameters
    ----------
    specs
        The episodes (picklable).
    fn
        Runs one episode; module-level, so a worker imports it by name.
    backend
        Where they run; None: `LocalBackend` with one worker.
    skip
        Indices into ``specs`` not to run (done before, in a resumed campaign).

    Yields
    ------
    EpisodeRow
        One per spec not skipped, in the order they end; ``row.index`` is the spec's index.
        Closing the generator early stops the episodes in flight.
    """
    backend = backend if backend is not None else LocalBackend()
    todo = [(i, spec) for i, spec in enumerate(specs) if i not in skip]
    if todo:
        yield from backend.run(todo, fn)


def make_backend(name: str, *, workers: int, episode_timeout: float,
                 ray_address: str | None = None, memory_mib: float | None = None,
                 max_retries: int = 2, max_in_flight: int | None = None) -> Backend:
    """A back end by name, as the command line asks for it.

    Parameters
    ----------
    name
        ``"local"`` or ``"ray"``.
    workers
        Local: child processes at once. Ray: ignored unless ``max_in_flight`` is given.
    episode_timeout
        Wall-clock limit per episode, s.
    ray_address, memory_mib, max_retries, max_in_flight
        `RayBackend`'s.

    Raises
    ------
    ValueError
        For an unknown name or a bad option.
    BackendUnavailableError
        For ``"ray"`` when Ray is not installed.
    """
    if name == "local":
        return LocalBackend(workers, episode_timeout)
    if name == "ray":
        from executive.runner.ray_backend import RayBackend, load_ray

        load_ray()
        return RayBackend(ray_address, memory_mib=memory_mib, max_retries=max_retries,
                          episode_timeout=episode_timeout, max_in_flight=max_in_flight)
    raise ValueError(f"unknown back end {name!r}; known: {', '.join(BACKENDS)}")


__all__ = ["BACKENDS", "Backend", "BackendUnavailableError", "EpisodeRow", "Failure",
           "LocalBackend", "Report", "RunnerError", "make_backend", "run_episodes"]
