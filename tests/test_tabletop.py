"""Depth-only tabletop segmentation: a ray-cast synthetic scene, clustering against brute force,
and one pybullet frame."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from perception.exceptions import ObjectNotFoundError
from perception.pointcloud import mask_bbox
from perception.tabletop import (
    NoTablePlaneError,
    NoValidDepthError,
    TabletopOptions,
    euclidean_clusters,
    fit_table_plane,
    mask_under_box,
    segment_tabletop,
)
from perception.types import CameraIntrinsics, RGBDFrame

K = CameraIntrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)
# the table in the camera optical frame: n . p + D = 0, n towards the camera (a pitched view)
NORMAL = np.array([0.1, -0.6, -0.8]) / np.linalg.norm([0.1, -0.6, -0.8])
OFFSET = 0.6  # m, the camera's distance to the table


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def _table_axes() -> tuple[np.ndarray, np.ndarray]:
    """Origin (where the optical axis meets the table) and rotation [e1 e2 n] of a table frame."""
    origin = np.array([0.0, 0.0, -OFFSET / NORMAL[2]])
    e1 = np.array([1.0, 0.0, 0.0]) - NORMAL[0] * NORMAL
    e1 /= np.linalg.norm(e1)
    return origin, np.column_stack([e1, np.cross(NORMAL, e1), NORMAL])


def _scene(noise: float = 0.001, invalid: float = 0.03, floating: bool = False,
           seed: int = 0) -> tuple[RGBDFrame, list[np.ndarray]]:
    """Ray-cast depth of the table with a box and a cylinder standing on it (and optionally a box
    hovering 0.2 m above it); returns the frame and each standing object's true pixels."""
    v, u = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], axis=-1)
    origin, R = _table_axes()
    o = R.T @ -origin  # camera centre in the table frame
    d = rays @ R  # ray directions in the table frame (camera z = 1 per unit t: t is the depth)
    with np.errstate(divide="ignore", invalid="ignore"):
        hits = [np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)]  # the table (c = 0)
        boxes = [((-0.12, -0.05, 0.0), (-0.04, 0.05, 0.10))]
        if floating:
            boxes.append(((0.0, 0.10, 0.20), (0.05, 0.14, 0.24)))
        for lo, hi in boxes:
            t1, t2 = (np.asarray(lo) - o) / d, (np.asarray(hi) - o) / d
            near, far = np.minimum(t1, t2).max(axis=-1), np.maximum(t1, t2).min(axis=-1)
            hits.append(np.where((far >= near) & (near > 0), near, np.inf))
        # cylinder of radius 0.04 m, 0.12 m tall, centred at (0.08, 0.0) on the table
        a0, b0, radius, top = 0.08, 0.0, 0.04, 0.12
        pa, pb = o[0] - a0, o[1] - b0
        qa = d[..., 0] ** 2 + d[..., 1] ** 2
        qb = 2 * (pa * d[..., 0] + pb * d[..., 1])
        qc = pa**2 + pb**2 - radius**2
        t_side = (-qb - np.sqrt(qb**2 - 4 * qa * qc)) / (2 * qa)
        c_side = o[2] + t_side * d[..., 2]
        side = np.where((c_side >= 0) & (c_side <= top), t_side, np.inf)
        t_cap = (top - o[2]) / d[..., 2]
        ra, rb = pa + t_cap * d[..., 0], pb + t_cap * d[..., 1]
        cap = np.where(ra**2 + rb**2 <= radius**2, t_cap, np.inf)
        hits.append(np.nan_to_num(np.minimum(side, cap), nan=np.inf))
    stack = np.stack(hits)
    depth = stack.min(axis=0)
    nearest = stack.argmin(axis=0)
    truths = [nearest == 1, nearest == len(hits) - 1]  # the standing box and the cylinder
    rng = np.random.default_rng(seed)
    depth = depth + rng.normal(0.0, noise, depth.shape)
    depth[rng.random(depth.shape) < invalid] = 0.0
    depth[rng.random(depth.shape) < invalid] = np.nan
    frame = RGBDFrame(rgb=np.zeros((K.height, K.width, 3), np.uint8),
                      depth=depth.astype(np.float32), intrinsics=K, T_world_camera=np.eye(4),
                      stamp=0.0)
    return frame, truths


