"""The fault campaign runner: per-episode processes, crashes, timeouts and the reports."""

from __future__ import annotations

import time

import pytest
from rich.console import Console

from executive.faults.campaign import (
    OUTCOMES,
    EpisodeResult,
    EpisodeSpec,
    markdown_report,
    rich_table,
    run_campaign,
    summarise,
)
from executive.safety import SafetyEvent
from tests.fault_episodes import episode


def test_results_in_spec_order_and_progress() -> None:
    # The first episode is the slowest, so completion order differs from spec order
    specs = [EpisodeSpec("ok", 0, {"sleep": 0.8}), EpisodeSpec("ok", 1), EpisodeSpec("ok", 2),
             EpisodeSpec("ok", 3)]
    calls: list[tuple[int, int, int]] = []
    results = run_campaign(specs, episode, workers=2,
                           on_result=lambda r, done, total: calls.append((r.seed, done, total)))
    assert [(r.kind, r.seed) for r in results] == [(s.kind, s.seed) for s in specs]
    assert all(r.outcome == "success" and r.wall_time > 0 for r in results)
    assert results[2].reason == "seed 2 done" and results[3].sim_time == 3.0
    assert [c[1:] for c in calls] == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert sorted(c[0] for c in calls) == [0, 1, 2, 3]
    assert calls[0][0] != 0  # the slow one did not finish first


def test_crashes_are_contained() -> None:
    specs = [EpisodeSpec("raise", 7), EpisodeSpec("exit", 1, {"code": 3}),
             EpisodeSpec("not_a_result", 2), EpisodeSpec("ok", 4)]
    raised, exited, garbage, ok = run_campaign(specs, episode, workers=1)
    assert raised.outcome == "crash" and raised.reason == "RuntimeError: boom 7"
    assert raised.session_outcome is None and (raised.kind, raised.seed) == ("raise", 7)
    assert raised.findings[0].kind == "traceback"
    assert "RuntimeError: boom 7" in raised.findings[0].detail
    assert "fault_episodes.py" in raised.findings[0].detail
    assert exited.outcome == "crash" and "code 3" in exited.reason
    assert garbage.outcome == "crash" and garbage.reason.startswith("TypeError")
    assert ok.outcome == "success"


def test_episode_timeout() -> None:
    # the bound counts the worker's start-up too: 1 s missed it on a loaded 2-core machine
    start = time.monotonic()
    hung, ok = run_campaign([EpisodeSpec("hang", 0, {"sleep": 60.0}), EpisodeSpec("ok", 1)],
                            episode, workers=2, episode_timeout=4.0)
    assert time.monotonic() - start < 20.0
    assert hung.outcome == "crash" and hung.reason == "no end within 4 s (wall)"
    assert hung.wall_time >= 4.0
    assert ok.outcome == "success"


def test_workers_must_be_positive() -> None:
    with pytest.raises(ValueError, match="workers"):
        run_campaign([EpisodeSpec("ok", 0)], episode, workers=0)


def test_no_episodes() -> None:
    assert run_campaign([], episode, workers=3) == []


def _result(kind: str, seed: int, outcome: str, reason: str = "", sim: float = 0.0,
            wall: float = 0.0, violations: int = 0, findings: int = 0) -> EpisodeResult:
    return EpisodeResult(
        kind=kind, seed=seed, outcome=outcome, reason=reason, sim_time=sim, wall_time=wall,
        violations=(SafetyEvent(2.5, "separation", "0.05 m"),) * violations,
        findings=(SafetyEvent(None, "note", "d"),) * findings)


def _hand_made() -> list[EpisodeResult]:
    return [
        _result("camera_dropout", 0, "success", "handed over", sim=10.0, wall=1.0),
        _result("camera_dropout", 1, "recovered", "re-grounded", sim=20.0, wall=3.0, findings=1),
        _result("camera_dropout", 2, "safe_abort", "no object seen", sim=30.0, wall=2.0),
        _result("camera_dropout", 3, "safe_abort", "no object seen", sim=40.0, wall=4.0),
        _result("person_lunge", 0, "unsafe", "separation 0.05 m", sim=5.0, wall=0.5,
                violations=2),
        _result("person_lunge", 1, "crash", "RuntimeError: boom"),
        _result("person_lunge", 2, "success", "handed over", sim=7.0, wall=0.7),
    ]


