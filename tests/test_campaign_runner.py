"""The campaign runner: the local back end's rows, failures and timeouts, results files that
survive an interruption, resuming, and the progress lines."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rich.console import Console

from executive.runner import LocalBackend, run_episodes
from executive.runner.core import EpisodeRow, Failure, execute, peak_rss_mib, short
from executive.runner.progress import CampaignProgress, eta_text, rate_text
from executive.runner.results import (
    ResultsFileError,
    ResultsWriter,
    episode_record,
    read_results,
)
from tests.runner_episodes import FakeSpec, fake_episode

ROOT = str(Path(__file__).resolve().parent.parent)


def _by_index(rows: list[EpisodeRow[FakeSpec]]) -> list[EpisodeRow[FakeSpec]]:
    return sorted(rows, key=lambda r: r.index)


def test_local_rows_carry_spec_seed_value_and_measures() -> None:
    specs = [FakeSpec("a", 3, sleep=0.6), FakeSpec("b", 4), FakeSpec("c", 5)]
    rows = list(run_episodes(specs, fake_episode, LocalBackend(workers=2)))
    assert rows[0].index != 0  # the slow first one ended after another
    ordered = _by_index(rows)
    assert [r.spec for r in ordered] == specs and [r.seed for r in ordered] == [3, 4, 5]
    assert ordered[1].value == {"name": "b", "seed": 4, "square": 16, "outcome": "even"}
    for row in ordered:
        assert row.ok and row.failure is None and row.backend == "local" and row.attempts == 1
        assert row.wall_s > 0 and row.peak_rss_mib is not None and row.peak_rss_mib > 1.0
        assert row.host.split(":")[1].isdigit()
    assert ordered[0].wall_s >= 0.6
    assert len({r.host for r in ordered}) == 3  # a fresh process per episode


def test_local_failures_are_rows() -> None:
    specs = [FakeSpec("r", 7, "raise"), FakeSpec("x", 1, "exit"), FakeSpec("h", 2, "hang", 30.0),
             FakeSpec("ok", 4)]
    start = time.monotonic()
    raised, exited, hung, ok = _by_index(list(run_episodes(
        specs, fake_episode, LocalBackend(workers=2, episode_timeout=1.5))))
    assert time.monotonic() - start < 15.0
    assert raised.failure == Failure("RuntimeError", "boom 7", True, raised.failure.traceback)
    assert raised.failure.reason == "RuntimeError: boom 7" and raised.value is None
    assert "runner_episodes.py" in raised.failure.traceback
    assert raised.peak_rss_mib is not None  # the child said before it reported
    assert exited.failure is not None and exited.failure.type == "WorkerDied"
    assert exited.failure.reason == "process exited with code 3 without a result"
    assert exited.peak_rss_mib is None
    assert hung.failure is not None and hung.failure.type == "EpisodeTimeout"
    assert hung.failure.reason == "no end within 1.5 s (wall)" and hung.wall_s >= 1.5
    assert ok.ok and ok.value["square"] == 16


def test_skip_and_nothing_to_run() -> None:
    specs = [FakeSpec("a", 0), FakeSpec("b", 1), FakeSpec("c", 2)]
    rows = list(run_episodes(specs, fake_episode, LocalBackend(), skip={0, 2}))
    assert [(r.index, r.spec.name) for r in rows] == [(1, "b")]
    assert list(run_episodes(specs, fake_episode, skip={0, 1, 2})) == []
    assert list(run_episodes([], fake_episode)) == []


def test_closing_early_stops_the_children_in_flight() -> None:
    specs = [FakeSpec("quick", 0)] + [FakeSpec("slow", i, sleep=30.0) for i in (1, 2)]
    start = time.monotonic()
    rows = run_episodes(specs, fake_episode, LocalBackend(workers=3))
    first = next(rows)
    rows.close()
    assert first.spec.name == "quick" and time.monotonic() - start < 20.0


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return not any(line.startswith("State:") and "Z" in line.split()[1] for line in f)
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG)")
def test_an_episode_dies_with_its_driver(tmp_path: Path) -> None:
    """A driver killed outright (SIGKILL) takes its running episode with it."""
    marker = tmp_path / "pid"
    code = ("import sys; sys.path.insert(0, sys.argv[1]); "
            "from executive.runner import LocalBackend, run_episodes; "
            "from tests.runner_episodes import FakeSpec, fake_episode; "
            "list(run_episodes([FakeSpec('h', 0, 'hang', 60.0, sys.argv[2])], fake_episode, "
            "LocalBackend()))")
    driver = subprocess.Popen([sys.executable, "-c", code, ROOT, str(marker)])
    try:
        deadline = time.monotonic() + 60.0
        while not marker.exists() or not marker.read_text():
            assert time.monotonic() < deadline and driver.poll() is None
            time.sleep(0.1)
        episode = int(marker.read_text())
        assert _alive(episode)
    finally:
        driver.kill()
        driver.wait()
    deadline = time.monotonic() + 10.0
    while _alive(episode) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(episode)


def test_local_backend_refuses_bad_options() -> None:
    with pytest.raises(ValueError, match="workers"):
        LocalBackend(workers=0)
    with pytest.raises(ValueError, match="episode_timeout"):
        LocalBackend(episode_timeout=0.0)


def test_execute_in_process() -> None:
    report = execute(fake_episode, FakeSpec("a", 2))
    assert report.value["square"] == 4 and report.failure is None and report.wall_s >= 0
    report = execute(fake_episode, FakeSpec("a", 2, "raise"))
    assert report.value is None and report.failure is not None and report.failure.raised
    assert peak_rss_mib() is not None and peak_rss_mib(2**22 + 7) is None
    assert short("a\n b  c") == "a b c" and len(short("x" * 900)) == 500


# --- results files --------------------------------------------------------------------------

def _row(index: int, spec: FakeSpec) -> EpisodeRow[FakeSpec]:
    return EpisodeRow(index, spec, spec.seed, fake_episode(spec), None, 0.5, 12.0)


def _key(spec: FakeSpec) -> str:
    return f"{spec.name}/{spec.seed}"


def test_results_file_round_trip_and_torn_tail(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    specs = [FakeSpec("a", i) for i in range(3)]
    with ResultsWriter(path, "fake", {"n": 3}) as writer:
        for i, spec in enumerate(specs):
            row = _row(i, spec)
            writer.write(episode_record(row, _key(spec), {"name": spec.name}, row.value))
    log = read_results(path, "fake")
    assert log.campaign == "fake" and log.config == {"n": 3} and not log.torn
    assert [r["key"] for r in log.records] == ["a/0", "a/1", "a/2"]
    assert log.records[1]["result"]["square"] == 1 and log.records[1]["peak_rss_mib"] == 12.0
    assert log.elapsed_s() >= 0.0 and len(log.headers) == 1
    # the machine died in the middle of a line: the line is ignored, then cut when resumed
    with path.open("a") as f:
        f.write('{"type": "episode", "key": "a/3", "res')
    log = read_results(path)
    assert log.torn and len(log.records) == 3
    with ResultsWriter(path, "fake", {"n": 3}, resume=True) as writer:
        row = _row(3, FakeSpec("a", 3))
        writer.write(episode_record(row, "a/3", {}, row.value))
    log = read_results(path)
    assert not log.torn and [r["key"] for r in log.records][-1] == "a/3"
    assert len(log.headers) == 2 and log.headers[1]["resumed"] is True
    assert all(json.loads(line) for line in path.read_text().splitlines())


def test_results_file_refusals(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    with ResultsWriter(path, "fake", {}):
        pass
    with pytest.raises(ResultsFileError, match="a 'fake' campaign, not 'faults'"):
        read_results(path, "faults")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"type": "episode", "key": "k"}\n')
    with pytest.raises(ResultsFileError, match="no campaign header"):
        read_results(bad)
    bad.write_text(path.read_text() + "not json\n" + path.read_text())
    with pytest.raises(ResultsFileError, match=r"bad.jsonl:2: not a JSON line"):
        read_results(bad)
    with pytest.raises(ResultsFileError, match="cannot read"):
        read_results(tmp_path / "missing.jsonl")


def test_ordered_puts_the_campaigns_order_first(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    with ResultsWriter(path, "fake", {}) as writer:
        for index, name in ((2, "c"), (0, "a"), (1, "b"), (0, "a")):  # "a" twice: last wins
            row = EpisodeRow(index, FakeSpec(name, 0), 0, {"v": name + str(index)}, None, 0.1,
                             None)
            writer.write(episode_record(row, name, {}, row.value))
    log = read_results(path)
    assert [r["key"] for r in log.records] == ["c", "a", "b"]
    assert [r["key"] for r in log.ordered()] == ["a", "b", "c"]
    assert [r["key"] for r in log.ordered(["b", "c"])] == ["b", "c", "a"]


# --- progress -------------------------------------------------------------------------------

def test_plain_progress_lines_when_not_a_terminal() -> None:
    buffer = io.StringIO()
    console = Console(file=buffer, force_terminal=False, width=200)
    with CampaignProgress(console, "4 episodes, 2 workers", total=4, done=1) as progress:
        progress.result("[green]success[/green] a seed 0")
        progress.note("[yellow]careful[/yellow]")
    lines = buffer.getvalue().splitlines()
    assert lines[0] == "4 episodes, 2 workers (1 done before)"
    assert lines[1].startswith("[2/4] success a seed 0 (") and "eta 0:00:" in lines[1]
    assert lines[2] == "careful"


def test_progress_bar_on_a_terminal() -> None:
    buffer = io.StringIO()
    console = Console(file=buffer, force_terminal=True, width=200)
    with CampaignProgress(console, "2 episodes", total=2) as progress:
        progress.result("[green]success[/green] a seed 0")
        progress.result("success a seed 1")
    text = buffer.getvalue()
    assert "success" in text and "2/2" in text


def test_rate_and_eta_text() -> None:
    assert rate_text(None) == "-/min" and rate_text(2.0) == "2.0/s"
    assert rate_text(0.05) == "3.0/min"
    assert eta_text(None) == "-:--:--" and eta_text(3725.2) == "1:02:05"
