"""Grasp proposals: the back end asked for, and the sampler when Contact-GraspNet finds none."""

from __future__ import annotations

import numpy as np
import pytest

import perception.contact_graspnet as cg
from perception.grasp_proposals import propose_grasps
from perception.pointcloud import observe_object
from perception.types import CameraIntrinsics, Grasp, RGBDFrame

K = CameraIntrinsics(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480)


def _box_observation():
    """A 6 x 4 cm box, 3 cm tall, on a table 0.5 m below a downward camera."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.5, 0.0, 0.5]
    depth = np.full((480, 640), 0.5, np.float32)
    mask = np.zeros((480, 640), bool)
    mask[215:265, 280:360] = True
    depth[mask] = 0.47
    frame = RGBDFrame(rgb=np.zeros((480, 640, 3), np.uint8), depth=depth, intrinsics=K,
                      T_world_camera=T, stamp=0.0)
    return observe_object(frame, mask, "box")


class _Net:
    def __init__(self, grasps: list[Grasp]) -> None:
        self.grasps = grasps
        self.calls = 0

    def predict(self, cloud, T_world_camera, support_height) -> list[Grasp]:  # noqa: ANN001
        self.calls += 1
        assert cloud.shape[1] == 3 and T_world_camera.shape == (4, 4)
        return self.grasps


def test_the_sampler_answers_when_contact_graspnet_proposes_nothing(
        monkeypatch: pytest.MonkeyPatch) -> None:
    net = _Net([])
    monkeypatch.setattr(cg.ContactGraspNet, "load", classmethod(lambda cls, options=None: net))
    proposal = propose_grasps(_box_observation(), "cgn", seed=0)
    assert net.calls == 1
    assert proposal.backend == "sampler" and proposal.grasps
    assert "Contact-GraspNet proposed no usable grasp" in (proposal.note or "")
    assert set(proposal.wall_s) == {"cgn", "sampler"}


def test_contact_graspnet_grasps_are_used_when_it_has_some(
        monkeypatch: pytest.MonkeyPatch) -> None:
    grasp = Grasp(T_world_grasp=np.eye(4), width=0.04, quality=0.9)
    monkeypatch.setattr(cg.ContactGraspNet, "load",
                        classmethod(lambda cls, options=None: _Net([grasp])))
    proposal = propose_grasps(_box_observation(), "cgn", seed=0)
    assert proposal.backend == "cgn" and proposal.grasps == [grasp] and proposal.note is None


def test_sampler_and_bad_names() -> None:
    proposal = propose_grasps(_box_observation(), "sampler", seed=3)
    assert proposal.backend == "sampler" and proposal.grasps and proposal.note is None
    with pytest.raises(ValueError, match="unknown grasp back end"):
        propose_grasps(_box_observation(), "graspnet-9000")


def test_cover_parts_asks_the_sampler_for_cubes(monkeypatch: pytest.MonkeyPatch) -> None:
    import perception.grasp_proposals as gp

    seen: list[float] = []
    real = gp.sample_grasps

    def spy(*args: object, **kwargs: object) -> list[Grasp]:
        options = args[3]
        assert isinstance(options, gp.SamplerOptions)
        seen.append(options.coverage_cell)
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(gp, "sample_grasps", spy)
    assert propose_grasps(_box_observation(), "sampler", seed=3).grasps
    assert propose_grasps(_box_observation(), "sampler", seed=3, cover_parts=True).grasps
    assert seen == [0.0, gp.COVERAGE_CELL]
