"""Campaigns that survive: a fault campaign interrupted halfway and resumed reports as one that
ran through; `faults report` and `bench report` rebuild the tables from the results file; the
back end options; and (integration) the same fault episodes through Ray and the local pool."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from executive.cli import app
from executive.faults.campaign import (
    EpisodeSpec,
    campaign_rows,
    episode_key,
    markdown_report,
    results_from_log,
    results_record,
    summarise,
)
from executive.runner import LocalBackend
from executive.runner.options import skipped
from executive.runner.progress import CampaignProgress
from executive.runner.results import ResultsWriter, read_results
from tests.fault_episodes import cli_episode, episode

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _invoke(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, list(args), env={"COLUMNS": "300"})
    return result.exit_code, _ANSI.sub("", result.output)


def _specs() -> list[EpisodeSpec]:
    return ([EpisodeSpec("ok", seed, {"sleep": 0.05 * (seed % 3)}) for seed in range(6)]
            + [EpisodeSpec("raise", 0), EpisodeSpec("ok", 9, {"violate": True})])


def _run(path: Path, specs: list[EpisodeSpec], stop_after: int | None = None,
         resume: bool = False) -> int:
    """Run the campaign into ``path``; stop consuming after ``stop_after`` rows."""
    log = read_results(path, "faults") if resume else None
    n = 0
    with ResultsWriter(path, "faults", {}, resume=resume) as writer:
        rows = campaign_rows(specs, episode, LocalBackend(workers=2),
                             skipped(specs, episode_key, log))
        for row, result in rows:
            writer.write(results_record(row, result))
            n += 1
            if n == stop_after:
                rows.close()  # as an interrupted campaign: the episodes in flight are lost
                break
    return n


def _report(path: Path, specs: list[EpisodeSpec]) -> str:
    results = results_from_log(read_results(path, "faults"), specs)
    for r in results:  # wall times are the one thing two runs cannot share
        r.wall_time = 0.0
    return markdown_report(summarise(results), results)


def test_an_interrupted_campaign_resumed_reports_as_one_that_ran_through(tmp_path: Path) -> None:
    specs = _specs()
    assert _run(tmp_path / "full.jsonl", specs) == len(specs)
    assert _run(tmp_path / "part.jsonl", specs, stop_after=3) == 3
    assert len(read_results(tmp_path / "part.jsonl").records) == 3
    assert _run(tmp_path / "part.jsonl", specs, resume=True) == len(specs) - 3
    part = read_results(tmp_path / "part.jsonl", "faults")
    assert len(part.records) == len(specs) and len(part.headers) == 2
    assert _report(tmp_path / "part.jsonl", specs) == _report(tmp_path / "full.jsonl", specs)
    full = results_from_log(read_results(tmp_path / "full.jsonl"), specs)
    resumed = results_from_log(part, specs)
    assert [(r.kind, r.seed, r.outcome, r.reason) for r in resumed] == \
        [(r.kind, r.seed, r.outcome, r.reason) for r in full]
    assert resumed[6].outcome == "crash" and resumed[6].reason == "RuntimeError: boom 0"


# --- the command, on stand-in episodes ---------------------------------------------------------

@pytest.fixture
def stand_in(monkeypatch: pytest.MonkeyPatch) -> None:
    """`handover faults` runs `cli_episode` (in its children too: pickled by name)."""
    import executive.faults.episode

    monkeypatch.setattr(executive.faults.episode, "run_episode", cli_episode)


CAMPAIGN = ("faults", "--kinds", "estop,detector_miss,vlm_rate_limit", "--seeds", "3",
            "--workers", "2")


def test_faults_interrupted_then_resumed_reports_as_one_run(stand_in: None, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    full, part = tmp_path / "full.jsonl", tmp_path / "part.jsonl"
    code, output = _invoke(*CAMPAIGN, "--results", str(full), "--report",
                           str(tmp_path / "full.md"), "--json", str(tmp_path / "full.json"))
    assert code == 0, output
    assert "[9/9] " in output and "results in " in output  # plain lines: not a terminal
    calls = {"n": 0}
    original = CampaignProgress.result

    def interrupt_at_4(self: CampaignProgress, *args: Any, **kwargs: Any) -> None:
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        original(self, *args, **kwargs)

    monkeypatch.setattr(CampaignProgress, "result", interrupt_at_4)
    code, output = _invoke(*CAMPAIGN, "--results", str(part))
    assert code == 130, output
    assert f"--resume {part} continues the campaign" in output
    assert len(read_results(part).records) == 4  # written before it was shown
    monkeypatch.setattr(CampaignProgress, "result", original)
    # kinds and seeds not given again: the resumed campaign's
    code, output = _invoke("faults", "--workers", "2", "--resume", str(part), "--report",
                           str(tmp_path / "part.md"), "--json", str(tmp_path / "part.json"))
    assert code == 0, output
    assert "(4 done before)" in output and "[5/9] " in output
    assert (tmp_path / "part.md").read_text() == (tmp_path / "full.md").read_text()
    code, output = _invoke("faults", "report", str(part), "--report", str(tmp_path / "re.md"),
                           "--json", str(tmp_path / "re.json"))
    assert code == 0, output
    assert (tmp_path / "re.md").read_text() == (tmp_path / "full.md").read_text()
    assert json.loads((tmp_path / "re.json").read_text()) == \
        json.loads((tmp_path / "full.json").read_text())
    assert "estop" in output and "detector_miss" in output  # the table


def test_results_default_next_to_json(stand_in: None, tmp_path: Path) -> None:
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "2", "--workers", "1",
                           "--json", str(tmp_path / "c.json"))
    assert code == 0, output
    log = read_results(tmp_path / "c.results.jsonl", "faults")
    assert [r["key"] for r in log.ordered()] == [
        "estop/seed=0/object=/params={}", "estop/seed=1/object=/params={}"]
    record = log.records[0]
    assert record["backend"] == "local" and record["attempts"] == 1 and record["ok"]
    assert record["peak_rss_mib"] > 0 and record["result"]["digest"].startswith("estop-")


def test_faults_records_the_tree_switches_and_refuses_to_resume_under_others(
        stand_in: None, tmp_path: Path) -> None:
    """A campaign's header records the tree's switches; one from before they were recorded
    ran with the zero-shot switches off, and resuming it under today's defaults would mix two
    trees in one table."""
    from executive.config import TreeConfig, tree_switches

    path = tmp_path / "c.jsonl"
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "1", "--workers", "1",
                           "--results", str(path))
    assert code == 0, output
    lines = path.read_text().splitlines()
    header = json.loads(lines[0])
    assert header["config"]["tree_switches"] == tree_switches(TreeConfig())
    code, output = _invoke("faults", "--seeds", "2", "--workers", "1", "--resume", str(path))
    assert code == 0, output  # the same switches: it goes on
    del header["config"]["tree_switches"]  # as a file written before they were recorded
    old = tmp_path / "old.jsonl"
    old.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    code, output = _invoke("faults", "--seeds", "2", "--workers", "1", "--resume", str(old))
    assert code == 2, output
    assert "other tree switches" in output and "lean_grasps off" in output
    assert "Traceback" not in output


EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "objects"


def test_faults_takes_categories_and_object_sets_as_run_and_bench_do(stand_in: None,
                                                                     tmp_path: Path) -> None:
    """`--categories` names categories, `--objects` is a folder (as in `run` and `bench`);
    `--instances` takes each category's next instance after the categories."""
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "5", "--workers", "1",
                           "--categories", "mug,knife", "--instances", "2",
                           "--json", str(tmp_path / "c.json"))
    assert code == 0, output
    log = read_results(tmp_path / "c.results.jsonl", "faults")
    assert [r["key"] for r in log.ordered()] == [
        "estop/seed=0/object=mug/params={}", "estop/seed=1/object=knife/params={}",
        "estop/seed=2/object=mug/instance=1/params={}",
        "estop/seed=3/object=knife/instance=1/params={}", "estop/seed=4/object=mug/params={}"]
    config = log.headers[-1]["config"]
    assert config["categories"] == ["mug", "knife"] and config["instances"] == 2
    assert config["objects_dir"] is None
    # an object set: every category of the set by default, its folder in each episode
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "3", "--workers", "1",
                           "--objects", str(EXAMPLES), "--json", str(tmp_path / "x.json"))
    assert code == 0, output
    log = read_results(tmp_path / "x.results.jsonl", "faults")
    folder = str(EXAMPLES.resolve())
    specs = [r["spec"] for r in log.ordered()]
    assert [s["object"] for s in specs] == ["spatula", "hammer", "mug"]
    assert all(s["objects_dir"] == folder for s in specs)
    assert log.headers[-1]["config"]["objects_dir"] == folder
    # resumed with nothing given again: the same set and categories
    code, output = _invoke("faults", "--workers", "1", "--resume",
                           str(tmp_path / "x.results.jsonl"))
    assert code == 0 and "every episode is in" in output, output


