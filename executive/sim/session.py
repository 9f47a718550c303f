"""A session on a fresh pybullet world, with faults injected when asked: the simulated
counterpart of `executive.gen3.session`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from executive.config import SessionConfig
from executive.session import Session, run_recorded, speed_zone_options
from executive.session_result import SessionResult
from motion.robot import RobotModel


def simulated_session(config: SessionConfig, recorder: Any | None = None,
                      faults: Sequence[Any] = ()) -> Session:
    """A session on a fresh pybullet world (the caller closes ``session.platform``), with
    ``faults`` (`executive.faults.spec.FaultSpec`) injected through ``session.injector``;
    ``config`` must already carry what they need (`executive.faults.episode.configure`)."""
    from executive.sim.platform import TABLE_TOP, PyBulletPlatform

    robot = RobotModel()
    sim = PyBulletPlatform(config.sim, config.object, config.instance, config.seed,
                           q_start=robot.observe, monitor_limits=speed_zone_options(config))
    try:
        if not faults:
            return Session(config, sim, robot, TABLE_TOP, recorder=recorder)
        from executive.faults.injector import FaultInjector

        injector = FaultInjector(faults, sim)
        session = Session(config, injector.platform, robot, TABLE_TOP, recorder=recorder,
                          backends=injector.backends)
        injector.attach(session)
        session.injector = injector
        return session
    except BaseException:
        sim.close()
        raise


def run_simulated(config: SessionConfig, record: Path | None = None,
                  on_tick: Callable[[Session], None] | None = None,
                  viewer: bool = False, faults: Sequence[Any] = ()) -> SessionResult:
    """Run one session on a fresh pybullet world; with ``record``, keep its files (and a
    Rerun recording) in that folder, also streamed to a Rerun viewer with ``viewer``; with
    ``faults``, inject them (`SessionResult.faults` says what fired)."""
    if faults:
        from executive.faults.episode import configure

        config = configure(config, faults)
    return run_recorded(config, lambda recorder: simulated_session(config, recorder, faults),
                        record, on_tick, viewer)
