"""Tests of the single-view grasp sampler on synthetic clouds (no pybullet)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perception.exceptions import NoGraspError
from perception.grasp_sampling import (
    SamplerOptions,
    estimate_normals,
    sample_grasps,
    sample_grasps_with_stats,
    voxel_downsample,
)
from perception.gripper import GEN3_GRIPPER
from perception.types import Grasp

G = GEN3_GRIPPER
OPTS = SamplerOptions()
CENTRE = np.array([0.5, 0.0, 0.0])  # object footprint centre on the table (z = 0)
CAM_FRONT = CENTRE + np.array([0.0, -0.25, 0.45])  # above and in front (-y) of the object


# ----------------------------------------------------------------------------- synthetic views


def _grid(u: float, v: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    a = np.arange(-u / 2 + step / 2, u / 2, step)
    b = np.arange(-v / 2 + step / 2, v / 2, step)
    aa, bb = np.meshgrid(a, b, indexing="ij")
    return aa.ravel(), bb.ravel()


def _yaw(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def box_surface(size, centre, yaw=0.0, step=0.0015):
    """Dense samples and outward normals of a box's six faces (world frame)."""
    sx, sy, sz = size
    pts, nrm = [], []
    for axis, (du, dv) in enumerate([(sy, sz), (sx, sz), (sx, sy)]):
        u, v = _grid(du, dv, step)
        others = [k for k in range(3) if k != axis]
        for sign in (-1.0, 1.0):
            p = np.zeros((u.size, 3))
            p[:, others[0]], p[:, others[1]] = u, v
            p[:, axis] = sign * size[axis] / 2
            n = np.zeros_like(p)
            n[:, axis] = sign
            pts.append(p)
            nrm.append(n)
    r = _yaw(yaw)
    return np.vstack(pts) @ r.T + centre, np.vstack(nrm) @ r.T


def mug_surface(r_out=0.035, wall=0.004, height=0.09, bottom=0.005, centre=CENTRE, step=0.0015):
    """Open-top hollow cylinder standing on the table."""
    r_in = r_out - wall
    pts, nrm = [], []
    for r, sign in ((r_out, 1.0), (r_in, -1.0)):
        n_t = int(2 * math.pi * r / step)
        t = np.linspace(0, 2 * math.pi, n_t, endpoint=False)
        z0 = 0.0 if sign > 0 else bottom
        zs = np.arange(z0 + step / 2, height, step)
        tt, zz = np.meshgrid(t, zs, indexing="ij")
        tt, zz = tt.ravel(), zz.ravel()
        d = np.stack([np.cos(tt), np.sin(tt), np.zeros_like(tt)], axis=1)
        pts.append(np.stack([r * d[:, 0], r * d[:, 1], zz], axis=1))
        nrm.append(sign * d)
    for z, r0, r1, nz in ((height, r_in, r_out, 1.0), (bottom, 0.0, r_in, 1.0)):
        u, v = _grid(2 * r1, 2 * r1, step)
        rr = np.hypot(u, v)
        keep = (rr >= r0) & (rr <= r1)
        pts.append(np.stack([u[keep], v[keep], np.full(keep.sum(), z)], axis=1))
        nrm.append(np.tile([0.0, 0.0, nz], (keep.sum(), 1)))
    return np.vstack(pts) + centre, np.vstack(nrm)


def render(points, normals, cam, bin_rad=0.006, tol=0.004):
    """What a camera at ``cam`` sees: back-face culling plus a coarse spherical z-buffer."""
    ray = points - cam
    rng_ = np.linalg.norm(ray, axis=1)
    front = np.einsum("ij,ij->i", normals, -ray) > 1e-9
    points, ray, rng_ = points[front], ray[front], rng_[front]
    d = ray / rng_[:, None]
    az = np.arctan2(d[:, 1], d[:, 0])
    el = np.arcsin(np.clip(d[:, 2], -1, 1))
    key = np.floor(az / bin_rad).astype(np.int64) * 100_000 + np.floor(el / bin_rad).astype(
        np.int64)
    _, inv = np.unique(key, return_inverse=True)
    nearest = np.full(inv.max() + 1, np.inf)
    np.minimum.at(nearest, inv, rng_)
    return points[rng_ <= nearest[inv] + tol]


def box_view(size, centre_xy=(0.5, 0.0), yaw=0.0, z0=0.0, cam=CAM_FRONT):
    centre = np.array([centre_xy[0], centre_xy[1], z0 + size[2] / 2])
    p, n = box_surface(size, centre, yaw)
    return render(p, n, cam), centre


# ----------------------------------------------------------------------------- checks


def finger_and_palm_boxes(g: Grasp, clearance=OPTS.clearance, palm_len=OPTS.palm_check_depth):
    """Corner-defined boxes (lo, hi) of the two fingers and the palm in the grasp frame."""
    inner = g.width / 2 + clearance
    outer = inner + G.finger_thickness
    hw, pz, tip = G.finger_width / 2, G.palm_z, G.finger_tip
    return [
        (np.array([inner, -hw, pz]), np.array([outer, hw, tip])),
        (np.array([-outer, -hw, pz]), np.array([-inner, hw, tip])),
        (np.array([-G.palm_width / 2, -G.palm_depth / 2, pz - palm_len]),
         np.array([G.palm_width / 2, G.palm_depth / 2, pz])),
    ]


def box_samples_world(g: Grasp, lo, hi, n=6):
    axes = [np.linspace(lo[k], hi[k], n) for k in range(3)]
    local = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    t = g.T_world_grasp
    return local @ t[:3, :3].T + t[:3, 3]


def check_grasp_invariants(grasps, support_z=0.0, opts=OPTS):
    assert grasps, "expected grasps"
    q = [g.quality for g in grasps]
    assert q == sorted(q, reverse=True)
    assert len(grasps) <= opts.max_grasps
    cos_cone = math.cos(math.radians(opts.approach_cone_deg))
    for g in grasps:
        t = g.T_world_grasp
        r = t[:3, :3]
        assert t.shape == (4, 4) and np.allclose(t[3], [0, 0, 0, 1])
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-9)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
        assert np.allclose(np.cross(r[:, 2], r[:, 0]), r[:, 1], atol=1e-9)  # y = z x x
        assert 0.0 <= g.width and g.width + 2 * opts.clearance <= G.stroke + 1e-9
        assert 0.0 <= g.quality <= 1.0
        assert r[:, 2] @ [0, 0, -1] >= cos_cone - 1e-9
        for lo, hi in finger_and_palm_boxes(g, opts.clearance, opts.palm_check_depth):
            corners = box_samples_world(g, lo, hi, n=2)
            assert corners[:, 2].min() >= support_z + opts.table_clearance - 1e-9


def inside_box(points, size, centre, yaw=0.0, margin=0.0):
    local = (points - centre) @ _yaw(yaw)
    return np.all(np.abs(local) < np.asarray(size) / 2 - margin, axis=1)


def assert_no_penetration_of_box(grasps, size, centre, yaw=0.0, margin=0.002):
    """No finger or palm sample lies inside the true (fully known) solid box."""
    for g in grasps:
        for lo, hi in finger_and_palm_boxes(g):
            pts = box_samples_world(g, lo, hi)
            assert not inside_box(pts, size, centre, yaw, margin).any(), (g.T_world_grasp, g.width)
