"""The Ray back end on a local Ray instance (2 CPUs): the same rows as the local back end, and
lost workers retried then failed. Skipped where Ray is not installed; the tests that start Ray
run in the integration lane."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ray = pytest.importorskip("ray")

from executive.runner import LocalBackend, run_episodes  # noqa: E402 - after the skip
from executive.runner.ray_backend import RayBackend  # noqa: E402
from tests.runner_episodes import FakeSpec, fake_episode  # noqa: E402

ROOT = str(Path(__file__).resolve().parent.parent)


@pytest.fixture(scope="module")
def local_ray() -> Iterator[Any]:
    """A local Ray instance with 2 CPUs whose workers import ``tests.*`` from the repository.

    Ray puts the driver's working directory on its workers' path; a runtime_env would do it
    too but starts every worker through a second interpreter (much slower)."""
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        yield ray
    finally:
        ray.shutdown()
        os.chdir(cwd)


def _outcomes(rows: list[Any]) -> list[tuple[int, Any, Any, str | None]]:
    return sorted((r.index, r.spec, r.value, None if r.failure is None else r.failure.reason)
                  for r in rows)


@pytest.mark.integration
def test_ray_and_local_give_the_same_rows(local_ray: Any) -> None:
    specs = [FakeSpec("e", seed) for seed in range(6)] + [FakeSpec("r", 9, "raise")]
    via_ray = list(run_episodes(specs, fake_episode, RayBackend(episode_timeout=60.0)))
    via_local = list(run_episodes(specs, fake_episode, LocalBackend(workers=2)))
    assert _outcomes(via_ray) == _outcomes(via_local)
    assert len(via_ray) == len(specs)
    raised = next(r for r in via_ray if r.spec.mode == "raise")
    assert raised.failure is not None and raised.failure.raised
    assert "runner_episodes.py" in raised.failure.traceback
    for row in via_ray:
        assert row.backend == "ray" and row.attempts == 1 and row.wall_s >= 0
        assert row.peak_rss_mib is not None and row.peak_rss_mib > 1.0
    # one process per episode (a child of the reused Ray worker)
    assert len({r.host for r in via_ray}) == len(specs)


@pytest.mark.parametrize(("isolation", "lost"), [("child", "WorkerDied"),
                                                 ("worker", "WorkerCrashedError")])
@pytest.mark.integration
def test_a_lost_worker_is_retried_then_failed(local_ray: Any, tmp_path: Path, isolation: str,
                                              lost: str) -> None:
    """``os._exit`` in the episode: its child (isolation "child") or its Ray worker
    ("worker") dies; the episode starts again, twice, then its row fails."""
    specs = [FakeSpec("dies", 0, "exit"), FakeSpec("once", 1, "exit_once",
                                                   marker=str(tmp_path / "m")),
             FakeSpec("ok", 2)]
    backend = RayBackend(max_retries=2, episode_timeout=60.0,
                         isolation=isolation)  # type: ignore[arg-type]
    dies, once, ok = sorted(run_episodes(specs, fake_episode, backend), key=lambda r: r.index)
    assert dies.failure is not None and dies.failure.type == lost
    assert dies.attempts == 3 and not dies.failure.raised and dies.value is None
    assert once.ok and once.attempts == 2 and once.value["square"] == 1
    assert ok.ok and ok.attempts == 1


@pytest.mark.integration
def test_a_task_over_its_time_is_cancelled(local_ray: Any) -> None:
    specs = [FakeSpec("h", 0, "hang", 60.0), FakeSpec("ok", 1)]
    hung, ok = sorted(run_episodes(specs, fake_episode, RayBackend(episode_timeout=12.0)),
                      key=lambda r: r.index)
    assert hung.failure is not None and hung.failure.type == "EpisodeTimeout"
    assert hung.failure.reason == "no end within 12 s (wall)"
    assert ok.ok


def test_ray_backend_refuses_bad_options() -> None:
    for kwargs in ({"num_cpus": 0}, {"memory_mib": -1}, {"max_retries": -1},
                   {"episode_timeout": 0}, {"max_in_flight": 0}, {"isolation": "none"}):
        with pytest.raises(ValueError):
            RayBackend(**kwargs)


def test_without_ray_the_backend_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    from executive.runner import BackendUnavailableError

    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail
    with pytest.raises(BackendUnavailableError, match=r"pip install -e '\.\[cluster\]'"):
        RayBackend().connect()


def test_what_ray_raises_is_retried_only_when_a_worker_was_lost() -> None:
    e = ray.exceptions
    backend = RayBackend(episode_timeout=30.0)
    for exc in (e.WorkerCrashedError(), e.OutOfMemoryError("killed by the memory monitor"),
                e.NodeDiedError("node gone"), e.RayTaskError("f", "tb", MemoryError("oom"))):
        retry, failure = backend._classify(ray, exc)
        assert retry and not failure.raised, exc
    assert backend._classify(ray, e.OutOfMemoryError("x"))[1].type == "OutOfMemoryError"
    retry, failure = backend._classify(ray, e.RayTaskError(
        "f", "tb", ModuleNotFoundError("No module named 'x'")))
    assert not retry and failure.reason == "ModuleNotFoundError: No module named 'x'"
    retry, failure = backend._classify(ray, e.TaskCancelledError())
    assert not retry and failure.reason == "no end within 30 s (wall)"
    retry, failure = backend._classify(ray, e.TaskUnschedulableError("too much memory asked"))
    assert not retry and failure.type == "TaskUnschedulableError"