@pytest.mark.parametrize(("args", "message"), [
    (("--objects", "mug,knife"), "is not an object set folder (library categories are "
                                 "--categories)"),
    (("--categories", "mug,nope"), "unknown object 'nope'"),
    (("--instances", "2"), "needs --categories (or --objects)"),
    (("--objects", str(EXAMPLES), "--categories", "kettle"), "kettle"),
])
def test_faults_object_choice_refusals(args: tuple[str, ...], message: str) -> None:
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "1", *args)
    assert code == 2 and message in " ".join(output.split()), output
    assert "Traceback" not in output


def test_an_episode_spec_keeps_its_instance_and_object_set() -> None:
    from executive.faults.campaign import spec_from_json, spec_json
    from executive.faults.episode import episode_config

    spec = EpisodeSpec("none", 4, object="hammer", instance=0, objects_dir=str(EXAMPLES))
    assert spec_from_json(json.loads(json.dumps(spec_json(spec)))) == spec
    assert spec_json(EpisodeSpec("none", 4, object="mug")) == {
        "kind": "none", "seed": 4, "params": {}, "object": "mug"}  # as older files have it
    config, faults = episode_config(spec)
    assert config.sim.objects_dir == EXAMPLES and config.object == "hammer" and not faults
    config, _ = episode_config(EpisodeSpec("estop", 2, object="mug", instance=1))
    assert config.instance == 1 and config.sim.objects_dir is None
    assert EpisodeSpec("estop", 2, object="mug", instance=1).object_label == "mug#1"


