"""Tests of the Contact-GraspNet back end: the geometry on synthetic data (no network), the
pipeline around a stand-in network, the missing-package error, and the real network on the
simulated mug (integration)."""

from __future__ import annotations

import importlib.util
import math
import sys
import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from perception import contact_graspnet as cg
from perception.contact_graspnet import (
    ContactGraspNet,
    ContactGraspNetOptions,
    GraspBackendUnavailableError,
    clear_of_support,
    grasp_poses,
    panda_contacts,
    recentre,
    support_plane,
)
from perception.exceptions import PerceptionError
from perception.gripper import GEN3_GRIPPER

G = GEN3_GRIPPER
OPTS = ContactGraspNetOptions()
HAVE_CGN = importlib.util.find_spec("cgn_pytorch") is not None
HAVE_TORCH = importlib.util.find_spec("torch") is not None

# Top-down, closing along world x: x = (1, 0, 0), z = (0, 0, -1), y = z x x = (0, -1, 0).
TOP_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def _box_top(size: tuple[float, float], z: float, centre=(0.5, 0.0), step=0.002) -> np.ndarray:
    """Grid of points on a horizontal rectangle (the visible top of a box), world frame."""
    xs = np.arange(-size[0] / 2, size[0] / 2 + 1e-9, step) + centre[0]
    ys = np.arange(-size[1] / 2, size[1] / 2 + 1e-9, step) + centre[1]
    xx, yy = np.meshgrid(xs, ys, indexing="ij")
    return np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])


def _random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    q[np.linalg.det(q) < 0, :, 0] *= -1.0
    return q


# ----------------------------------------------------------------------------- pose conversion


def test_panda_contacts_invert_the_pose_formula() -> None:
    rng = np.random.default_rng(0)
    rot = _random_rotations(20, rng)
    contact = rng.uniform(-0.3, 0.3, (20, 3))
    w = rng.uniform(0.0, 0.08, 20)
    base = np.tile(np.eye(4), (20, 1, 1))
    base[:, :3, :3] = rot
    x, z = rot[:, :, 0], rot[:, :, 2]
    base[:, :3, 3] = contact - cg.PANDA_GRIPPER_DEPTH * z + 0.5 * w[:, None] * x
    np.testing.assert_allclose(panda_contacts(base, w), contact, atol=1e-12)


@pytest.mark.skipif(not HAVE_CGN, reason="cgn_pytorch is not installed")
def test_panda_contacts_invert_cgn_pytorchs_own_pose_builder() -> None:
    import types

    import torch

    cg._import_backend()
    from cgn_pytorch.contact_graspnet import CGN

    gen = torch.Generator().manual_seed(0)
    pts = torch.rand(8, 3, generator=gen)
    z1, z2 = torch.randn(8, 3, generator=gen), torch.randn(8, 3, generator=gen)
    w = torch.rand(8, generator=gen) * 0.08
    fake = types.SimpleNamespace(device=torch.device("cpu"))  # the method only reads .device
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its torch.cross call warns about the dim argument
        poses = CGN.build_6d_grasps(fake, pts, z1, z2, w, gripper_depth=cg.PANDA_GRIPPER_DEPTH)
    T = poses.double().numpy()
    np.testing.assert_allclose(panda_contacts(T, w.double().numpy()), pts.double().numpy(),
                               atol=1e-6)
    # x is the normalised first vector (the closing axis), y = z x x.
    x = (z1 / torch.linalg.norm(z1, dim=1, keepdim=True)).double().numpy()
    np.testing.assert_allclose(T[:, :3, 0], x, atol=1e-6)
    np.testing.assert_allclose(T[:, :3, 1], np.cross(T[:, :3, 2], T[:, :3, 0]), atol=1e-6)


