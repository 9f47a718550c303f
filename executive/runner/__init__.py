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


__all__ = ["BACKENDS", "Backend", "BackendUnavailableError", "EpisodeRow", "Failure",
           "LocalBackend", "Report", "RunnerError", "run_episodes"]