@pytest.mark.parametrize(("args", "message"), [
    (("--backend", "nope"), "unknown back end 'nope'"),
    (("--ray-address", "auto"), "--ray-address needs --backend ray"),
    (("--resume", "/no/such/file.jsonl"), "/no/such/file.jsonl is not a file"),
])
def test_faults_backend_and_results_refusals(args: tuple[str, ...], message: str) -> None:
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "1", *args)
    assert code == 2 and message in output, output
    assert "Traceback" not in output


def test_ray_missing_is_one_line_and_exit_2(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail
    for command in (("faults", "--kinds", "estop", "--seeds", "1"),
                    ("bench", "ablation", "--trials", "1", "--instances", "1", "--physical",
                     "0", "--categories", "mug")):
        code, output = _invoke(*command, "--backend", "ray")
        assert code == 2, output
        assert "--backend ray needs Ray, which is not installed: pip install -e '.[cluster]'" \
            in output, output
        assert "Traceback" not in output


def test_results_that_exist_or_belong_to_another_campaign_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    with ResultsWriter(path, "ablation", {}):
        pass
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "1", "--results", str(path))
    assert code == 2 and "holds results already" in output, output
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "1", "--resume", str(path))
    assert code == 2 and "not 'faults'" in output, output
    code, output = _invoke("faults", "report", str(path))
    assert code == 2 and "not 'faults'" in output, output
    code, output = _invoke("faults", "--kinds", "estop", "--seeds", "1", "--resume", str(path),
                           "--results", str(tmp_path / "other.jsonl"))
    assert code == 2 and "--results names another" in output, output