def test_synthetic_scene_is_what_the_tests_assume() -> None:
    _, (box, cyl) = _scene()
    assert box.sum() > 1000 and cyl.sum() > 1000 and not (box & cyl).any()


def test_plane_fit_recovers_the_tilted_table() -> None:
    rng = np.random.default_rng(1)
    origin, R = _table_axes()
    ab = rng.uniform(-0.3, 0.3, (3000, 2))
    table = origin + ab @ R[:, :2].T + rng.normal(0, 0.002, (3000, 1)) * NORMAL
    clutter = rng.uniform(-0.3, 0.3, (1000, 3)) + [0.0, 0.0, 0.6]  # off-plane outliers
    pts = np.vstack([table, clutter])
    normal, offset = fit_table_plane(pts, TabletopOptions(), np.random.default_rng(0))
    assert np.degrees(np.arccos(np.clip(normal @ NORMAL, -1, 1))) < 0.5
    assert offset == pytest.approx(OFFSET, abs=0.002)
    # the orientation follows `up` when given
    normal_up, offset_up = fit_table_plane(pts, TabletopOptions(), up=-NORMAL)
    assert np.allclose(normal_up, -normal, atol=1e-3)
    assert offset_up == pytest.approx(-offset, abs=1e-3)


def test_plane_fit_on_a_depth_frame() -> None:
    frame, _ = _scene()
    from perception.pointcloud import backproject

    pts, _ = backproject(frame.depth, K.K)
    normal, offset = fit_table_plane(pts, TabletopOptions())
    assert np.degrees(np.arccos(np.clip(normal @ NORMAL, -1, 1))) < 0.5
    assert offset == pytest.approx(OFFSET, abs=0.003)


def test_plane_fit_failures() -> None:
    rng = np.random.default_rng(2)
    with pytest.raises(NoTablePlaneError, match="no table"):
        fit_table_plane(rng.uniform(-1, 1, (2000, 3)), TabletopOptions())
    line = np.outer(np.linspace(0, 1, 50), [1.0, 2.0, 3.0])
    with pytest.raises(NoTablePlaneError, match="collinear"):
        fit_table_plane(line, TabletopOptions())
    with pytest.raises(ValueError, match="at least 3"):
        fit_table_plane(np.zeros((2, 3)), TabletopOptions())
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        fit_table_plane(np.zeros((10, 2)), TabletopOptions())
    with pytest.raises(ValueError, match="NaN"):
        fit_table_plane(np.full((10, 3), np.nan), TabletopOptions())


def test_two_objects_are_found_as_separate_masks() -> None:
    frame, (box, cyl) = _scene()
    masks = segment_tabletop(frame, TabletopOptions())
    assert len(masks) == 2
    assert masks[0].sum() >= masks[1].sum()
    assert all(m.shape == frame.depth.shape and m.dtype == np.bool_ for m in masks)
    valid = np.isfinite(frame.depth) & (frame.depth > 0)
    for truth in (box, cyl):
        best = max(masks, key=lambda m, t=truth: _iou(m, t))
        assert _iou(best, truth & valid) > 0.9
    assert not (masks[0] & masks[1]).any()


def test_mask_under_box_picks_the_object_in_the_box() -> None:
    frame, (box, cyl) = _scene()
    masks = segment_tabletop(frame, TabletopOptions())
    for truth in (box, cyl):
        c0, r0, c1, r1 = mask_bbox(truth)
        # a loose box, as a detector gives, still picks the object it holds
        chosen = mask_under_box(masks, (c0 - 5, r0 - 5, c1 + 5, r1 + 5))
        assert _iou(chosen, truth) > 0.85
    with pytest.raises(ObjectNotFoundError, match="inside the box"):
        mask_under_box(masks, (0, 0, 10, 10))
    with pytest.raises(ObjectNotFoundError):
        mask_under_box([], (0, 0, 10, 10))
    with pytest.raises(ValueError, match="empty"):
        mask_under_box(masks, (10, 10, 10, 20))


def test_mask_under_box_prefers_the_object_filling_the_box() -> None:
    big = np.zeros((50, 50), bool)
    big[10:40, 10:40] = True
    fragment = np.zeros((50, 50), bool)
    fragment[20:22, 20:22] = True  # wholly inside the box, but fills little of it
    assert mask_under_box([fragment, big], (12, 12, 38, 38)) is big


