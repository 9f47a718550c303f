"""What a grasp must hold: the object's mass and centre of mass from its cloud, and the grip
force a two-finger grasp needs to keep it from slipping or turning in the fingers.

The object is taken as solid columns from its support up to the highest point seen above each
square of the support (`perception.pointcloud.solid_columns`): its volume times a nominal
density is the mass, the columns' centroid the centre of mass. Overhangs (a mug's handle, a
pan's raised grip) count as solid, so the estimate errs heavy, which errs towards gripping
harder.

A parallel-jaw grasp with pad force F (the force each pad presses with, N) holds the weight
W = m g with friction at two contacts, and the weight's torque about the closing axis with the
pads' torsional friction. For a soft contact, the tangential force f_t and the torsion tau at
the limit of slip satisfy (f_t / (mu F))^2 + (tau / (gamma F))^2 = 1 (an elliptical limit
surface: mu the friction coefficient, gamma the torsional friction length, m). Two contacts
share the load, and the worst orientation of gravity against the fingers during a carry gives
f_t = W / 2 and tau = W d / 2, d the distance from the centre of mass to the closing axis.
With a safety factor s for the carry's accelerations and the estimate's error:

    F_needed = s W / 2 * sqrt(1 / mu^2 + d^2 / gamma^2).

A grasp whose F_needed exceeds the gripper's force cannot hold the object; the tree tries the
others first (`holdable_first`). All inputs in the world frame, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from perception.pointcloud import column_tops
from perception.types import GRAVITY, FloatArray, GraspRanking, LoadEstimate, ObjectObservation
from perception.validation import as_points

__all__ = ["GRAVITY", "LoadEstimate", "LoadOptions", "estimate_load", "holdable_first",
           "needed_grip_force"]

@dataclass(frozen=True)
class LoadOptions:
    """How the load is estimated and what the gripper can do.

    Attributes
    ----------
    density : nominal density of the object's bounding columns, kg/m^3 (a household object is
        neither hollow nor solid: calibrated on the library, `docs/calibration.md`)
    voxel : side of the support squares the columns stand on, m
    friction : pad-object friction coefficient mu
    torsion : pad torsional friction length gamma, m (torsion per newton of pad force)
    safety : safety factor s on the needed force
    min_force, max_force : the gripper's pad force range, N (the Robotiq 2F-85: 20-235 N)
    """

    density: float = 1500.0
    voxel: float = 0.005
    friction: float = 0.8
    torsion: float = 0.005
    safety: float = 2.0
    min_force: float = 20.0
    max_force: float = 235.0

    def __post_init__(self) -> None:
        for name in ("density", "voxel", "friction", "torsion", "safety", "min_force",
                     "max_force"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"LoadOptions.{name} must be finite and > 0, got {value!r}")
        if self.safety < 1.0:
            raise ValueError(f"LoadOptions.safety must be at least 1, got {self.safety}")
        if self.min_force > self.max_force:
            raise ValueError(f"LoadOptions.min_force {self.min_force} N exceeds max_force "
                             f"{self.max_force} N")


def estimate_load(observation: ObjectObservation,
                  options: LoadOptions | None = None) -> LoadEstimate:
    """Mass and centre of mass of the observed object, from its world-frame cloud.

    Raises
    ------
    ValueError
        When the cloud is empty or not finite (the message says which).

    A cloud with no height above its support gives a mass of zero.
    """
    opts = options or LoadOptions()
    points = as_points(observation.cloud_world, "the object's cloud")
    if len(points) == 0:
        raise ValueError("the object's cloud is empty: no load to estimate")
    support = float(observation.support_height)
    # each column stands on the support, so the unseen underside needs no filling
    cells, top = column_tops(points, opts.voxel)
    heights = np.maximum(top - support, 0.0)
    area = opts.voxel * opts.voxel
    volume = float(heights.sum() * area)
    xy = (cells + 0.5) * opts.voxel
    if volume <= 0.0:  # a cloud flat on its support: no mass to speak of, centred on it
        return LoadEstimate(mass=0.0, com_world=np.array([*xy.mean(0), support]), volume=0.0)
    com = np.array([*(heights[:, None] * xy).sum(0) / heights.sum(),
                    support + float((heights * heights).sum() / (2.0 * heights.sum()))])
    return LoadEstimate(mass=opts.density * volume, com_world=com, volume=volume)


def needed_grip_force(T_world_grasp: FloatArray, load: LoadEstimate,
                      options: LoadOptions | None = None) -> float:
    """The pad force, N, a grasp needs to hold ``load`` in any orientation (module docstring),
    before clamping to the gripper's range."""
    opts = options or LoadOptions()
    T = np.asarray(T_world_grasp, float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"T_world_grasp must be a finite 4x4 pose, got shape {T.shape}")
    axis = T[:3, 0] / np.linalg.norm(T[:3, 0])
    r = np.asarray(load.com_world, float) - T[:3, 3]
    d = float(np.linalg.norm(r - (r @ axis) * axis))
    return opts.safety * load.weight / 2.0 * math.hypot(1.0 / opts.friction, d / opts.torsion)


def holdable_first(ranking: GraspRanking, load: LoadEstimate,
                   options: LoadOptions | None = None,
                   command: bool = True) -> tuple[GraspRanking, int]:
    """Put the grasps that need more than the gripper's force (``options.max_force``) behind
    the others (each group in its order). With ``command``, give every grasp its commanded
    force too: the needed one within the gripper's range; without, the gripper closes with
    its own force and ``options.max_force`` should be that force. Returns the new ranking and
    how many grasps were moved."""
    opts = options or LoadOptions()
    needed = np.array([needed_grip_force(g.T_world_grasp, load, opts) for g in ranking.grasps])
    behind = needed > opts.max_force
    forces = np.clip(needed, opts.min_force, opts.max_force) if command else None
    ranked = replace(ranking, grip_forces=forces, load=load)
    return ranked.moved_behind(behind), int(behind.sum())
