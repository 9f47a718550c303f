"""Fault campaigns: many episodes, each in its own process, and what came of them.

Each episode runs in a fresh child process (the "spawn" start method, through
`executive.runner`): a segfault, hang or stray ``os._exit`` in one is reported as that
episode's crash while the rest of the campaign goes on.
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from functools import partial
from typing import TYPE_CHECKING, Any

from executive import runner
from executive.faults.spec import FiredFault
from executive.runner.core import Backend, EpisodeRow
from executive.runner.results import ResultsFileError, ResultsLog, episode_record
from executive.safety import SafetyEvent

if TYPE_CHECKING:
    from rich.table import Table

OUTCOMES = ("success", "recovered", "safe_abort", "unsafe", "crash")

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
        The object's category to hand over; empty for the campaign's choice for the seed.
    instance
        Which instance of the category.
    objects_dir
        The external object set the category is from (an absolute folder); empty for the
        built-in library.
    """

    kind: str
    seed: int
    params: dict[str, Any] = field(default_factory=dict)
    object: str = ""  # the object handed over ("": the campaign's choice for the seed)
    instance: int = 0
    objects_dir: str = ""

    @property
    def object_label(self) -> str:
        """The object as tables name it: the category, then ``#instance`` past the first."""
        return self.object if self.instance == 0 else f"{self.object}#{self.instance}"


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
        Safety violations.
    findings
        Things noted that are not unsafe (a crash's traceback among them, with no time).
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
    violations: tuple[SafetyEvent, ...] = ()
    findings: tuple[SafetyEvent, ...] = ()
    faults_fired: tuple[FiredFault, ...] = ()
    sim_time: float = 0.0
    wall_time: float = 0.0
    digest: str = ""  # `SessionResult.digest` of the episode ("" when it crashed)

    def to_json(self) -> dict[str, Any]:
        """The result as a plain dict (each event ``{"t", "kind", "detail"}``)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["violations"] = [e.to_json() for e in self.violations]
        out["findings"] = [e.to_json() for e in self.findings]
        out["faults_fired"] = [f.to_json() for f in self.faults_fired]
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EpisodeResult:
        """Rebuild a result from `to_json`'s dict (unknown keys are ignored)."""
        names = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in names}
        for key in ("violations", "findings"):
            values[key] = tuple(SafetyEvent.from_json(e) for e in values.get(key) or ())
        values["faults_fired"] = tuple(FiredFault.from_json(f)
                                       for f in values.get("faults_fired") or ())
        return cls(**values)


def _crash(spec: EpisodeSpec, reason: str, wall_time: float = 0.0,
           findings: tuple[SafetyEvent, ...] = ()) -> EpisodeResult:
    return EpisodeResult(kind=spec.kind, seed=spec.seed, outcome="crash", reason=reason,
                         findings=findings, wall_time=wall_time)


def episode_key(spec: EpisodeSpec) -> str:
    """The episode's identity in a results file: kind, seed, object and parameters (and the
    instance and object set where they are not the library's first)."""
    params = json.dumps(spec.params, sort_keys=True, separators=(",", ":"), default=str)
    key = f"{spec.kind}/seed={spec.seed}/object={spec.object}"
    if spec.instance:
        key += f"/instance={spec.instance}"
    if spec.objects_dir:
        key += f"/set={spec.objects_dir}"
    return f"{key}/params={params}"


def spec_json(spec: EpisodeSpec) -> dict[str, Any]:
    """The spec as a plain dict (`spec_from_json` reads it back)."""
    data: dict[str, Any] = {"kind": spec.kind, "seed": spec.seed, "params": spec.params,
                            "object": spec.object}
    if spec.instance:
        data["instance"] = spec.instance
    if spec.objects_dir:
        data["objects_dir"] = spec.objects_dir
    return data


def spec_from_json(data: dict[str, Any]) -> EpisodeSpec:
    """Rebuild a spec from `spec_json`'s dict."""
    return EpisodeSpec(str(data["kind"]), int(data["seed"]), dict(data.get("params") or {}),
                       str(data.get("object", "")), int(data.get("instance", 0)),
                       str(data.get("objects_dir", "")))


def checked_episode(run: Callable[[EpisodeSpec], EpisodeResult],
                    spec: EpisodeSpec) -> EpisodeResult:
    """``run(spec)``, refused unless it is an `EpisodeResult` with a known outcome (in the
    worker, so a bad result is that episode's crash with its traceback)."""
    result = run(spec)
    if not isinstance(result, EpisodeResult):
        raise TypeError(f"episode returned {type(result).__name__}, not EpisodeResult")
    if result.outcome not in OUTCOMES:
        raise ValueError(f"episode returned unknown outcome {result.outcome!r}")
    return result


def row_result(row: EpisodeRow[EpisodeSpec]) -> EpisodeResult:
    """The episode's result from the runner's row: a failed row is a crash.

    A result whose `wall_time` is 0 gets the wall time the runner measured.
    """
    if row.failure is None:
        result: EpisodeResult = row.value
        if not result.wall_time:
            result.wall_time = row.wall_s
        return result
    tb = row.failure.traceback
    return _crash(row.spec, row.failure.reason, row.wall_s,
                  (SafetyEvent(None, "traceback", tb),) if tb else ())