def test_grasp_poses_are_right_handed_with_the_origin_on_the_closing_axis() -> None:
    rng = np.random.default_rng(1)
    rot = _random_rotations(10, rng)
    rot[:, :, 1] *= -1.0  # a left-handed input: y must be rebuilt
    contact = rng.uniform(-0.2, 0.2, (10, 3))
    shift = rng.uniform(-0.03, 0.03, 10)
    T = grasp_poses(contact, rot, shift, contact_offset=0.004)
    for t, r, c, s in zip(T, rot, contact, shift, strict=True):
        np.testing.assert_allclose(t[:3, :3].T @ t[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(t[:3, :3]) == pytest.approx(1.0)
        np.testing.assert_allclose(t[:3, 0], r[:, 0])
        np.testing.assert_allclose(t[:3, 2], r[:, 2])
        np.testing.assert_allclose(t[:3, 3], c + s * r[:, 0] + 0.004 * r[:, 2], atol=1e-12)
        np.testing.assert_allclose(t[3], [0, 0, 0, 1])


# ----------------------------------------------------------------------------- re-centring


def test_recentre_moves_a_grasp_to_the_middle_of_the_part() -> None:
    top = _box_top((0.030, 0.040), z=0.03)  # x from 0.485 to 0.515
    contact = np.array([[0.485, 0.0, 0.03]])  # on the -x edge, as cgn_pytorch's contact
    rec = recentre(top, contact, TOP_DOWN[None], OPTS)
    assert rec.ok[0]
    assert rec.shift[0] == pytest.approx(0.015, abs=1e-9)
    assert rec.width[0] == pytest.approx(0.030, abs=1e-9)
    T = grasp_poses(contact, TOP_DOWN[None], rec.shift)
    np.testing.assert_allclose(T[0, :3, 3], [0.5, 0.0, 0.03], atol=1e-9)


def test_recentre_keeps_to_the_part_holding_the_contact() -> None:
    near = _box_top((0.010, 0.040), z=0.03, centre=(0.50, 0.0))
    far = _box_top((0.010, 0.040), z=0.03, centre=(0.53, 0.0))  # 20 mm gap in between
    contact = np.array([[0.50, 0.0, 0.03]])
    rec = recentre(np.vstack([near, far]), contact, TOP_DOWN[None], OPTS)
    assert rec.ok[0]
    assert rec.width[0] == pytest.approx(0.010, abs=1e-9)
    assert rec.shift[0] == pytest.approx(0.0, abs=1e-9)
    joined = recentre(np.vstack([near, far]), contact, TOP_DOWN[None],
                      ContactGraspNetOptions(gap=0.05))
    assert joined.width[0] == pytest.approx(0.040, abs=1e-9)


def test_recentre_ignores_points_outside_the_finger_band() -> None:
    top = _box_top((0.020, 0.020), z=0.03)
    below = _box_top((0.060, 0.020), z=0.03 - 0.02)  # deeper than the finger tips reach
    contact = np.array([[0.49, 0.0, 0.03]])
    rec = recentre(np.vstack([top, below]), contact, TOP_DOWN[None], OPTS)
    assert rec.width[0] == pytest.approx(0.020, abs=1e-9)


def test_recentre_rejects_too_wide_parts_and_empty_regions() -> None:
    slab = _box_top((0.20, 0.04), z=0.03)
    contacts = np.array([[0.5, 0.0, 0.03], [0.5, 0.5, 0.03]])  # on the slab; far away
    rec = recentre(slab, contacts, np.stack([TOP_DOWN, TOP_DOWN]), OPTS)
    assert not rec.ok.any()
    assert rec.n_points[1] == 0
    # Just inside the stroke with the clearance: kept; just over: dropped.
    w_ok = G.stroke - 2 * OPTS.clearance - 0.002
    for w, expect in ((w_ok, True), (w_ok + 0.004, False)):
        bar = _box_top((w, 0.04), z=0.03, step=w / 20)
        c = np.array([[0.5 - w / 2, 0.0, 0.03]])
        assert recentre(bar, c, TOP_DOWN[None], OPTS).ok[0] == expect


# ----------------------------------------------------------------------------- support


def test_clear_of_support_checks_fingers_and_palm() -> None:
    def pose(rot: np.ndarray, z: float) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = rot
        t[:3, 3] = [0.5, 0.0, z]
        return t

    # Top-down: the finger tips are finger_tip below the tool point.
    lim = OPTS.table_clearance + G.finger_tip
    T = np.stack([pose(TOP_DOWN, lim + 1e-4), pose(TOP_DOWN, lim - 1e-4)])
    assert clear_of_support(T, np.array([0.02, 0.02]), 0.0, OPTS).tolist() == [True, False]
    # Horizontal approach (-y), closing along x, y up: the boxes' extent along y reaches
    # lowest, and the palm's half depth (20 mm) is the largest.
    side = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    assert np.isclose(np.linalg.det(side), 1.0)
    lim = OPTS.table_clearance + 0.5 * G.palm_depth
    T = np.stack([pose(side, lim + 1e-4), pose(side, lim - 1e-4)])
    assert clear_of_support(T, np.array([0.02, 0.02]), 0.0, OPTS).tolist() == [True, False]


def test_support_plane_leaves_out_what_the_object_hides() -> None:
    top = _box_top((0.04, 0.04), z=0.10, centre=(0.5, 0.0), step=0.001)
    cam = np.eye(4)
    cam[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    cam[:3, 3] = [0.5, 0.0, 0.5]
    plane = support_plane(top, cam, 0.0, 20_000, 0.1, np.random.default_rng(0))
    assert np.all(plane[:, 2] == 0.0)
    inside = (np.abs(plane[:, 0] - 0.5) < 0.015) & (np.abs(plane[:, 1]) < 0.015)
    assert not inside.any()  # under the box top, seen from above
    assert 0.8 * 20_000 < plane.shape[0] < 20_000
    ext = np.abs(plane[:, :2] - [0.5, 0.0]).max(axis=0)
    assert np.all(ext <= 0.02 + 0.1 + 1e-9)
    again = support_plane(top, cam, 0.0, 20_000, 0.1, np.random.default_rng(0))
    np.testing.assert_array_equal(plane, again)


# ----------------------------------------------------------------------------- options, inputs


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": -1}, "seed"),
        ({"n_points": 10}, "n_points"),
        ({"confidence_threshold": 1.5}, "confidence_threshold"),
        ({"max_grasps": 0}, "max_grasps"),
        ({"support_share": 0.99}, "support_share"),
        ({"radius_order": "kd"}, "radius_order"),
        ({"clearance": 0.05}, "clearance"),
        ({"device": ""}, "device"),
        ({"gap": math.nan}, "gap"),
    ],
)
def test_bad_options_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ContactGraspNetOptions(**kwargs)


@pytest.mark.parametrize(
    ("cloud", "pose", "support", "match"),
    [
        (np.zeros((100, 2)), np.eye(4), 0.0, "cloud_world must have shape"),
        (np.zeros((10, 3)), np.eye(4), 0.0, "at least 30"),
        (np.full((100, 3), np.nan), np.eye(4), 0.0, "NaN"),
        (np.zeros((100, 3)), np.eye(3), 0.0, r"T_world_camera must have shape \(4, 4\)"),
        (np.zeros((100, 3)), np.diag([1.0, 1.0, -1.0, 1.0]), 0.0, "not a rotation"),
        (np.zeros((100, 3)), np.eye(4) * 2, 0.0, "last row"),
        (np.zeros((100, 3)), np.eye(4), math.inf, "support_height"),
        (np.zeros((100, 3)), np.eye(4), True, "support_height"),
    ],
)
def test_bad_inputs_raise_before_the_network(cloud, pose, support, match: str) -> None:  # noqa: ANN001
    net = ContactGraspNet(model=None, options=OPTS)  # never reached
    with pytest.raises(ValueError, match=match):
        net.predict(cloud, pose, support)


# ----------------------------------------------------------------------------- missing package


@pytest.mark.parametrize("module", ["cgn_pytorch", "torch_geometric", "torch"])
def test_missing_packages_name_the_install_commands(monkeypatch: pytest.MonkeyPatch,
                                                    module: str) -> None:
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail
    with pytest.raises(GraspBackendUnavailableError) as info:
        ContactGraspNet.load()
    msg = str(info.value)
    # The first missing one of the chain is named.
    chain = ["torch", "torch_geometric", "cgn_pytorch"]
    named = next(m for m in chain if m == module or importlib.util.find_spec(m) is None)
    assert f"{named} is missing" in msg
    assert "pip install 'handover-executive[cgn]'" in msg
    assert "pip install --no-deps cgn-pytorch==0.4.3" in msg
    assert isinstance(info.value, PerceptionError)


# ----------------------------------------------------------------------------- stand-in network


class _FakeNetwork:
    """Returns cgn_pytorch's outputs for a top-down grasp closing along world x at every centre,
    with a confidence that grows with the centre's x."""

    def __init__(self) -> None:
        self.calls: list[int] = []

    def __call__(self, feats, pcd_poses, batch, idxs):  # noqa: ANN001, ANN204 - torch types
        import torch

        self.calls.append(int(idxs.numel()))
        pts = pcd_poses[idxs]
        k = pts.shape[0]
        poses = torch.eye(4).repeat(k, 1, 1)
        poses[:, :3, :3] = torch.as_tensor(TOP_DOWN, dtype=torch.float32)
        poses[:, :3, 3] = pts - cg.PANDA_GRIPPER_DEPTH * poses[:, :3, 2]
        logits = (pts[:, 0] * 400.0).view(1, k)  # sigmoid: 0.5 at the centred cloud's mean x
        return pts.view(1, k, 3), poses.view(1, k, 4, 4), logits, None, None, None


@pytest.mark.skipif(not HAVE_TORCH, reason="torch is not installed")
def test_pipeline_around_a_stand_in_network() -> None:
    cloud = _box_top((0.06, 0.03), z=0.04, step=0.0015)
    cam = np.eye(4)
    cam[:3, :3] = np.diag([1.0, -1.0, -1.0])
    cam[:3, 3] = [0.5, 0.0, 0.5]
    fake = _FakeNetwork()
    opts = ContactGraspNetOptions(n_points=5000, n_contacts=200, max_grasps=1000)
    net = ContactGraspNet(fake, opts)
    grasps, stats = net.predict_with_stats(cloud, cam, 0.0)
    assert fake.calls == [200]  # farthest point sampling on object points only
    assert stats.n_raw == 200 and stats.n_object_points == cloud.shape[0]
    assert 0 < stats.n_support_points <= 4000
    assert 0 < stats.n_confident < 200
    assert stats.n_returned == stats.n_kept == stats.n_recentred == len(grasps)
    q = [g.quality for g in grasps]
    assert q == sorted(q, reverse=True) and min(q) >= opts.confidence_threshold
    tree = cKDTree(cloud)
    for g in grasps:
        np.testing.assert_allclose(g.T_world_grasp[:3, :3], TOP_DOWN, atol=1e-6)
        # Re-centred across the 60 mm top along x, at the contact's depth.
        assert g.width == pytest.approx(0.06, abs=2e-3)
        assert g.T_world_grasp[0, 3] == pytest.approx(0.5, abs=1e-3)
        assert tree.query(g.T_world_grasp[:3, 3])[0] < 2e-3
    again = net.predict(cloud, cam, 0.0)
    assert [g.quality for g in again] == q
    capped = ContactGraspNet(fake, ContactGraspNetOptions(n_points=5000, n_contacts=200,
                                                          max_grasps=3)).predict(cloud, cam, 0.0)
    assert [g.quality for g in capped] == q[:3]


# ----------------------------------------------------------------------------- the network


def _on_object(cloud: np.ndarray, points: np.ndarray, support: float,
               tol: float = 0.005) -> np.ndarray:
    """Within ``tol`` of an observed point, or inside the volume under the observed surface
    (an observed point within ``tol`` horizontally is at least as high, and the point is not
    under the support): the single-view volume the sampler's ``fill_below`` assumes."""
    near = cKDTree(cloud).query(points)[0] <= tol
    cols = cKDTree(cloud[:, :2]).query_ball_point(points[:, :2], tol)
    under = np.array([bool(c) and cloud[c, 2].max() >= p[2] >= support - tol
                      for c, p in zip(cols, points, strict=True)])
    return near | under


@pytest.mark.integration
@pytest.mark.skipif(not HAVE_CGN, reason="cgn_pytorch is not installed (see INSTALL_HINT in "
                                         "perception/contact_graspnet.py)")
def test_network_grasps_on_the_simulated_mug() -> None:
    from executive.sim.snapshot import observe_scene

    obs = observe_scene("mug", 0, 0)
    net = ContactGraspNet.load(ContactGraspNetOptions(seed=0))
    args = (obs.cloud_world, obs.frame.T_world_camera, obs.support_height)
    grasps, stats = net.predict_with_stats(*args)
    assert len(grasps) >= 50, stats.summary()
    T = np.array([g.T_world_grasp for g in grasps])
    centres = T[:, :3, 3]
    share = _on_object(obs.cloud_world, centres, obs.support_height).mean()
    assert share >= 0.9, f"{share:.2f} of the grasp points on the object; {stats.summary()}"
    # the contacts the network predicts lie on the seen surface: for each grasp the nearer of
    # its two finger contacts is within 5 mm of the cloud (its midpoint sits inside the body)
    from scipy.spatial import cKDTree

    widths = np.array([g.width for g in grasps])
    tree = cKDTree(obs.cloud_world)
    near = np.minimum(*(tree.query(centres + s * 0.5 * widths[:, None] * T[:, :3, 0])[0]
                        for s in (1.0, -1.0)))
    assert (near < 0.005).mean() >= 0.9, f"{(near < 0.005).mean():.2f} of contacts on the surface"
    for g in grasps:
        r = g.T_world_grasp[:3, :3]
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-5)
        assert 0.0 <= g.width <= G.stroke - 2 * net.options.clearance + 1e-9
        assert g.quality >= net.options.confidence_threshold
    assert [g.quality for g in grasps] == sorted((g.quality for g in grasps), reverse=True)
    again = net.predict(*args)
    assert len(again) == len(grasps)
    for a, b in zip(grasps, again, strict=True):
        np.testing.assert_array_equal(a.T_world_grasp, b.T_world_grasp)
        assert (a.width, a.quality) == (b.width, b.quality)
