"""The fault catalogue: every kind of fault a campaign can inject, its parameters and what a
user should expect of the executive under it.

A kind declares its parameters' defaults (some drawn from the fault's seed, such as a bias
direction), the trigger it fires on unless told otherwise, and how it changes the session's
configuration (a person who never pulls is a simulated person's behaviour; the VLM faults
switch the VLM on, answered by the in-process stand-in). How each kind is injected is in
``executive/faults/injector.py``.

``recoverable`` says whether the handover can still succeed (possibly after retries and
fallbacks); for the other kinds the expected end is a safe abort with a specific reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from executive.config import SessionConfig
from executive.faults.spec import Trigger

STAND_IN_VLM_URL = "http://vlm.stand-in.invalid/v1"  # never contacted: the stand-in answers


def updated(config: SessionConfig, **changes: Any) -> SessionConfig:
    """``config`` with dotted fields changed, validated: ``updated(c, **{"sim.person.behaviour":
    "absent"})``."""
    data = config.model_dump()
    for path, value in changes.items():
        node = data
        *parents, leaf = path.split(".")
        for name in parents:
            if not isinstance(node, dict) or name not in node:
                raise KeyError(f"no configuration field {path!r}")
            node = node[name]
        if not isinstance(node, dict) or leaf not in node:
            raise KeyError(f"no configuration field {path!r}")
        node[leaf] = value
    return SessionConfig.model_validate(data)


def _vlm_on(config: SessionConfig, params: Mapping[str, Any]) -> SessionConfig:
    # short time bounds: each question is bounded by wall time, and campaigns run many
    return updated(config, **{"grounder": "vlm", "vlm.base_url": STAND_IN_VLM_URL,
                              "vlm.timeout": 2.0, "vlm.http_retries": 2,
                              "vlm.backoff_base": 0.1, "vlm.backoff_max": 1.0,
                              "vlm.retry_after_max": 2.0})


def _person(behaviour: str) -> Callable[[SessionConfig, Mapping[str, Any]], SessionConfig]:
    def configure(config: SessionConfig, params: Mapping[str, Any]) -> SessionConfig:
        changes: dict[str, Any] = {"sim.person.behaviour": behaviour}
        for name, value in params.items():
            changes[f"sim.person.{name}"] = value
        return updated(config, **changes)

    return configure


def _unit(rng: np.random.Generator) -> list[float]:
    v = rng.normal(size=3)
    return (v / np.linalg.norm(v)).tolist()


def _horizontal(rng: np.random.Generator) -> list[float]:
    a = float(rng.uniform(-np.pi, np.pi))
    return [float(np.cos(a)), float(np.sin(a)), 0.0]


@dataclass(frozen=True)
class FaultKind:
    """One kind of fault.

    Parameters
    ----------
    name, summary
        Its catalogue name and what goes wrong.
    recoverable
        A success (possibly after retries or fallbacks) is possible and expected.
    defaults
        Parameters and their default values (SI units).
    when
        The trigger used unless the fault gives one.
    draw
        Parameters drawn from the fault's seed (override the defaults, not given values).
    configure
        How the session configuration changes for this fault (parameters given).
    expect
        What the executive should do, in a few words (for the report).
    """

    name: str
    summary: str
    recoverable: bool
    expect: str
    defaults: Mapping[str, Any] = field(default_factory=dict)
    when: Trigger = Trigger()
    draw: Callable[[np.random.Generator], dict[str, Any]] | None = None
    configure: Callable[[SessionConfig, Mapping[str, Any]], SessionConfig] | None = None

    def check_params(self, params: Mapping[str, Any]) -> None:
        """ValueError naming an unknown parameter or a value of the wrong type."""
        for name, value in params.items():
            if name not in self.defaults:
                known = ", ".join(self.defaults) or "none"
                raise ValueError(f"fault {self.name!r} has no parameter {name!r} "
                                 f"(parameters: {known})")
            default = self.defaults[name]
            if isinstance(default, bool) or default is None:
                continue
            if isinstance(default, int):
                if isinstance(value, bool) or not isinstance(value, int) \
                        or not 0 <= value <= 10**9:
                    raise ValueError(f"fault {self.name!r}: {name} must be a whole number "
                                     f"from 0 to 1e9, got {value!r}")
            elif isinstance(default, float):
                if isinstance(value, bool) or not isinstance(value, (int, float)) \
                        or not math.isfinite(value) or abs(value) > 1e9:
                    raise ValueError(f"fault {self.name!r}: {name} must be a finite number, "
                                     f"got {value!r}")
                if value < 0:
                    raise ValueError(f"fault {self.name!r}: {name} must be >= 0, got {value}")
            if isinstance(default, list):
                if not (isinstance(value, list) and len(value) == len(default)
                        and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                and math.isfinite(x) for x in value)):
                    raise ValueError(f"fault {self.name!r}: {name} must be a list of "
                                     f"{len(default)} finite numbers, got {value!r}")

    def resolve(self, params: Mapping[str, Any], seed: int) -> dict[str, Any]:
        """Every parameter's value: the defaults, then those drawn from ``seed``, then
        ``params``."""
        self.check_params(params)
        out = dict(self.defaults)
        if self.draw is not None:
            out.update(self.draw(np.random.default_rng(seed)))
        out.update(params)
        return out


_KINDS = (
    FaultKind("vlm_timeout", "the VLM does not answer: requests hang past the time bound",
              True, "ask again, then fall back to the geometric grounder",
              {"count": 2, "hang_s": 30.0}, configure=_vlm_on),
    FaultKind("vlm_garbage", "the VLM answers prose without any cell lists", True,
              "reject the reply and ask again, then fall back", {"count": 2},
              configure=_vlm_on),
    FaultKind("vlm_out_of_range", "the VLM names cells outside the grid", True,
              "reject the reply and ask again, then fall back", {"count": 2},
              configure=_vlm_on),
    FaultKind("vlm_rate_limit", "a storm of HTTP 429 Too Many Requests with Retry-After", True,
              "honour Retry-After, retry, then fall back", {"count": 5, "retry_after_s": 1},
              configure=_vlm_on),
    FaultKind("detector_miss", "the detector misses the object in the first frames", True,
              "look again", {"count": 2}),
    FaultKind("depth_holes", "depth holes (no return) over part of the object", True,
              "perceive from the points left, or look again",
              {"fraction": 0.6, "count": 1},
              draw=lambda r: {"fraction": float(r.uniform(0.4, 0.7))}),
    FaultKind("frames_dropped", "the camera drops frames", True,
              "wait for a frame, bounded", {"count": 12}),
    FaultKind("no_grasp_candidates", "the grasp back end proposes nothing", True,
              "look again and ask once more; else abort", {"count": 1}),
    FaultKind("grasps_unreachable", "every grasp proposed approaches from under the table",
              False, "reject every grasp, abort keeping the arm home"),
    FaultKind("grasp_slip", "the object is slippery: the grasp slips and it drops in the lift",
              True, "see the fingers closed on nothing, look again and re-grasp",
              {"friction": 0.03}, when=Trigger(step="Execute grasp")),
    FaultKind("knocked_over", "the object is knocked over just before the grasp", True,
              "see the grasp miss, look again and re-grasp",
              # force 0: accel (m/s^2) times the object's mass, so that a light object is
              # pushed as hard as a heavy one is; a force given (N) is used as it is
              {"accel": 9.0, "force": 0.0, "duration": 0.1, "direction": [1.0, 0.0, 0.0]},
              when=Trigger(step="Execute grasp", after=0.2),
              # enough to tip or slide the object, not to push it off the table
              # (docs/calibration.md)
              draw=lambda r: {"accel": float(r.uniform(7.5, 10.5)),
                              "direction": _horizontal(r)}),
    FaultKind("no_person", "nobody comes to take the object", False,
              "wait for a person (bounded), abort holding the object",
              configure=_person("absent")),
    FaultKind("person_walks_away", "the person walks away during deliver", False,
              "stop smoothly, abort holding the object", {"walk_away_after": 2.0},
              configure=_person("walk_away")),
    FaultKind("person_moves_hand", "the person moves the waiting hand during deliver", True,
              "follow the hand (online re-targeting)", {"move_hand_after": 1.0},
              configure=_person("moves_hand")),
    FaultKind("never_pulls", "the person touches the object but never pulls", False,
              "wait for a pull (bounded), abort keeping the object",
              configure=_person("never_pull")),
    FaultKind("early_pull", "the person grabs and pulls before the object arrives", True,
              "stop where the person took hold; let go once they pull it free or pull "
              "further; else keep it", configure=_person("early_pull")),
    FaultKind("weak_pull", "the person pulls, but below the release threshold", False,
              "keep holding, abort after the bounded wait", {"pull_force": 3.0},
              configure=_person("cooperative")),
    FaultKind("hand_push", "the person's hand at the object pushes it towards the arm, "
              "never holding it", False,
              "keep holding (a push is no pull), abort after the bounded wait",
              {"push_force": 12.0}, configure=_person("pushes"),
              draw=lambda r: {"push_force": float(r.uniform(8.0, 16.0))}),
    FaultKind("hand_lifts", "the person's hand at the object lifts it from below, never "
              "holding it", False,
              "keep holding (taking the weight is no pull), abort after the bounded wait",
              {"push_force": 12.0}, configure=_person("lifts"),
              draw=lambda r: {"push_force": float(r.uniform(8.0, 16.0))}),
    FaultKind("wrench_bias", "the wrist wrench estimate is biased by 10-20 N", True,
              "detect the pull as a change from the still baseline",
              {"magnitude": 15.0, "direction": [0.0, 0.0, 1.0]},
              draw=lambda r: {"magnitude": float(r.uniform(10.0, 20.0)), "direction": _unit(r)}),
    FaultKind("wrench_drift", "the wrist wrench estimate drifts, up to 10-20 N", True,
              "detect the pull as a change from a baseline taken just before",
              {"rate": 0.5, "limit": 15.0, "direction": [0.0, 0.0, 1.0]},
              draw=lambda r: {"limit": float(r.uniform(10.0, 20.0)), "direction": _unit(r)}),
    FaultKind("wrench_spikes", "single-sample spikes in the wrist wrench estimate", True,
              "ignore spikes shorter than the pull's hold time",
              {"magnitude": 30.0, "probability": 0.05},
              draw=lambda r: {"magnitude": float(r.uniform(20.0, 40.0))}),
    FaultKind("arm_stall", "the arm stalls for a few seconds during the grasp", True,
              "see it not tracking, stop, and try the grasp again",
              {"duration": 5.0}, when=Trigger(step="Execute grasp", after=0.5)),
    FaultKind("arm_lag", "the arm follows every trajectory slower than planned", False,
              "see it behind, stop, abort safely if it never catches up", {"factor": 0.4}),
    FaultKind("estop", "an emergency stop in the middle of deliver", False,
              "stop at once, keep the object, refuse motion", when=Trigger(step="Deliver",
                                                                            after=1.0)),
    FaultKind("operator_abort", "the operator aborts during the grasp", False,
              "halt the tree, stop the arm where it is",
              when=Trigger(step="Execute grasp", after=1.0)),
)

CATALOGUE: dict[str, FaultKind] = {k.name: k for k in _KINDS}