def test_bench_report_rebuilds_the_tables(tmp_path: Path) -> None:
    """A results file of two trials and a session, written as the ablation writes it."""
    from executive.bench.ablation import (
        METHODS,
        AblationOptions,
        BenchJob,
        PhysicalResult,
        TrialResult,
        TrialSpec,
        config_json,
        job_key,
        job_record,
        job_result,
        summarise,
    )
    from executive.runner.core import EpisodeRow, Failure

    options = AblationOptions(trials=1, instances=1, categories=("mug", "knife"), physical=1)
    rows = []
    for i, cat in enumerate(("mug", "knife")):
        spec = TrialSpec(cat, 0, 0, 100 + i, options)
        trial = TrialResult(cat, 0, 0, 100 + i, success=dict.fromkeys(METHODS, i == 0),
                            success_surface=dict.fromkeys(METHODS, False),
                            p=dict.fromkeys(METHODS, 0.9), n_candidates=5, backend="sampler",
                            grounder="oracle", wall_s=2.0)
        rows.append(EpisodeRow(i, BenchJob("trial", spec), spec.seed, trial, None, 2.0, 300.0))
    spec = TrialSpec("mug", 0, 0, 100, options)
    lost = EpisodeRow(2, BenchJob("physical", spec), 100, None,
                      Failure("WorkerCrashedError", "the worker died"), 5.0, None, 3, "", "ray")
    rows.append(lost)
    path = tmp_path / "b.jsonl"
    with ResultsWriter(path, "ablation", config_json(options)) as writer:
        for row in rows:
            writer.write(job_record(row, job_result(row)))
    assert job_key(lost.spec) == "physical/mug/0/0/seed=100"
    assert job_result(lost) == PhysicalResult("mug", 0, 0, 100, False, "crash",
                                              "the worker died", False, 0.0, 5.0)
    code, output = _invoke("bench", "report", str(path), "--json", str(tmp_path / "b.json"))
    assert code == 0, output
    assert "handover-grasp success, 2 trials" in output and "knife" in output
    report = json.loads((tmp_path / "b.json").read_text())
    from executive.bench.cli import with_intervals

    expected = with_intervals(summarise(options, [job_result(r) for r in rows[:2]],
                                        [job_result(lost)]))
    expected = json.loads(json.dumps(expected))
    report.pop("wall_s"), expected.pop("wall_s")
    assert report == expected
    assert report["physical"]["outcomes"] == {"crash": 1}


def test_bench_resume_refuses_other_options(tmp_path: Path) -> None:
    from executive.bench.ablation import AblationOptions, config_json

    path = tmp_path / "b.jsonl"
    with ResultsWriter(path, "ablation", config_json(AblationOptions(grounder="geometric"))):
        pass
    code, output = _invoke("bench", "ablation", "--trials", "1", "--instances", "1",
                           "--physical", "0", "--categories", "mug", "--resume", str(path))
    assert code == 2 and "run with grounder 'geometric', not 'oracle'" in output, output


# --- integration: real fault episodes ----------------------------------------------------------

def _episodes(path: Path) -> list[tuple[str, int, str, str]]:
    data = json.loads(path.read_text())
    return sorted((e["kind"], e["seed"], e["outcome"], e["digest"]) for e in data["episodes"])


