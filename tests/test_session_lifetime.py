"""A session owns its state: its blackboard keys, its job threads. Sessions run one after
another in one process with bounded threads and memory, and side by side without seeing each
other."""

from __future__ import annotations

import asyncio
import ctypes
import gc
import threading
import time

import py_trees
import pytest

from behaviours.context import NAMESPACE, LeafContext
from behaviours.workers import LeafWorkers, WorkersClosedError
from executive.config import SessionConfig
from executive.session_result import SessionResult
from executive.sim.session import run_simulated


def _names() -> set[str]:
    return {t.name for t in threading.enumerate()}


def test_workers_run_calls_and_coroutines_and_wait_for_both() -> None:
    gate = threading.Event()

    async def request() -> str:
        await asyncio.sleep(0.05)
        return "reply"

    with LeafWorkers(name="w-test") as workers:
        call = workers.submit(lambda: gate.wait(5.0) and 7)
        coro = workers.submit(request())
        assert not workers.wait(timeout=0.01)  # the call waits on the gate
        assert workers.in_flight() == 2
        gate.set()
        assert workers.wait(timeout=5.0)
        assert (call.result(), coro.result()) == (7, "reply")
        assert workers.in_flight() == 0


def test_closed_workers_refuse_jobs_and_their_threads_end() -> None:
    before = _names()
    workers = LeafWorkers(name="w-close")

    async def forever() -> None:
        await asyncio.sleep(3600)

    pending = workers.submit(forever())
    workers.submit(lambda: None).result(timeout=5.0)
    assert any(n.startswith("w-close") for n in _names() - before)
    workers.close()
    workers.close()  # twice is harmless
    assert pending.cancelled()
    with pytest.raises(WorkersClosedError):
        workers.submit(lambda: None)
    coro = forever()
    with pytest.raises(WorkersClosedError):
        workers.submit(coro)
    deadline = time.monotonic() + 5.0
    while any(n.startswith("w-close") for n in _names()) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not any(n.startswith("w-close") for n in _names()), "a worker thread outlived close"


def test_workers_refuse_no_threads() -> None:
    with pytest.raises(ValueError, match="max_workers"):
        LeafWorkers(max_workers=0)


def test_leaves_of_two_contexts_write_their_own_namespaces() -> None:
    from behaviours.common import HandoverLeaf

    class Writer(HandoverLeaf):
        writes = ("failure",)

        def step(self) -> py_trees.common.Status:
            return self.fail(f"from {self.name}")

    config = SessionConfig()
    leaves = []
    for tag in ("a", "b"):
        leaf = Writer(tag)
        leaf.setup(context=LeafContext(platform=object(),  # type: ignore[arg-type]
                                       config=config, namespace=f"{NAMESPACE}/{tag}"))
        leaf.tick_once()
        leaves.append(leaf)
    board = py_trees.blackboard.Blackboard
    assert board.get(f"{NAMESPACE}/a/failure") == "a: from a"
    assert board.get(f"{NAMESPACE}/b/failure") == "b: from b"
    clients = len(board.clients)
    for leaf in leaves:
        leaf.detach_blackboard()
        leaf.detach_blackboard()  # twice is harmless
    assert len(board.clients) == clients - 2


def test_a_leaf_has_no_blackboard_before_setup() -> None:
    from behaviours.common import HandoverLeaf

    with pytest.raises(RuntimeError, match="before setup"):
        _ = HandoverLeaf("unset").bb


def _short(object_name: str, seed: int, seconds: float = 3.0) -> SessionConfig:
    config = SessionConfig(object=object_name, seed=seed)
    return config.model_copy(update={
        "tree": config.tree.model_copy(update={"max_duration": seconds})})


def _rss_mib() -> float:
    """Resident memory, MiB, after glibc hands its free heap pages back.

    Without the trim the reading is the allocator's, not the sessions': glibc keeps freed
    pages in its per-thread arenas, and one process's reading jumped by 25-30 MiB between
    consecutive sessions with nothing held (measured: 277-306 MiB untrimmed, 241.6 to 246.3
    MiB trimmed over sessions 10-50).
    """
    gc.collect()
    try:
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: read it as it is
        pass
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


@pytest.mark.integration
def test_fifty_sessions_in_one_process_keep_threads_memory_and_blackboard_bounded() -> None:
    board = py_trees.blackboard.Blackboard
    rss: list[float] = []
    threads: list[int] = []
    left: list[tuple[int, int, int]] = []
    run_simulated(_short("mug", 0))  # imports, caches and pools that live for the process
    base_threads = threading.active_count()
    base_board = (len(board.storage), len(board.metadata), len(board.clients))
    for i in range(50):
        result = run_simulated(_short(("mug", "knife", "wrench")[i % 3], i))
        # each went past perceive into the asynchronous leaves (grounding, grasp planning)
        assert result.steps["Ground regions"].status != "not run", result.reason
        threads.append(threading.active_count())
        left.append((len(board.storage), len(board.metadata), len(board.clients)))
        rss.append(_rss_mib())
    assert max(threads) <= base_threads + 1, threads  # a closing pool thread may linger
    assert set(left) == {base_board}, "a session left keys or clients on the blackboard"
    # Over the second half: in a test worker that ran hundreds of tests first (1.2 GB), the
    # trimmed reading still rose 64 MiB over sessions 10-30 and 4 MiB over 30-50, a warm-up
    # that flattens; a leak does not. 32 MiB over 25 sessions fails one of 1.3 MiB a session.
    growth = rss[-1] - rss[24]
    assert growth < 32.0, f"memory grew {growth:.0f} MiB from session 25 to 50: {rss}"


@pytest.mark.integration
def test_two_sessions_side_by_side_give_their_own_episodes() -> None:
    requests = [_short("mug", 1, 6.0), _short("wrench", 2, 6.0)]
    alone = [run_simulated(c).digest for c in requests]
    together: list[SessionResult | BaseException | None] = [None, None]

    def run(i: int) -> None:
        try:
            together[i] = run_simulated(requests[i])
        except BaseException as exc:
            together[i] = exc

    workers = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in workers:
        t.start()
    for t in workers:
        t.join(timeout=300.0)
    got = [r.digest if isinstance(r, SessionResult) else repr(r) for r in together]
    assert got == alone


def test_an_async_leaf_takes_its_result_on_the_next_tick_however_fast_the_job() -> None:
    """A job done before the tick that started it ends would otherwise end that tick or the
    next by thread timing, and the same seed would give two episodes."""
    from behaviours.common import AsyncLeaf

    class Instant(AsyncLeaf):
        def job(self) -> object:
            return lambda: 42

        def done(self, result: object) -> py_trees.common.Status:
            self.feedback_message = f"got {result}"
            return py_trees.common.Status.SUCCESS

    class DoneAtOnce(LeafWorkers):
        # the race's worst case: the job is over before submit returns
        def submit(self, work):  # type: ignore[no-untyped-def, override]
            future = super().submit(work)
            future.result(timeout=5.0)
            return future

    with DoneAtOnce(name="w-instant") as workers:
        leaf = Instant("instant")
        leaf.setup(context=LeafContext(platform=object(),  # type: ignore[arg-type]
                                       config=SessionConfig(), workers=workers,
                                       namespace=f"{NAMESPACE}/instant"))
        statuses = []
        for _ in range(2):
            leaf.tick_once()
            statuses.append(leaf.status)
        leaf.detach_blackboard()
    assert statuses == [py_trees.common.Status.RUNNING, py_trees.common.Status.SUCCESS]
    assert leaf.feedback_message == "got 42"
