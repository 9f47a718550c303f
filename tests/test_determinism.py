"""The same request and seed give the same episode on every entry point.

Compared through `SessionResult.digest`: the outcome and reason, every node transition at its
simulated time, and the grasp executed. A recorder, a JSON file, the operator service, the
benchmark's physical trial and a fault campaign's no-fault episode must all observe the run,
never change it.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from executive.config import SessionConfig
from executive.sim.session import run_simulated
from executive.transitions import read_transitions

pytestmark = pytest.mark.integration


def _config(obj: str, seed: int) -> SessionConfig:
    return SessionConfig(object=obj, seed=seed, grounder="geometric")


@pytest.fixture(scope="module")
def mug_plain() -> tuple[str, list[tuple[float, str, str, str]]]:
    result = run_simulated(_config("mug", 0))
    assert result.transitions, "a session records its transitions"
    return result.digest, [(t.t, t.path, t.old, t.new) for t in result.transitions]


def test_a_run_is_the_same_twice(mug_plain: tuple[str, list]) -> None:
    assert run_simulated(_config("mug", 0)).digest == mug_plain[0]


@pytest.mark.parametrize("obj", ["mug", "knife", "hammer", "bottle"])
def test_recording_does_not_change_the_run(obj: str, tmp_path: Path,
                                           mug_plain: tuple[str, list]) -> None:
    plain = mug_plain[0] if obj == "mug" else run_simulated(_config(obj, 0)).digest
    recorded = run_simulated(_config(obj, 0), record=tmp_path / "rec")
    assert (tmp_path / "rec" / "recording.rrd").is_file()
    assert recorded.digest == plain, f"{obj}: --record changed the episode"
    if obj == "mug":  # the file on disk holds the same transitions
        on_disk = [(t.t, t.path, t.old, t.new)
                   for t in read_transitions(tmp_path / "rec" / "transitions.jsonl")]
        assert on_disk == mug_plain[1]


def test_the_cli_with_json_and_record_gives_the_same_episode(
        tmp_path: Path, mug_plain: tuple[str, list]) -> None:
    from executive.cli import app

    out = tmp_path / "r.json"
    res = CliRunner().invoke(app, ["run", "--object", "mug", "--seed", "0", "--grounder",
                                   "geometric", "--json", str(out), "--record",
                                   str(tmp_path / "rec")])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["digest"] == mug_plain[0]


def test_the_service_gives_the_same_episode(mug_plain: tuple[str, list]) -> None:
    from executive.service_requests import HandoverRequest
    from executive.service_sessions import SessionManager

    manager = SessionManager(pace=0.0, config_base=SessionConfig(grounder="geometric"))
    try:
        run = manager.start(HandoverRequest(object="mug", seed=0))
        assert manager.wait(run.id, timeout=300.0)
        assert manager.get(run.id)["digest"] == mug_plain[0]
    finally:
        manager.shutdown()


def test_the_benchmark_physical_trial_gives_the_same_episode(
        mug_plain: tuple[str, list]) -> None:
    from executive.bench.ablation import AblationOptions, TrialSpec, run_physical

    spec = TrialSpec("mug", 0, 0, 0, AblationOptions(grounder="geometric"))
    assert run_physical(spec).digest == mug_plain[0]


def test_a_no_fault_campaign_episode_gives_the_same_episode(
        mug_plain: tuple[str, list]) -> None:
    from executive.faults.campaign import EpisodeSpec
    from executive.faults.episode import NO_FAULT, run_episode

    result = run_episode(EpisodeSpec(kind=NO_FAULT, seed=0, object="mug"))
    assert result.outcome == "success", result.reason
    assert result.digest == mug_plain[0]


def test_a_leaf_job_past_its_bound_ends_in_a_safe_abort_naming_the_leaf() -> None:
    import time

    from executive.backends import Backends
    from executive.session import Session
    from executive.sim.platform import TABLE_TOP, PyBulletPlatform
    from motion.robot import RobotModel
    from perception.grasp_proposals import propose_grasps

    def slow_propose(*args: object, **kwargs: object) -> object:
        time.sleep(1.5)  # wall clock, past the bound set below
        return propose_grasps(*args, **kwargs)  # type: ignore[arg-type]

    config = _config("mug", 0)
    robot = RobotModel()
    sim = PyBulletPlatform(config.sim, config.object, config.instance, config.seed,
                           q_start=robot.observe)
    try:
        with Session(config, sim, robot, TABLE_TOP,
                     backends=Backends(propose=slow_propose)) as session:
            session._job_bound = 0.5  # s: a computation this slow stands for a hung one
            result = session.run()
    finally:
        sim.close()
    assert result.outcome == "safe_abort"
    assert result.reason.startswith("Select grasp: its job took longer than")
    assert result.facts.object_on_table
