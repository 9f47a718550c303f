import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.exceptions import ObjectNotFoundError
from perception.pointcloud import (
    backproject,
    mask_bbox,
    nearest_distance,
    observe_object,
    transform_points,
)
from perception.types import CameraIntrinsics, RGBDFrame

K = CameraIntrinsics(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480)


def _frame(depth: np.ndarray, T: np.ndarray | None = None) -> RGBDFrame:
    return RGBDFrame(rgb=np.zeros((*depth.shape, 3), np.uint8), depth=depth.astype(np.float32),
                     intrinsics=K, T_world_camera=np.eye(4) if T is None else T, stamp=0.0)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.1, 3.0), st.integers(0, 639), st.integers(0, 479))
def test_backproject_reprojects_to_the_same_pixel(z: float, u: int, v: int) -> None:
    depth = np.zeros((480, 640))
    depth[v, u] = z
    pts, pix = backproject(depth, K.K)
    assert pts.shape == (1, 3) and tuple(pix[0]) == (v, u)
    proj = K.K @ pts[0]
    assert np.allclose(proj[:2] / proj[2], [u, v], atol=1e-9)
    assert pts[0, 2] == pytest.approx(z, rel=1e-6)


def test_invalid_depth_is_dropped() -> None:
    depth = np.full((480, 640), np.nan)
    depth[10, 10] = 0.0
    depth[20, 20] = 1.0
    pts, _ = backproject(depth, K.K)
    assert len(pts) == 1


def test_transform_points_matches_homogeneous() -> None:
    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * np.sign(
        np.linalg.det(np.linalg.qr(rng.normal(size=(3, 3)))[0]))
    T[:3, 3] = [0.1, -0.2, 0.3]
    pts = rng.normal(size=(10, 3))
    homo = (T @ np.c_[pts, np.ones(10)].T).T[:, :3]
    assert np.allclose(transform_points(T, pts), homo)


def test_observe_object_cloud_box_and_support() -> None:
    # a camera 0.5 m above a table at z=0 looking straight down; an object 5 cm tall in the middle
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.0, 0.0, 0.5]
    depth = np.full((480, 640), 0.5)
    mask = np.zeros((480, 640), bool)
    mask[200:280, 300:340] = True
    depth[mask] = 0.45
    obs = observe_object(_frame(depth, T), mask, "box")
    assert obs.bbox == (300, 200, 340, 280)
    assert np.allclose(obs.cloud_world[:, 2], 0.05, atol=1e-6)
    assert obs.support_height == pytest.approx(0.0, abs=1e-6)


def test_empty_mask_and_missing_depth_raise() -> None:
    depth = np.zeros((480, 640))
    mask = np.zeros((480, 640), bool)
    with pytest.raises(ObjectNotFoundError, match="no pixels"):
        observe_object(_frame(depth), mask, "mug")
    mask[0:5, 0:5] = True
    with pytest.raises(ObjectNotFoundError, match="valid depth"):
        observe_object(_frame(depth), mask, "mug")
    with pytest.raises(ObjectNotFoundError):
        mask_bbox(np.zeros((4, 4), bool))


def test_nearest_distance_is_to_the_closest_point_and_inf_without_points() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.5, 0.0]])
    assert nearest_distance(pts, [0.25, 0.0, 0.0]) == pytest.approx(0.05)
    assert nearest_distance(pts, [0.0, 0.0, 0.2]) == pytest.approx(0.2)
    assert nearest_distance(np.zeros((0, 3)), [0.0, 0.0, 0.0]) == float("inf")


def test_a_second_views_completion_joins_the_model_of_the_extent_only() -> None:
    # the first view saw half of a bar, the second the rest: the model (and the filled cloud
    # the held object is built from) spans both; the first view's own cloud is untouched
    from motion.collision import CollisionScene
    from motion.planning_scene import TARGET, populate_scene
    from motion.robot import RobotModel
    from perception.pointcloud import filled_object_cloud
    from perception.types import CameraIntrinsics, ObjectObservation, RGBDFrame

    K = CameraIntrinsics(fx=600.0, fy=600.0, cx=80.0, cy=60.0, width=160, height=120)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    T[:3, 3] = [0.5, 0.0, 0.6]
    frame = RGBDFrame(np.zeros((120, 160, 3), np.uint8), np.zeros((120, 160), np.float32), K,
                      T, 0.0)
    xs = np.linspace(0.40, 0.50, 11)
    seen = np.column_stack([xs, np.zeros(11), np.full(11, 0.02)])
    rest = seen + [0.10, 0.0, 0.0]
    first = ObjectObservation("bar", np.zeros((120, 160), bool), (0, 10, 60, 20), seen,
                              np.zeros((11, 2), np.int64), 0.0, frame)
    assert first.model_cloud_world is first.cloud_world
    done = ObjectObservation("bar", first.mask, first.bbox, seen, first.pixels, 0.0, frame,
                             completion_world=rest)
    np.testing.assert_allclose(done.model_cloud_world, np.vstack([seen, rest]))
    filled = filled_object_cloud(done)
    assert filled[:, 0].max() == pytest.approx(0.60) and filled[:, 2].min() == 0.0
    model = RobotModel()
    scene = CollisionScene(model)
    populate_scene(scene, done, model.observe)
    assert scene._clouds[TARGET][:, 0].max() > 0.58
    populate_scene(scene, first, model.observe)
    assert scene._clouds[TARGET][:, 0].max() < 0.52
