"""The geometric grounder on synthetic top-down scenes (fast) and on two simulated scenes."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perception.exceptions import GroundingError
from perception.geometric_grounding import (
    GeometricGrounder,
    GeometricGrounderOptions,
    analyse_shape,
)
from perception.grounding import region_masks
from perception.pointcloud import observe_object
from perception.types import (
    LABEL_HUMAN,
    LABEL_ROBOT,
    CameraIntrinsics,
    ObjectObservation,
    RegionCells,
    RGBDFrame,
)
from perception.visual_prompt import VisualPrompt, draw_visual_prompt

K = CameraIntrinsics(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480)
CAMERA_HEIGHT = 0.5  # m above the table, looking straight down
GRID = 5


@dataclass(frozen=True)
class Block:
    """An upright box of the object: centre (x, y) and size (x, y, z) in the object frame, m."""

    centre: tuple[float, float]
    size: tuple[float, float, float]
    human: bool
    z0: float = 0.0  # bottom height above the table, m


def render(blocks: list[Block], yaw: float = 0.0, offset: tuple[float, float] = (0.0, 0.0)
           ) -> tuple[ObjectObservation, VisualPrompt]:
    """Top faces of ``blocks`` (turned by ``yaw`` about z, moved by ``offset``) seen by a pinhole
    camera straight above the table, and the observation built from it as perceive does."""
    rows, cols = np.mgrid[0:K.height, 0:K.width]
    depth = np.full((K.height, K.width), CAMERA_HEIGHT, np.float32)
    labels = np.zeros((K.height, K.width), np.uint8)
    c, s = math.cos(yaw), math.sin(yaw)
    for b in blocks:
        d = CAMERA_HEIGHT - (b.z0 + b.size[2])
        x = (cols - K.cx) * d / K.fx - offset[0]
        y = -(rows - K.cy) * d / K.fy - offset[1]
        xo, yo = c * x + s * y, -s * x + c * y  # into the object frame
        hit = ((np.abs(xo - b.centre[0]) <= b.size[0] / 2)
               & (np.abs(yo - b.centre[1]) <= b.size[1] / 2) & (d < depth))
        depth[hit] = d
        labels[hit] = LABEL_HUMAN if b.human else LABEL_ROBOT
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical z down, image rows towards -y
    T[:3, 3] = [0.0, 0.0, CAMERA_HEIGHT]
    rgb = np.full((K.height, K.width, 3), 120, np.uint8)
    frame = RGBDFrame(rgb=rgb, depth=depth, intrinsics=K, T_world_camera=T, stamp=0.0,
                      part_labels=labels)
    obs = observe_object(frame, labels > 0, "thing")
    return obs, draw_visual_prompt(rgb, obs.bbox, GRID)


def hammer(handle_len: float = 0.20, handle_w: float = 0.025, head_w: float = 0.10
           ) -> list[Block]:
    """Head (robot) across the end of a long handle (human)."""
    return [Block((0.0, 0.0), (handle_len, handle_w, 0.020), True),
            Block((handle_len / 2 + 0.015, 0.0), (0.030, head_w, 0.030), False)]


def knife() -> list[Block]:
    """Handle (human) and a longer, thinner, taller blade (robot)."""
    return [Block((0.0, 0.0), (0.100, 0.020, 0.022), True),
            Block((0.110, 0.0), (0.120, 0.008, 0.030), False)]


def mug() -> list[Block]:
    """A 60 mm body (robot) with a short handle sticking out at 70 mm height (human)."""
    return [Block((0.0, 0.0), (0.060, 0.060, 0.090), False),
            Block((0.045, 0.0), (0.030, 0.014, 0.010), True, z0=0.070)]


def bottle() -> list[Block]:
    """A 66 mm body (human) with a narrow neck on top (robot)."""
    return [Block((0.0, 0.0), (0.066, 0.066, 0.150), True),
            Block((0.0, 0.0), (0.026, 0.026, 0.060), False, z0=0.150)]


def scissors() -> list[Block]:
    """Two finger loops (human) behind a pivot and blades (robot)."""
    bar, t = 0.006, 0.008
    loop_x, loop_y = 0.040, 0.028
    out = [Block((0.015, 0.0), (0.030, 0.022, 0.020), False),
           Block((0.080, 0.0), (0.100, 0.018, 0.012), False)]
    for cy in (loop_y / 2 + 0.001, -loop_y / 2 - 0.001):
        cx = -loop_x / 2
        out += [Block((cx + loop_x / 2 - bar / 2, cy), (bar, loop_y, t), True),
                Block((cx - loop_x / 2 + bar / 2, cy), (bar, loop_y, t), True),
                Block((cx, cy + loop_y / 2 - bar / 2), (loop_x, bar, t), True),
                Block((cx, cy - loop_y / 2 + bar / 2), (loop_x, bar, t), True)]
    return out


def shares(obs: ObjectObservation, prompt: VisualPrompt, cells: RegionCells
           ) -> tuple[float, float]:
    """(share of human-cell object pixels on the human part, share of robot-cell object pixels
    off it), from the renderer's labels."""
    regions = region_masks(prompt, obs, cells)
    labels = obs.frame.part_labels
    assert labels is not None
    human = float(np.mean(labels[regions.mask_human] == LABEL_HUMAN))
    robot = float(np.mean(labels[regions.mask_robot] != LABEL_HUMAN))
    return human, robot