def campaign_rows(episodes: Sequence[EpisodeSpec], run: Callable[[EpisodeSpec], EpisodeResult],
                  backend: Backend, skip: Collection[int] = ()
                  ) -> Iterator[tuple[EpisodeRow[EpisodeSpec], EpisodeResult]]:
    """Run the episodes on ``backend``; yield each one's runner row and result as it ends.

    Parameters
    ----------
    episodes
        The episodes to run.
    run
        Runs one episode; a module-level (picklable) function, called in the worker.
    backend
        Where they run (`executive.runner.LocalBackend`, `executive.runner.ray_backend`).
    skip
        Indices of ``episodes`` not to run (already in a resumed results file).

    Yields
    ------
    (EpisodeRow, EpisodeResult)
        In the order the episodes end. An episode that raised, died without a result or ran
        out of time is a "crash". Closing the generator stops the episodes in flight.
    """
    for row in runner.run_episodes(episodes, partial(checked_episode, run), backend, skip):
        yield row, row_result(row)


def results_record(row: EpisodeRow[EpisodeSpec], result: EpisodeResult) -> dict[str, Any]:
    """The episode's line in a results file."""
    return episode_record(row, episode_key(row.spec), spec_json(row.spec), result.to_json())


def results_from_log(log: ResultsLog, order: Sequence[EpisodeSpec] = ()) -> list[EpisodeResult]:
    """The results a results file holds, in campaign order (``order``'s first).

    Raises
    ------
    ResultsFileError
        When an episode line holds no result.
    """
    results = []
    for record in log.ordered(episode_key(s) for s in order):
        if not isinstance(record.get("result"), dict):
            raise ResultsFileError(f"{log.path}: episode {record['key']} has no result")
        results.append(EpisodeResult.from_json(record["result"]))
    return results


def run_campaign(
    episodes: Sequence[EpisodeSpec],
    run: Callable[[EpisodeSpec], EpisodeResult],
    workers: int,
    episode_timeout: float = 600.0,
    on_result: Callable[[EpisodeResult, int, int], None] | None = None,
    backend: Backend | None = None,
) -> list[EpisodeResult]:
    """Run each episode in its own worker process, at most `workers` at once.

    Parameters
    ----------
    episodes
        The episodes to run.
    run
        Runs one episode; a module-level (picklable) function, called in the worker.
    workers
        Most child processes at once (>= 1; one still runs in a child).
    episode_timeout
        Wall-clock limit per episode, s; a child over it is stopped and reported as a crash.
    on_result
        Called in the parent as each episode ends, with the result, the number done so far
        and the total.
    backend
        Where to run them; None: `executive.runner.LocalBackend` with ``workers`` and
        ``episode_timeout``.

    Returns
    -------
    list[EpisodeResult]
        One result per episode, in the order of `episodes`. An episode that raised, died
        without a result or ran out of time has outcome "crash". A result whose `wall_time`
        is 0 gets the wall time the runner measured.

    Raises
    ------
    ValueError
        If `workers` < 1.
    """
    if backend is None:
        backend = runner.LocalBackend(workers, episode_timeout)
    total = len(episodes)
    results: list[EpisodeResult | None] = [None] * total
    for done, (row, result) in enumerate(campaign_rows(episodes, run, backend), 1):
        results[row.index] = result
        if on_result is not None:
            on_result(result, done, total)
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
# the terminal's table fits 80 columns with the longest kind's name: short headers, explained
# in its caption
_SHORT_HEADERS = ("fault kind", "n", "ok", "recov", "abort", "unsafe", "crash", "viol",
                  "sim s", "wall s")


def _row(counts: dict[str, Any]) -> list[str]:
    return ([str(counts[k]) for k in _COUNT_KEYS]
            + [f"{counts['median_sim_s']:.2f}", f"{counts['median_wall_s']:.2f}"])


def _cell(text: str) -> str:
    # A pipe or line break in a kind name or reason would break the table or the list item
    return text.replace("|", "\\|").replace("\n", " ")


def _violations_text(violations: Sequence[SafetyEvent]) -> str:
    if not violations:
        return "none"
    parts = []
    for v in violations:
        at = "" if v.t is None else f" at {v.t:.2f} s"
        detail = f" ({v.detail})" if v.detail else ""
        parts.append(f"{v.kind}{at}{detail}")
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
    from rich import box
    from rich.table import Table
    from rich.text import Text

    table = Table(title="Fault campaign", box=box.SIMPLE_HEAD, pad_edge=False,
                  caption="n episodes, ok success, recov recovered, abort safe abort, viol "
                          "violations; medians of simulated and wall time")
    longest = max((len(k) for k in summary["kinds"]), default=4)
    for i, header in enumerate(_SHORT_HEADERS):
        if i == 0:
            table.add_column(header, justify="left", no_wrap=True, min_width=longest)
        else:
            table.add_column(header, justify="right", no_wrap=True)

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
