"""Receivers drawn per trial: the simulated person's body and place, as people differ.

A draw gives a body height, standing or seated, and where the person is across the table;
`receiver_config` turns it into the simulated person's geometry with textbook body
proportions (acromion height 0.818 H standing, 0.34 H above the seat seated; upper arm
0.172 H; elbow to wrist 0.157 H). The receiving arm is the right one: the perception chain's
keypoints are a right arm's (`perception.types.HumanKeypoints`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from executive.config import PersonConfig

HEIGHT_M = (1.50, 1.95)
STANDOFF_M = (1.00, 1.20)  # torso centre x: the table's far edge is at 0.9 m
LATERAL_M = (-0.20, 0.20)  # torso centre y
SEATED_P = 0.5
TABLE_ABOVE_FLOOR_M = 0.75  # the simulated table top over the floor
SEAT_M = 0.45  # a chair's seat over the floor
_SHOULDER_STANDING, _SHOULDER_SEATED = 0.818, 0.34  # of the height
_UPPER_ARM, _FOREARM = 0.172, 0.157  # of the height


@dataclass(frozen=True)
class ReceiverDraw:
    """One receiver: height m, seated or standing, torso centre x and y m (world)."""

    height_m: float
    seated: bool
    standoff_m: float
    lateral_m: float

    def to_json(self) -> dict[str, float | bool]:
        return {"height_m": self.height_m, "seated": self.seated,
                "standoff_m": self.standoff_m, "lateral_m": self.lateral_m}


def draw_receiver(seed: int) -> ReceiverDraw:
    """The receiver of the trial with ``seed`` (its own stream: the scene's draws are not
    touched)."""
    rng = np.random.default_rng([seed, 0x5EC3])
    return ReceiverDraw(height_m=float(rng.uniform(*HEIGHT_M)),
                        seated=bool(rng.random() < SEATED_P),
                        standoff_m=float(rng.uniform(*STANDOFF_M)),
                        lateral_m=float(rng.uniform(*LATERAL_M)))


def receiver_config(base: PersonConfig, draw: ReceiverDraw) -> PersonConfig:
    """``base`` (its behaviour and forces kept) with the drawn receiver's geometry."""
    h = draw.height_m
    shoulder_floor = SEAT_M + _SHOULDER_SEATED * h if draw.seated else _SHOULDER_STANDING * h
    return base.model_copy(update={
        "standoff": draw.standoff_m, "lateral": draw.lateral_m,
        "shoulder_height": shoulder_floor - TABLE_ABOVE_FLOOR_M,
        "upper_arm": _UPPER_ARM * h, "forearm": _FOREARM * h})


__all__ = ["HEIGHT_M", "LATERAL_M", "STANDOFF_M", "ReceiverDraw", "draw_receiver",
           "receiver_config"]
