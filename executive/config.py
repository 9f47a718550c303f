"""Session configuration (pydantic models with SI units), with offline defaults."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

PersonBehaviour = Literal["cooperative", "never_pull", "walk_away", "absent"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PersonConfig(_Model):
    """The simulated receiving person."""

    behaviour: PersonBehaviour = "cooperative"
    pull_force: float = Field(12.0, ge=0.0, le=80.0, description="N, along the pull direction")
    reach_speed: float = Field(0.35, gt=0.0, le=2.0, description="hand speed when reaching, m/s")
    grip_limit: float = Field(60.0, gt=0.0, description="hand lets go above this force, N")
    passive_grip: float = Field(10.0, gt=0.0, description="... while not pulling, N")
    walk_away_after: float = Field(2.0, ge=0.0, description="s after the object is lifted")
    standoff: float = Field(1.05, ge=0.7, le=1.6, description="torso centre x, m")
    shoulder_height: float = Field(0.60, ge=0.3, le=0.9, description="above the table top, m")
    upper_arm: float = Field(0.30, ge=0.2, le=0.4, description="m")
    forearm: float = Field(0.26, ge=0.18, le=0.35, description="elbow to wrist, m")


class SimConfig(_Model):
    """The pybullet world."""

    time_step: float = Field(1.0 / 240.0, gt=0.0, le=0.01, description="s")
    solver_iterations: int = Field(50, ge=10, le=500)
    grip_force: float = Field(30.0, gt=0.0, le=60.0, description="per finger, N")
    wrench_noise: float = Field(0.3, ge=0.0, description="std of each force axis, N")
    wrench_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gui: bool = False
    person: PersonConfig = PersonConfig()


class ReleaseConfig(_Model):
    """Release-on-pull detector."""

    threshold: float = Field(6.0, gt=0.0, description="pull above the still baseline, N")
    hold_time: float = Field(0.05, ge=0.0, description="pull must last this long, s")
    settle_time: float = Field(0.30, ge=0.0, description="stillness before the baseline, s")
    baseline_time: float = Field(0.15, gt=0.0, description="averaging window, s")
    timeout: float = Field(15.0, gt=0.0, description="wait for a pull at most, s")
    hand_distance: float = Field(0.15, gt=0.0, description="person wrist within this, m")


class TreeConfig(_Model):
    """Behaviour-tree settings."""

    rate: float = Field(30.0, gt=1.0, le=1000.0, description="ticks per simulated second, Hz")
    grid: int = Field(5, ge=2, le=10, description="visual prompt cells per side")
    grasp_attempts: int = Field(3, ge=1, le=20)
    person_timeout: float = Field(10.0, gt=0.0, description="s")
    max_duration: float = Field(120.0, gt=0.0, description="episode bound, simulated s")
    speed_scale: float = Field(0.6, gt=0.0, le=1.0, description="of the joint velocity limits")
    min_grasp_quality: float = Field(0.4, ge=0.0, le=1.0, description="sampler quality floor")
    tracking_margin: float = Field(3.0, gt=0.0, description="s past a trajectory's end")


class SessionConfig(_Model):
    object: str = "mug"
    instance: int = Field(0, ge=0)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    grounder: Literal["oracle"] = "oracle"
    sim: SimConfig = SimConfig()
    release: ReleaseConfig = ReleaseConfig()
    tree: TreeConfig = TreeConfig()
