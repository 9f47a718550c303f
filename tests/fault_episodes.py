"""Trivial episodes for the campaign runner's tests, importable by spawned children."""

from __future__ import annotations

import os
import time

from executive.faults.campaign import EpisodeResult, EpisodeSpec
from executive.safety import SafetyEvent


def episode(spec: EpisodeSpec) -> EpisodeResult:
    """Behave as ``spec.kind`` says: succeed, raise, exit, hang, or return garbage."""
    if spec.kind == "raise":
        raise RuntimeError(f"boom {spec.seed}")
    if spec.kind == "exit":
        os._exit(int(spec.params.get("code", 3)))
    if spec.kind == "hang":
        time.sleep(float(spec.params.get("sleep", 60.0)))
    if spec.kind == "not_a_result":
        return "nope"  # type: ignore[return-value]
    time.sleep(float(spec.params.get("sleep", 0.0)))
    return EpisodeResult(kind=spec.kind, seed=spec.seed, outcome="success",
                         reason=f"seed {spec.seed} done", session_outcome="success",
                         violations=(SafetyEvent(1.0, "speed", "x"),)
                         if spec.params.get("violate") else (),
                         sim_time=float(spec.seed))


# What each kind ends as in `cli_episode` (kinds of the catalogue, so the CLI accepts them)
CLI_OUTCOMES = {"estop": "safe_abort", "detector_miss": "recovered", "vlm_rate_limit": "success"}


def cli_episode(spec: EpisodeSpec, record_dir: str | None = None) -> EpisodeResult:
    """A stand-in for `executive.faults.episode.run_episode` in CLI tests: no simulation, and
    everything, wall time included, fixed by the spec (so two runs report alike)."""
    outcome = CLI_OUTCOMES.get(spec.kind, "success")
    return EpisodeResult(kind=spec.kind, seed=spec.seed, outcome=outcome,
                         reason=f"{spec.kind} seed {spec.seed}", session_outcome=outcome,
                         object="mug", sim_time=10.0 + spec.seed, wall_time=1.0 + spec.seed,
                         digest=f"{spec.kind}-{spec.seed:04d}")