def assert_valid(cells: RegionCells, prompt: VisualPrompt, k: int = 3) -> None:
    assert cells.grounder == "geometric"
    assert 1 <= len(cells.human) <= k and 1 <= len(cells.robot) <= k
    for c in cells.human + cells.robot:
        assert 1 <= c <= prompt.n_cells
    assert len(set(cells.human)) == len(cells.human)
    assert len(set(cells.robot)) == len(cells.robot)
    assert not set(cells.human) & set(cells.robot)


@pytest.mark.parametrize("yaw", [0.0, 0.7, 2.0, -2.6])
def test_hammer_handle_for_the_person_head_for_the_robot(yaw: float) -> None:
    obs, prompt = render(hammer(), yaw)
    cells = GeometricGrounder().ground(prompt, obs)
    assert_valid(cells, prompt)
    human, robot = shares(obs, prompt, cells)
    assert human > 0.9 and robot > 0.9
    regions = region_masks(prompt, obs, cells)
    assert len(regions.pc_human) >= 10 and len(regions.pc_robot) >= 10
    assert not (regions.mask_human & regions.mask_robot).any()
    # the robot's points are the head's, away from the person's
    gap = np.linalg.norm(regions.pc_robot.mean(0) - regions.pc_human.mean(0))
    assert gap > 0.05


def test_a_thin_blade_is_not_offered_even_though_narrower() -> None:
    obs, prompt = render(knife(), 0.4)
    cells = GeometricGrounder().ground(prompt, obs)
    human, robot = shares(obs, prompt, cells)
    assert human > 0.9 and robot > 0.9
    assert analyse_shape(obs).case == "handle"


def test_a_protruding_handle_of_a_wide_body() -> None:
    obs, prompt = render(mug(), 1.1)
    cells = GeometricGrounder().ground(prompt, obs)
    human, robot = shares(obs, prompt, cells)
    assert human > 0.5 and robot > 0.9


def test_a_compact_body_the_robot_takes_the_top() -> None:
    obs, prompt = render(bottle(), 0.3)
    analysis = analyse_shape(obs)
    assert analysis.case == "compact"
    z = analysis.points[:, 2]
    assert z[analysis.robot].min() > z[analysis.human].max()
    cells = GeometricGrounder().ground(prompt, obs)
    assert_valid(cells, prompt)
    human, robot = shares(obs, prompt, cells)
    assert human > 0.5 and robot > 0.5


def test_finger_loops_go_to_the_person() -> None:
    obs, prompt = render(scissors(), -0.5)
    analysis = analyse_shape(obs)
    assert analysis.human_part is not None
    assert analysis.parts[analysis.human_part].loops >= 1
    human, robot = shares(obs, prompt, GeometricGrounder().ground(prompt, obs))
    assert human > 0.8 and robot > 0.9


