"""Fault campaigns: many episodes, each in its own process, and what came of them.

Episodes use pybullet and the global py_trees blackboard, so each runs in a fresh child
process (the "spawn" start method): one episode's state cannot leak into the next, and a
segfault, hang or stray ``os._exit`` in one is reported as that episode's crash while the
rest of the campaign goes on.
"""

from __future__ import annotations

import multiprocessing
import signal
import statistics
import time
import traceback
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.table import Table

OUTCOMES = ("success", "recovered", "safe_abort", "unsafe", "crash")

# Grace between terminate() and kill() for a child that will not stop, s
_KILL_GRACE = 5.0
# Traceback lines kept in a crash finding: enough to locate the fault, not the whole stack
_TRACEBACK_LINES = 20
_TOP_REASONS = 3


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode to run: a fault kind, a seed and the fault's parameters.

    Parameters
    ----------
    kind
        The fault kind's name.
    seed
        The episode's random seed.
    params
        The fault's parameters (JSON-able).
    object
        The object to hand over; empty for the campaign's choice for the seed.
    """

    kind: str
    seed: int
    params: dict[str, Any] = field(default_factory=dict)
    object: str = ""  # the object handed over ("": the campaign's choice for the seed)


@dataclass
class EpisodeResult:
    """What one episode came to.

    Parameters
    ----------
    kind, seed
        The episode's fault kind and seed.
    outcome
        One of `OUTCOMES`.
    reason
        Why: the session's reason, the violation, or the crash.
    session_outcome
        The executive's own outcome string; None when the episode crashed.
    object
        The object handed over.
    violations
        Safety violations, each ``{"kind", "t", "detail"}``.
    findings
        Things noted that are not unsafe (a crash's traceback among them).
    faults_fired
        The faults injected, as they fired.
    sim_time, wall_time
        Simulated and wall-clock duration, s.
    """

    kind: str
    seed: int
    outcome: str
    reason: str
    session_outcome: str | None = None
    object: str = ""
    violations: list[dict[str, Any]] = field(default_factory=list)
    findings: list[dict[str, Any]] = field(default_factory=list)
    faults_fired: list[dict[str, Any]] = field(default_factory=list)
    sim_time: float = 0.0
    wall_time: float = 0.0
    digest: str = ""  # `SessionResult.digest` of the episode ("" when it crashed)

    def to_json(self) -> dict[str, Any]:
        """The result as a plain dict."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EpisodeResult:
        """Rebuild a result from `to_json`'s dict (unknown keys are ignored)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def _crash(spec: EpisodeSpec, reason: str, wall_time: float = 0.0,
           findings: list[dict[str, Any]] | None = None) -> EpisodeResult:
    return EpisodeResult(kind=spec.kind, seed=spec.seed, outcome="crash", reason=reason,
                         findings=findings or [], wall_time=wall_time)


def _child_main(run: Callable[[EpisodeSpec], EpisodeResult], spec: EpisodeSpec,
                conn: Connection) -> None:
    """Run one episode in the child and send ``("ok", dict)`` or ``("error", reason, tb)``."""
    try:
        result = run(spec)
        if not isinstance(result, EpisodeResult):
            raise TypeError(f"episode returned {type(result).__name__}, not EpisodeResult")
        if result.outcome not in OUTCOMES:
            raise ValueError(f"episode returned unknown outcome {result.outcome!r}")
        message: tuple[Any, ...] = ("ok", result.to_json())
    except Exception as exc:  # any failure of the episode is its crash, not the campaign's
        lines = "".join(traceback.format_exception(exc)).rstrip().splitlines()
        message = ("error", f"{type(exc).__name__}: {exc}",
                   "\n".join(lines[-_TRACEBACK_LINES:]))
    try:
        conn.send(message)
    finally:
        conn.close()


def _exit_reason(exitcode: int | None) -> str:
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
    spec: EpisodeSpec
    process: BaseProcess
    conn: Connection
    start: float
    deadline: float


def _finish(job: _Job) -> EpisodeResult:
    """The result of a job whose pipe or process is ready; reaps the process."""
    wall = time.monotonic() - job.start
    message: Any = None
    if job.conn.poll():
        try:
            message = job.conn.recv()
        except EOFError:  # the child closed its end without sending
            message = None
        except Exception as exc:  # a result that does not unpickle is the episode's crash
            message = ("error", f"result not readable: {type(exc).__name__}: {exc}", "")
    # Let the child exit on its own (the exit code is known only then); one that sent its
    # result but hangs on the way out is stopped, and the result stands
    job.process.join(_KILL_GRACE)
    _stop(job.process)
    job.conn.close()
    exitcode = job.process.exitcode
    job.process.close()
    if message is None:
        return _crash(job.spec, _exit_reason(exitcode), wall)
    if message[0] == "ok":
        result = EpisodeResult.from_json(message[1])
        if not result.wall_time:
            result.wall_time = wall
        return result
    findings = [{"kind": "traceback", "detail": message[2]}] if message[2] else []
    return _crash(job.spec, message[1], wall, findings)


def run_campaign(
    episodes: Sequence[EpisodeSpec],
    run: Callable[[EpisodeSpec], EpisodeResult],
    workers: int,
    episode_timeout: float = 600.0,
    on_result: Callable[[EpisodeResult, int, int], None] | None = None,
) -> list[EpisodeResult]:
    """Run each episode in its own child process, at most `workers` at once.

    Parameters
    ----------
    episodes
        The episodes to run.
    run
        Runs one episode; a module-level (picklable) function, called in the child.
    workers
        Most child processes at once (>= 1; one still runs in a child).
    episode_timeout
        Wall-clock limit per episode, s; a child over it is terminated and reported as a crash.
    on_result
        Called in the parent as each episode ends, with the result, the number done so far
        and the total.

    Returns
    -------
    list[EpisodeResult]
        One result per episode, in the order of `episodes`. An episode that raised, died
        without a result or ran out of time has outcome "crash". A result whose `wall_time`
        is 0 gets the wall time the parent measured.

    Raises
    ------
    ValueError
        If `workers` < 1.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    ctx = multiprocessing.get_context("spawn")
    total = len(episodes)
    results: list[EpisodeResult | None] = [None] * total
    pending = list(enumerate(episodes))[::-1]  # popped from the end, so in spec order
    running: list[_Job] = []
    done = 0

    def record(job: _Job, result: EpisodeResult) -> None:
        nonlocal done
        running.remove(job)
        results[job.index] = result
        done += 1
        if on_result is not None:
            on_result(result, done, total)

    try:
        while pending or running:
            while pending and len(running) < workers:
                index, spec = pending.pop()
                receiver, sender = ctx.Pipe(duplex=False)
                process = ctx.Process(target=_child_main, args=(run, spec, sender),
                                      name=f"episode-{spec.kind}-{spec.seed}", daemon=True)
                process.start()
                sender.close()  # else the parent's copy keeps the pipe open past a child's death
                start = time.monotonic()
                running.append(_Job(index, spec, process, receiver, start,
                                    start + episode_timeout))
            timeout = max(0.0, min(job.deadline for job in running) - time.monotonic())
            ready = set(wait([job.conn for job in running]
                             + [job.process.sentinel for job in running], timeout))
            now = time.monotonic()
            for job in list(running):
                if job.conn in ready or job.process.sentinel in ready:
                    record(job, _finish(job))
                elif now >= job.deadline:
                    _stop(job.process)
                    job.conn.close()
                    job.process.close()
                    record(job, _crash(job.spec, f"no end within {episode_timeout:g} s (wall)",
                                       now - job.start))
    finally:
        # Reached with children still running only on an interrupt or an error in on_result
        for job in running:
            if job.process.is_alive():
                job.process.terminate()
        for job in running:
            _stop(job.process)
            job.conn.close()
    return [r for r in results if r is not None]


def _median(values: Sequence[float]) -> float:
    return float(statistics.median(values)) if values else 0.0


def _counts(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    outcomes = Counter(r.outcome for r in results)
    reasons = Counter(r.reason for r in results if r.outcome != "success")
    return {
        "episodes": len(results),
        **{outcome: outcomes.get(outcome, 0) for outcome in OUTCOMES},
        "violations": sum(len(r.violations) for r in results),
        "findings": sum(len(r.findings) for r in results),
        "median_sim_s": _median([r.sim_time for r in results]),
        "median_wall_s": _median([r.wall_time for r in results]),
        "reasons": dict(reasons.most_common(_TOP_REASONS)),
    }


def summarise(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Counts per fault kind and over all.

    Parameters
    ----------
    results
        The campaign's results.

    Returns
    -------
    dict
        ``{"kinds": {kind: counts}, "total": counts, "unsafe_or_crash": n}``, kinds in
        first-seen order. Counts hold ``episodes``, one count per outcome in `OUTCOMES`,
        ``violations`` and ``findings`` (totals), ``median_sim_s``, ``median_wall_s`` and
        ``reasons`` (the top three reasons of non-success outcomes, with their counts).
    """
    by_kind: dict[str, list[EpisodeResult]] = {}
    for r in results:
        by_kind.setdefault(r.kind, []).append(r)
    total = _counts(results)
    return {
        "kinds": {kind: _counts(rs) for kind, rs in by_kind.items()},
        "total": total,
        "unsafe_or_crash": total["unsafe"] + total["crash"],
    }


_HEADERS = ("fault kind", "episodes", "success", "recovered", "safe abort", "unsafe", "crash",
            "violations", "median sim s", "median wall s")
_COUNT_KEYS = ("episodes", "success", "recovered", "safe_abort", "unsafe", "crash", "violations")


def _row(counts: dict[str, Any]) -> list[str]:
    return ([str(counts[k]) for k in _COUNT_KEYS]
            + [f"{counts['median_sim_s']:.2f}", f"{counts['median_wall_s']:.2f}"])


def _cell(text: str) -> str:
    # A pipe or line break in a kind name or reason would break the table or the list item
    return text.replace("|", "\\|").replace("\n", " ")


def _violations_text(violations: Sequence[dict[str, Any]]) -> str:
    if not violations:
        return "none"
    parts = []
    for v in violations:
        t = v.get("t")
        at = f" at {t:.2f} s" if isinstance(t, int | float) else ""
        detail = f" ({v['detail']})" if v.get("detail") else ""
        parts.append(f"{v.get('kind', '?')}{at}{detail}")
    return "; ".join(parts)


def unrecovered(summary: dict[str, Any], recoverable: Mapping[str, bool]) -> list[str]:
    """The kinds declared recoverable that ended in neither a success nor a recovered success
    in any of their episodes: the executive did not do what users expect of it there."""
    return [kind for kind, counts in summary["kinds"].items()
            if recoverable.get(kind) and counts["success"] + counts["recovered"] == 0]


def markdown_report(summary: dict[str, Any], results: Sequence[EpisodeResult],
                    title: str = "Fault campaign",
                    recoverable: Mapping[str, bool] | None = None) -> str:
    """A Markdown report: the table per fault kind, then the unsafe, crashed and aborted ones.

    Parameters
    ----------
    summary
        `summarise`'s dict.
    results
        The results it summarises.
    title
        The heading.
    recoverable
        Whether each kind can still end in a success (the catalogue's); given, the report
        lists the recoverable kinds that never did.

    Returns
    -------
    str
        The document.
    """
    lines = [f"# {title}", "", "| " + " | ".join(_HEADERS) + " |",
             "|" + "|".join(["---"] + ["---:"] * (len(_HEADERS) - 1)) + "|"]
    for kind, counts in summary["kinds"].items():
        lines.append("| " + " | ".join([f"`{_cell(kind)}`", *_row(counts)]) + " |")
    total = [f"**{cell}**" for cell in ["all", *_row(summary["total"])]]
    lines += ["| " + " | ".join(total) + " |", "", "## Unsafe and crashed episodes", ""]
    bad = [r for r in results if r.outcome in ("unsafe", "crash")]
    lines += [f"- `{_cell(r.kind)}` seed {r.seed}: **{r.outcome}**: {_cell(r.reason)}; "
              f"violations: {_cell(_violations_text(r.violations))}" for r in bad] or ["None."]
    if recoverable is not None:
        missed = unrecovered(summary, recoverable)
        lines += ["", "## Recoverable kinds without a success", ""]
        lines += [f"- `{_cell(k)}`" for k in missed] or ["None."]
    lines += ["", "## Safe aborts", ""]
    aborts = [r for r in results if r.outcome == "safe_abort"]
    lines += [f"- `{_cell(r.kind)}` seed {r.seed}: {_cell(r.reason)}" for r in aborts] or ["None."]
    return "\n".join(lines) + "\n"


def rich_table(summary: dict[str, Any]) -> Table:
    """`markdown_report`'s table for the terminal, unsafe and crash counts over 0 in red.

    Parameters
    ----------
    summary
        `summarise`'s dict.

    Returns
    -------
    rich.table.Table
        The table, with a final "all" row.
    """
    # Imported here so episode children, which import this module, do not pay for rich
    from rich.table import Table
    from rich.text import Text

    table = Table(title="Fault campaign")
    for i, header in enumerate(_HEADERS):
        table.add_column(header, justify="left" if i == 0 else "right")

    def cells(name: str, counts: dict[str, Any]) -> list[Text]:
        row = [Text(name)]
        for key, value in zip((*_COUNT_KEYS, "sim", "wall"), _row(counts), strict=True):
            red = key in ("unsafe", "crash") and counts[key] > 0
            row.append(Text(value, style="red" if red else ""))
        return row

    kinds = list(summary["kinds"].items())
    for i, (kind, counts) in enumerate(kinds):
        table.add_row(*cells(kind, counts), end_section=i == len(kinds) - 1)
    table.add_row(*cells("all", summary["total"]), style="bold")
    return table
