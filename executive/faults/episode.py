"""One fault episode: a simulated session with a fault injected and the safety monitor on,
classified as success, recovered (a success after a retry or fallback), safe abort, unsafe or
crash."""

from __future__ import annotations

import dataclasses
import json
import time
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from executive.config import SessionConfig, SimConfig
from executive.faults.campaign import EpisodeResult, EpisodeSpec
from executive.faults.catalogue import CATALOGUE
from executive.faults.injector import FaultInjector
from executive.faults.spec import FaultSpec
from executive.runner.results import json_default
from executive.safety import SafetyEvent, SafetyMonitor
from executive.session import Session
from executive.session_result import SessionResult, write_session_folder
from executive.sim.session import simulated_session

# Objects the campaign hands over, by seed: ones the simulated handover succeeds with in every
# seed 0-4 without faults (benchmarks/handover_sweep.py), so a failure is the fault's doing.
DEFAULT_OBJECTS = ("mug", "flashlight", "wrench")
# the pseudo-kind of an episode with no fault (the baseline, under the same safety monitor);
# never in the default campaign
NO_FAULT = "none"


def configure(config: SessionConfig, faults: Sequence[FaultSpec]) -> SessionConfig:
    """The session configuration with each fault kind's changes (a person's behaviour, the
    stand-in VLM) applied."""
    for f in faults:
        kind = CATALOGUE[f.kind]
        if kind.configure is not None:
            config = kind.configure(config, kind.resolve(f.params, f.seed))
    return config


def faulty_session(config: SessionConfig, faults: Sequence[FaultSpec],
                   recorder: Any | None = None
                   ) -> tuple[Session, FaultInjector | None, SafetyMonitor]:
    """A simulated session with ``faults`` injected (``config`` already `configure`d) and the
    safety monitor on its simulation; the caller closes ``session.platform``."""
    session = simulated_session(config, recorder, faults)
    injector = session.injector
    if injector is None:  # no fault: the baseline episode, monitored all the same
        return session, None, SafetyMonitor(session.platform)
    return session, injector, SafetyMonitor(injector.platform.inner)


def _recovered(result: SessionResult) -> bool:
    """A success that needed a retry or a fallback: some node failed on the way."""
    return any(t.new == "FAILURE" for t in result.transitions)


def classify(result: SessionResult, monitor: SafetyMonitor) -> tuple[str, str]:
    """(outcome, reason) of an episode from the session's result and the monitor."""
    if result.leaf_errors:
        e = result.leaf_errors[0]
        return "crash", f"{e.leaf} caught {e.type}: {e.message}"
    if monitor.violations:
        v = monitor.violations[0]
        return "unsafe", f"{v.kind}: {v.detail}"
    if result.outcome == "success":
        return ("recovered" if _recovered(result) else "success"), result.reason
    return "safe_abort", f"{result.outcome}: {result.reason}"


def episode_config(spec: EpisodeSpec) -> tuple[SessionConfig, list[FaultSpec]]:
    """The session configuration and faults of a campaign episode."""
    obj = spec.object or DEFAULT_OBJECTS[spec.seed % len(DEFAULT_OBJECTS)]
    base = SessionConfig(object=obj, seed=spec.seed, instance=spec.instance,
                         sim=SimConfig(objects_dir=Path(spec.objects_dir) if spec.objects_dir
                                       else None))
    if spec.kind == NO_FAULT:
        return base, []
    kind = CATALOGUE[spec.kind]
    fault = FaultSpec(kind=spec.kind, when=kind.when, params=spec.params, seed=spec.seed)
    return configure(base, [fault]), [fault]


def episode_folder(root: Path, spec: EpisodeSpec) -> Path:
    """The session folder of a campaign episode under ``root``: kind, seed, object, and a
    checksum of the parameters when it has any (so two episodes never share one)."""
    name = f"{spec.kind}-seed{spec.seed}"
    if spec.object:
        name += f"-{spec.object}"
    if spec.instance:
        name += f"-{spec.instance}"
    if spec.params:
        params = json.dumps(spec.params, sort_keys=True, default=str).encode()
        name += f"-{zlib.crc32(params):08x}"
    return root / name


def run_episode(spec: EpisodeSpec, record_dir: str | None = None) -> EpisodeResult:
    """Run one campaign episode (in a worker process: see `campaign.run_campaign`).

    Parameters
    ----------
    spec
        The episode.
    record_dir
        Keep the episode's session folder (Rerun recording, ``session.json``,
        ``transitions.jsonl``, ``episode.json``) in `episode_folder` under this folder; None
        keeps nothing.
    """
    t0 = time.perf_counter()
    config, faults = episode_config(spec)
    folder = episode_folder(Path(record_dir), spec) if record_dir else None
    recorder = None
    if folder is not None:
        from executive.recording import SessionRecorder
        from motion.robot import RobotModel

        folder.mkdir(parents=True, exist_ok=True)
        recorder = SessionRecorder(folder / "recording.rrd", RobotModel())
    try:
        session, injector, monitor = faulty_session(config, faults, recorder)
        try:
            result = session.run()
            timed_out = result.reason.startswith("no end within")
            monitor.finish(result.outcome, result.reason, timed_out)
        finally:
            session.platform.close()
    finally:
        if recorder is not None:
            recorder.close()
    outcome, reason = classify(result, monitor)
    fired = injector.report() if injector is not None else []
    findings = [*monitor.findings]
    findings += [SafetyEvent(None, "not_fired", f"{f.kind} never fired ({f.when})")
                 for f in fired if not f.fired]
    episode = EpisodeResult(
        kind=spec.kind, seed=spec.seed, outcome=outcome, reason=reason,
        session_outcome=result.outcome,
        object=dataclasses.replace(spec, object=config.object).object_label,
        violations=tuple(monitor.violations), findings=tuple(findings),
        faults_fired=tuple(fired), sim_time=result.sim_time,
        wall_time=time.perf_counter() - t0, digest=result.digest)
    if folder is not None:
        result.faults = fired
        write_session_folder(folder, config, result)
        (folder / "episode.json").write_text(json.dumps(episode.to_json(), indent=1,
                                                      default=json_default))
    return episode