def test_a_uniform_bar_is_cut_in_halves() -> None:
    obs, prompt = render([Block((0.0, 0.0), (0.20, 0.025, 0.025), True)], 0.9)
    analysis = analyse_shape(obs)
    assert analysis.case == "bar"
    assert 0.4 < np.mean(analysis.human) < 0.6
    assert_valid(GeometricGrounder().ground(prompt, obs), prompt)


def blade_knife(handle_len: float = 0.10, blade_len: float = 0.14) -> list[Block]:
    """A 20 mm handle 14 mm tall (human) and a blade of the same width on its middle plane:
    3 mm thick, 5.5-8.5 mm above the table (robot)."""
    return [Block((0.0, 0.0), (handle_len, 0.020, 0.014), True),
            Block(((handle_len + blade_len) / 2, 0.0), (blade_len, 0.020, 0.003), False,
                  z0=0.0055)]


@pytest.mark.parametrize("yaw", [0.0, 0.8, -2.1])
def test_a_blade_as_wide_as_its_handle_is_told_apart_by_its_height(yaw: float) -> None:
    obs, prompt = render(blade_knife(), yaw)
    analysis = analyse_shape(obs)
    assert analysis.case == "handle"
    human, robot = shares(obs, prompt, GeometricGrounder().ground(prompt, obs))
    assert human > 0.9 and robot > 0.9
    # widths alone see one uniform bar and give the person half the blade
    widths_only = GeometricGrounderOptions(height_contrast=None)
    assert analyse_shape(obs, widths_only).case == "bar"


def test_a_ball_head_as_wide_as_a_flat_handle_is_the_robots() -> None:
    head = Block((0.1125, 0.0), (0.025, 0.022, 0.025), False)
    obs, prompt = render([Block((0.0, 0.0), (0.20, 0.022, 0.010), True), head], 0.5)
    assert analyse_shape(obs).case == "handle"
    assert analyse_shape(obs, GeometricGrounderOptions(height_contrast=None)).case == "bar"
    human, robot = shares(obs, prompt, GeometricGrounder().ground(prompt, obs))
    # the robot's cells are the grid's around a 25 mm head: some hold handle pixels too
    assert human > 0.9 and robot > 0.8


def test_a_handle_between_two_heads_is_the_persons() -> None:
    tool = [Block((0.0, 0.0), (0.12, 0.022, 0.016), True),
            Block((0.07, 0.0), (0.02, 0.010, 0.010), False),
            Block((0.10, 0.0), (0.04, 0.045, 0.004), False),  # a flat blade
            Block((-0.07, 0.0), (0.02, 0.010, 0.010), False),
            Block((-0.09, 0.0), (0.02, 0.020, 0.022), False)]  # a short knob
    obs, prompt = render(tool, -0.3)
    analysis = analyse_shape(obs)
    assert analysis.case == "handle" and "between the ends" in analysis.reason
    human, robot = shares(obs, prompt, GeometricGrounder().ground(prompt, obs))
    assert human > 0.9 and robot > 0.9
    off = GeometricGrounderOptions(middle_handles=False)
    assert "between the ends" not in analyse_shape(obs, off).reason


@pytest.mark.parametrize("yaw", [0.0, 1.2])
def test_a_carry_handle_on_top_of_a_box_is_the_persons(yaw: float) -> None:
    box = [Block((0.0, 0.0), (0.15, 0.05, 0.06), False),
           Block((-0.05, 0.0), (0.01, 0.01, 0.02), True, z0=0.06),
           Block((0.05, 0.0), (0.01, 0.01, 0.02), True, z0=0.06),
           Block((0.0, 0.0), (0.12, 0.02, 0.015), True, z0=0.08)]
    obs, prompt = render(box, yaw)
    analysis = analyse_shape(obs)
    assert analysis.case == "compact" and "carry handle" in analysis.reason
    human, robot = shares(obs, prompt, GeometricGrounder().ground(prompt, obs))
    # the person's cells around a 20 mm bar hold some of the box's top as well
    assert human > 0.5 and robot > 0.9
    # without the rule the bar is the top a grasp engages: the robot's
    off = analyse_shape(obs, GeometricGrounderOptions(handle_layer=None))
    assert "carry handle" not in off.reason