def test_floating_clusters_are_dropped_on_request() -> None:
    frame, _ = _scene(floating=True)
    assert len(segment_tabletop(frame, TabletopOptions(max_base_height=0.04))) == 2
    assert len(segment_tabletop(frame, TabletopOptions())) == 3  # kept by default


def test_a_clear_table_has_no_objects() -> None:
    frame, _ = _scene()
    v, u = np.mgrid[0:K.height, 0:K.width]
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], axis=-1)
    table = (-OFFSET / (rays @ NORMAL)).astype(np.float32)
    assert segment_tabletop(replace(frame, depth=table)) == []


def test_bad_frames_raise_typed_errors() -> None:
    frame, _ = _scene()
    with pytest.raises(NoValidDepthError, match="valid depth"):
        segment_tabletop(replace(frame, depth=np.zeros_like(frame.depth)))
    nan = np.full_like(frame.depth, np.nan)
    with pytest.raises(NoValidDepthError):
        segment_tabletop(replace(frame, depth=nan))
    with pytest.raises(NoValidDepthError, match="between 0.2 and 0.3 m"):
        segment_tabletop(frame, TabletopOptions(max_depth=0.3))
    with pytest.raises(ValueError, match="intrinsics"):
        segment_tabletop(replace(frame, depth=frame.depth[:100]))
    with pytest.raises(ValueError, match="min_height"):
        TabletopOptions(min_height=0.6)
    with pytest.raises(ValueError, match="stride"):
        TabletopOptions(stride=0)


def _brute_force_components(points: np.ndarray, tol: float) -> set[frozenset[int]]:
    d2 = ((points[:, None, :] - points[None, :, :]) ** 2).sum(axis=-1)
    _, labels = connected_components(d2 <= tol**2, directed=False)
    return {frozenset(np.flatnonzero(labels == i).tolist()) for i in np.unique(labels)}


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(*[st.integers(0, 6)] * 3), min_size=0, max_size=40),
    st.sampled_from([1.0, 2.0, 3.0, 5.0]),
    st.integers(1, 4),
)
def test_clusters_match_brute_force(coords: list, squared: float, min_points: int) -> None:
    # integer coordinates: squared distances are integers, so a tolerance between two of them
    # leaves no pair on the boundary
    points = np.asarray(coords, dtype=float).reshape(-1, 3) * 0.01
    tol = np.sqrt(squared + 0.5) * 0.01
    got = euclidean_clusters(points, tol, min_points)
    assert all(c.dtype == np.int64 for c in got)
    sizes = [len(c) for c in got]
    assert sizes == sorted(sizes, reverse=True)
    expected = {c for c in _brute_force_components(points, tol) if len(c) >= min_points} \
        if len(points) else set()
    assert {frozenset(c.tolist()) for c in got} == expected


def test_cluster_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="tolerance"):
        euclidean_clusters(np.zeros((3, 3)), 0.0, 1)
    with pytest.raises(ValueError, match="min_points"):
        euclidean_clusters(np.zeros((3, 3)), 0.1, 0)
    assert euclidean_clusters(np.zeros((0, 3)), 0.1, 1) == []


@pytest.mark.integration
@pytest.mark.parametrize("name", ["mug", "spoon"])  # a tall object; a flat one with a step
def test_pybullet_frame_depth_only_matches_the_instance_mask(name: str) -> None:
    from executive.config import SimConfig
    from executive.sim.platform import PyBulletPlatform
    from executive.sim.snapshot import capture_settled
    from motion.robot import RobotModel
    from perception.sim_detection import detect_by_segmentation

    platform = PyBulletPlatform(SimConfig(), name, 0, 0, q_start=RobotModel().observe)
    try:
        frame = capture_settled(platform)
    finally:
        platform.close()
    truth = detect_by_segmentation(frame, name)
    depth_only = replace(frame, segmentation=None, instance_names=None, part_labels=None)
    masks = segment_tabletop(depth_only, TabletopOptions())
    chosen = mask_under_box(masks, mask_bbox(truth))
    assert _iou(chosen, truth) > 0.8