@pytest.mark.integration
def test_ray_and_local_fault_campaigns_agree_and_a_real_one_resumes(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch
                                                                    ) -> None:
    pytest.importorskip("ray")
    base = ("faults", "--kinds", "estop,no_person", "--seeds", "2", "--workers", "2")
    code, output = _invoke(*base, "--backend", "local", "--json", str(tmp_path / "local.json"))
    assert code == 0, output
    code, output = _invoke(*base, "--backend", "ray", "--json", str(tmp_path / "ray.json"))
    assert code == 0, output
    local = _episodes(tmp_path / "local.json")
    assert len(local) == 4 and all(digest for *_, digest in local)
    assert _episodes(tmp_path / "ray.json") == local
    ray_log = read_results(tmp_path / "ray.results.jsonl", "faults")
    assert {r["backend"] for r in ray_log.records} == {"ray"}
    # a real campaign interrupted after its first episode, then resumed
    original = CampaignProgress.result

    def interrupt(self: CampaignProgress, *args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(CampaignProgress, "result", interrupt)
    part = tmp_path / "part.jsonl"
    short = ("faults", "--kinds", "estop,no_person", "--seeds", "1", "--workers", "1")
    code, output = _invoke(*short, "--results", str(part))
    assert code == 130 and len(read_results(part).records) == 1, output
    monkeypatch.setattr(CampaignProgress, "result", original)
    sessions = tmp_path / "sessions"
    code, output = _invoke(*short, "--resume", str(part), "--json", str(tmp_path / "p.json"),
                           "--shared-dir", str(sessions))
    assert code == 0, output
    assert _episodes(tmp_path / "p.json") == [e for e in local if e[1] == 0]
    # the resumed episode kept its session folder; the one from before had none
    (folder,) = sessions.iterdir()
    assert {"session.json", "transitions.jsonl", "recording.rrd", "episode.json"} <= \
        {p.name for p in folder.iterdir()}
    episode = json.loads((folder / "episode.json").read_text())
    assert folder.name == f"{episode['kind']}-seed0"
    assert json.loads((folder / "session.json").read_text())["digest"] == episode["digest"]


def test_episode_folders_are_named_after_the_spec(tmp_path: Path) -> None:
    from executive.faults.episode import episode_folder

    assert episode_folder(tmp_path, EpisodeSpec("estop", 3)) == tmp_path / "estop-seed3"
    assert episode_folder(tmp_path, EpisodeSpec("estop", 3, object="mug")).name == \
        "estop-seed3-mug"
    a = episode_folder(tmp_path, EpisodeSpec("estop", 3, {"after": 1.0}))
    b = episode_folder(tmp_path, EpisodeSpec("estop", 3, {"after": 2.0}))
    assert a != b and a.name.startswith("estop-seed3-")


class _InProcess:
    """A back end that runs each episode here, in order: the ablation's bookkeeping without
    processes (so its episode functions can be stand-ins)."""

    name = "here"

    def run(self, specs: Any, fn: Any) -> Any:
        from executive.runner.core import execute, make_row

        for index, spec in specs:
            report = execute(fn, spec)
            yield make_row(index, spec, report, None, report.wall_s, 1, self.name)


def test_an_interrupted_ablation_resumed_summarises_as_one_run(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    from executive.bench import ablation
    from executive.bench.ablation import (
        METHODS,
        AblationOptions,
        PhysicalResult,
        TrialResult,
        config_json,
        run_ablation,
    )

    def trial(spec: Any) -> TrialResult:
        if spec.category == "knife" and spec.trial == 1:
            raise RuntimeError("no knife today")  # a failed row: counts against every method
        ok = spec.seed % 3 != 0
        return TrialResult(spec.category, spec.instance, spec.trial, spec.seed,
                           success=dict.fromkeys(METHODS, ok),
                           success_surface=dict.fromkeys(METHODS, False),
                           p=dict.fromkeys(METHODS, 0.5), n_candidates=3, wall_s=1.0)

    def physical(spec: Any, record: Any = None) -> PhysicalResult:
        return PhysicalResult(spec.category, spec.instance, spec.trial, spec.seed, True,
                              "success", "handed over", False, 20.0, 2.0, "d")

    monkeypatch.setattr(ablation, "run_trial", trial)
    monkeypatch.setattr(ablation, "run_physical", physical)
    monkeypatch.setattr(ablation, "_init_worker", lambda threads: None)
    options = AblationOptions(trials=2, instances=1, categories=("mug", "knife"), physical=1)
    with ResultsWriter(tmp_path / "full.jsonl", "ablation", config_json(options)) as writer:
        full = run_ablation(options, backend=_InProcess(), results=writer)

    class Stop(Exception):
        pass

    seen: list[str] = []

    def stop_at_3(kind: str, result: Any) -> None:
        seen.append(kind)
        if len(seen) == 3:
            raise Stop

    part = tmp_path / "part.jsonl"
    with ResultsWriter(part, "ablation", config_json(options)) as writer, \
            pytest.raises(Stop):
        run_ablation(options, stop_at_3, backend=_InProcess(), results=writer)
    log = read_results(part, "ablation")
    assert len(log.records) == 3
    with ResultsWriter(part, "ablation", config_json(options), resume=True) as writer:
        resumed = run_ablation(options, backend=_InProcess(), results=writer, resumed=log)
    assert _no_walls(resumed) == _no_walls(full)
    assert full["failed_trials"] == 1 and full["physical"]["n"] == 2
    knife = next(t for t in full["trials"] if t["category"] == "knife" and t["trial"] == 1)
    assert knife["error"] == "RuntimeError: no knife today"
    code, output = _invoke("bench", "report", str(part), "--json", str(tmp_path / "p.json"))
    assert code == 0, output
    code, output = _invoke("bench", "report", str(tmp_path / "full.jsonl"), "--json",
                           str(tmp_path / "f.json"))
    assert code == 0, output
    rebuilt, expected = (json.loads((tmp_path / n).read_text()) for n in ("p.json", "f.json"))
    assert _no_walls(rebuilt) == _no_walls(expected)


def _no_walls(report: dict[str, Any]) -> dict[str, Any]:
    """The report without its wall times (the one thing two runs cannot share)."""
    report = json.loads(json.dumps(report))
    report.pop("wall_s", None)
    for row in report["trials"] + report["physical"]["episodes"]:
        row.pop("wall_s")
    return report