def test_a_lens_frame_is_no_finger_loop() -> None:
    side, bar = 0.076, 0.008  # a 60 mm hole: a hand would pass through it, not fingers
    cx = 0.06 + side / 2
    tool = [Block((0.0, 0.0), (0.12, 0.022, 0.015), True),
            Block((0.065, 0.0), (0.01, 0.010, 0.006), False),
            Block((cx - side / 2 + bar / 2, 0.0), (bar, side, 0.006), False),
            Block((cx + side / 2 - bar / 2, 0.0), (bar, side, 0.006), False),
            Block((cx, side / 2 - bar / 2), (side, bar, 0.006), False),
            Block((cx, -side / 2 + bar / 2), (side, bar, 0.006), False)]
    obs, prompt = render(tool, 0.6)
    analysis = analyse_shape(obs)
    assert "finger loop" not in analysis.reason
    human, robot = shares(obs, prompt, GeometricGrounder().ground(prompt, obs))
    assert human > 0.9 and robot > 0.9
    # read as a finger loop, as it was with holes up to 90 mm, the frame is the person's
    wide = analyse_shape(obs, GeometricGrounderOptions(loop_hole_max=0.09))
    assert "finger loop" in wide.reason


def test_k_limits_the_cells_per_side() -> None:
    obs, prompt = render(hammer(), 0.2)
    cells = GeometricGrounder(GeometricGrounderOptions(k=1)).ground(prompt, obs)
    assert len(cells.human) == 1 and len(cells.robot) == 1


def test_deterministic_and_blind_to_labels_and_name() -> None:
    obs, prompt = render(hammer(), 1.3)
    first = GeometricGrounder().ground(prompt, obs)
    assert GeometricGrounder().ground(prompt, obs) == first
    # no labels, no segmentation, another name: the same answer
    frame = dataclasses.replace(obs.frame, part_labels=None, segmentation=None,
                                instance_names=None)
    blind = dataclasses.replace(obs, frame=frame, name="")
    assert GeometricGrounder().ground(prompt, blind) == first
    # garbage labels change nothing either
    noisy = dataclasses.replace(obs.frame, part_labels=np.full_like(obs.frame.part_labels, 1))
    assert GeometricGrounder().ground(prompt, dataclasses.replace(obs, frame=noisy)) == first


def _with_cloud(obs: ObjectObservation, cloud: np.ndarray, pixels: np.ndarray
                ) -> ObjectObservation:
    return dataclasses.replace(obs, cloud_world=cloud, pixels=pixels)


def test_bad_input_raises_grounding_errors() -> None:
    obs, prompt = render(hammer(), 0.0)
    g = GeometricGrounder()
    with pytest.raises(GroundingError, match="only 0 object points"):
        g.ground(prompt, _with_cloud(obs, np.zeros((0, 3)), np.zeros((0, 2), np.int64)))
    with pytest.raises(GroundingError, match="only 5 object points"):
        g.ground(prompt, _with_cloud(obs, obs.cloud_world[:5], obs.pixels[:5]))
    nan_cloud = obs.cloud_world.copy()
    nan_cloud[:] = np.nan  # no valid depth anywhere
    with pytest.raises(GroundingError, match="valid depth"):
        g.ground(prompt, _with_cloud(obs, nan_cloud, obs.pixels))
    flat = obs.cloud_world.copy()
    flat[:, 2] = obs.support_height  # nothing stands above the table
    with pytest.raises(GroundingError, match="above the support"):
        g.ground(prompt, _with_cloud(obs, flat, obs.pixels))
    spot = np.tile(obs.cloud_world[:1], (200, 1))  # every point in one place
    with pytest.raises(GroundingError, match="footprint|degenerate"):
        g.ground(prompt, _with_cloud(obs, spot, np.tile(obs.pixels[:1], (200, 1))))
    with pytest.raises(GroundingError, match="pixels"):
        g.ground(prompt, _with_cloud(obs, obs.cloud_world, obs.pixels[:-1]))
    with pytest.raises(GroundingError, match="support height"):
        g.ground(prompt, dataclasses.replace(obs, support_height=float("nan")))


