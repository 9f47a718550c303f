import numpy as np
import pytest

from perception.exceptions import EmptyRegionError, GroundingError
from perception.grounding import OracleGrounder, region_masks
from perception.pointcloud import observe_object
from perception.types import LABEL_HUMAN, LABEL_ROBOT, CameraIntrinsics, RegionCells, RGBDFrame
from perception.visual_prompt import draw_visual_prompt

K = CameraIntrinsics(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480)


def _scene() -> tuple:
    """A 'knife' seen from above: handle on the left (human), blade on the right (robot)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.0, 0.0, 0.5]
    depth = np.full((480, 640), 0.5, np.float32)
    mask = np.zeros((480, 640), bool)
    mask[200:240, 200:300] = True  # handle, upper left
    mask[240:280, 300:440] = True  # blade, lower right
    depth[mask] = 0.48
    labels = np.zeros((480, 640), np.uint8)
    labels[200:240, 200:300] = LABEL_HUMAN
    labels[240:280, 300:440] = LABEL_ROBOT
    frame = RGBDFrame(rgb=np.zeros((480, 640, 3), np.uint8), depth=depth, intrinsics=K,
                      T_world_camera=T, stamp=0.0, part_labels=labels)
    obs = observe_object(frame, mask, "knife")
    return frame, obs, draw_visual_prompt(frame.rgb, obs.bbox, 5)


def test_oracle_names_the_handle_for_the_person() -> None:
    _, obs, prompt = _scene()
    cells = OracleGrounder().ground(prompt, obs)
    assert cells.grounder == "oracle"
    assert 1 <= len(cells.human) <= 3 and 1 <= len(cells.robot) <= 3
    assert not set(cells.human) & set(cells.robot)
    regions = region_masks(prompt, obs, cells)
    # the person's points are on the handle (left, world x < blade's)
    assert regions.pc_human[:, 0].mean() < regions.pc_robot[:, 0].mean()
    assert not (regions.mask_human & regions.mask_robot).any()


def test_oracle_needs_labels() -> None:
    frame, obs, prompt = _scene()
    obs.frame = RGBDFrame(frame.rgb, frame.depth, K, frame.T_world_camera, 0.0)
    with pytest.raises(GroundingError, match="part labels"):
        OracleGrounder().ground(prompt, obs)


def test_cells_off_the_object_are_an_empty_region() -> None:
    _, obs, prompt = _scene()
    with pytest.raises(EmptyRegionError, match="human cells"):
        region_masks(prompt, obs, RegionCells(human=(5,), robot=(13,), grounder="test"))


def test_a_cell_named_for_both_sides_goes_to_the_person() -> None:
    _, obs, prompt = _scene()
    regions = region_masks(prompt, obs, RegionCells(human=(11, 12), robot=(12, 13, 14),
                                                    grounder="test"))
    assert not (regions.mask_human & regions.mask_robot).any()