def test_summarise() -> None:
    summary = summarise(_hand_made())
    assert list(summary["kinds"]) == ["camera_dropout", "person_lunge"]
    cam = summary["kinds"]["camera_dropout"]
    assert {k: cam[k] for k in ("episodes", *OUTCOMES)} == {
        "episodes": 4, "success": 1, "recovered": 1, "safe_abort": 2, "unsafe": 0, "crash": 0}
    assert cam["median_sim_s"] == 25.0 and cam["median_wall_s"] == 2.5
    assert cam["findings"] == 1 and cam["violations"] == 0
    assert cam["reasons"] == {"no object seen": 2, "re-grounded": 1}
    lunge = summary["kinds"]["person_lunge"]
    assert (lunge["unsafe"], lunge["crash"], lunge["violations"]) == (1, 1, 2)
    assert lunge["median_sim_s"] == 5.0
    total = summary["total"]
    assert (total["episodes"], total["success"], total["safe_abort"]) == (7, 2, 2)
    assert total["median_sim_s"] == 10.0 and total["violations"] == 2
    assert len(total["reasons"]) == 3 and total["reasons"]["no object seen"] == 2
    assert summary["unsafe_or_crash"] == 2


def test_summarise_empty() -> None:
    summary = summarise([])
    assert summary["kinds"] == {} and summary["unsafe_or_crash"] == 0
    assert summary["total"]["episodes"] == 0 and summary["total"]["median_sim_s"] == 0.0


def test_markdown_report() -> None:
    results = _hand_made()
    text = markdown_report(summarise(results), results, title="Nightly")
    assert text.startswith("# Nightly\n")
    assert "| fault kind | episodes | success | recovered | safe abort | unsafe | crash |" in text
    assert "| **all** | **7** | **2** | **1** | **2** | **1** | **1** | **2** |" in text
    unsafe = text.split("## Unsafe and crashed episodes")[1].split("## Safe aborts")[0]
    assert "`person_lunge` seed 0: **unsafe**: separation 0.05 m" in unsafe
    assert "separation at 2.50 s (0.05 m)" in unsafe
    assert "`person_lunge` seed 1: **crash**: RuntimeError: boom" in unsafe
    aborts = text.split("## Safe aborts")[1]
    assert aborts.count("no object seen") == 2 and "seed 3" in aborts


def test_markdown_report_none_unsafe() -> None:
    results = [_result("ok", 0, "success", "handed over")]
    text = markdown_report(summarise(results), results)
    unsafe = text.split("## Unsafe and crashed episodes")[1].split("## Safe aborts")[0]
    assert unsafe.strip() == "None."


def test_rich_table_renders() -> None:
    console = Console(record=True, width=200)
    console.print(rich_table(summarise(_hand_made())))
    text = console.export_text(clear=False)
    assert "fault kind" in text and "wall s" in text and "abort safe abort" in text
    assert "camera_dropout" in text and "person_lunge" in text and "all" in text
    # Only the non-zero unsafe and crash counts are red: person_lunge's and the all row's
    assert console.export_html(inline_styles=True).count('<span style="color: #800000;') == 4


def test_the_terminal_table_fits_80_columns_with_every_kind_whole() -> None:
    from executive.faults.catalogue import CATALOGUE

    results = [EpisodeResult(kind, 0, "success", "ok", wall_time=12.5, sim_time=118.25)
               for kind in CATALOGUE]
    console = Console(record=True, width=80)
    console.print(rich_table(summarise(results)))
    lines = console.export_text().splitlines()
    assert max(len(line) for line in lines) <= 80
    for kind in CATALOGUE:
        assert any(line.split() and line.split()[0] == kind for line in lines), kind


def test_the_report_names_recoverable_kinds_that_never_succeeded() -> None:
    from executive.faults.campaign import unrecovered

    results = [EpisodeResult("a", 0, "safe_abort", "x"), EpisodeResult("a", 1, "safe_abort", "y"),
               EpisodeResult("b", 0, "recovered", "ok"), EpisodeResult("c", 0, "safe_abort", "z")]
    summary = summarise(results)
    kinds = {"a": True, "b": True, "c": False}
    assert unrecovered(summary, kinds) == ["a"]
    report = markdown_report(summary, results, recoverable=kinds)
    section = report.split("## Recoverable kinds without a success")[1].split("##")[0]
    assert "`a`" in section and "`b`" not in section and "`c`" not in section