def test_nan_points_are_ignored() -> None:
    obs, prompt = render(hammer(), 0.5)
    first = GeometricGrounder().ground(prompt, obs)
    cloud = obs.cloud_world.copy()
    cloud[::50] = np.nan  # a few invalid depths
    assert GeometricGrounder().ground(prompt, _with_cloud(obs, cloud, obs.pixels)) == first


def test_options_are_checked() -> None:
    with pytest.raises(ValueError, match="k must be"):
        GeometricGrounderOptions(k=0)
    with pytest.raises(ValueError, match="grip_width"):
        GeometricGrounderOptions(grip_width_min=0.06)
    with pytest.raises(ValueError, match="part_contrast"):
        GeometricGrounderOptions(part_contrast=1.0)


_SIZES = st.floats(0.0, 1.0)


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(handle_len=st.floats(0.01, 0.20), handle_w=st.floats(0.004, 0.06),
       handle_h=st.floats(0.003, 0.05), head_len=st.floats(0.005, 0.09),
       head_w=st.floats(0.004, 0.13), head_h=st.floats(0.003, 0.06),
       yaw=st.floats(-math.pi, math.pi), dx=st.floats(-0.03, 0.03))
def test_any_handle_and_head_give_valid_cells_or_a_grounding_error(
        handle_len: float, handle_w: float, handle_h: float, head_len: float, head_w: float,
        head_h: float, yaw: float, dx: float) -> None:
    blocks = [Block((0.0, 0.0), (handle_len, handle_w, handle_h), True),
              Block((handle_len / 2 + head_len / 2, 0.0), (head_len, head_w, head_h), False)]
    obs, prompt = render(blocks, yaw, (dx, 0.0))
    try:
        cells = GeometricGrounder().ground(prompt, obs)
    except GroundingError:
        return
    assert_valid(cells, prompt)
    regions = region_masks(prompt, obs, cells)  # >= 10 points each side, or it raises
    assert not (regions.mask_human & regions.mask_robot).any()


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(handle_len=st.floats(0.08, 0.20), handle_w=st.floats(0.014, 0.040),
       head_w=st.floats(0.070, 0.120), yaw=st.floats(-math.pi, math.pi))
def test_a_long_handle_on_a_wide_head_is_the_persons(
        handle_len: float, handle_w: float, head_w: float, yaw: float) -> None:
    obs, prompt = render(hammer(handle_len, handle_w, head_w), yaw)
    human, robot = shares(obs, prompt, GeometricGrounder().ground(prompt, obs))
    assert human > 0.8 and robot > 0.8


@pytest.mark.integration
@pytest.mark.parametrize(("category", "instance", "seed"),
                         [("mug", 0, 0), ("mug", 2, 3), ("hammer", 0, 1), ("hammer", 1, 4)])
def test_simulated_scenes(category: str, instance: int, seed: int) -> None:
    from executive.config import SimConfig
    from executive.sim.platform import PyBulletPlatform
    from executive.sim.snapshot import capture_settled
    from motion.robot import RobotModel
    from perception.sim_detection import detect_by_segmentation

    platform = PyBulletPlatform(SimConfig(), category, instance, seed,
                                q_start=RobotModel().observe)
    try:
        frame = capture_settled(platform)
    finally:
        platform.close()
    obs = observe_object(frame, detect_by_segmentation(frame, category), category)
    prompt = draw_visual_prompt(frame.rgb, obs.bbox, GRID)
    cells = GeometricGrounder().ground(prompt, obs)
    assert_valid(cells, prompt)
    human, robot = shares(obs, prompt, cells)
    assert human > 0.5 and robot > 0.9
