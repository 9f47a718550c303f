"""6-DoF parallel-jaw grasp candidates on a single-view object point cloud.

Method: antipodal-style sampling with a local collision and closing-region test, in the spirit of
GPD (ten Pas et al., "Grasp Pose Detection in Point Clouds", IJRR 2017), adapted to one wrist-camera
view of an object on a table. All inputs and outputs are in the world frame (z up), SI units.

1. The cloud is voxel-downsampled (``voxel``, 3 mm) and a unit normal is estimated at every point
   by PCA over its KD-tree neighbourhood (``normal_radius``), oriented towards the camera.
2. Seed points are drawn with a seeded ``numpy.random.Generator``. Per seed the approach
   directions are the inverted normal, ``n_perturbations`` tilted copies of it (the first tilted
   towards straight down, the others about a random azimuth) and straight down (-z); only those
   within ``approach_cone_deg`` of straight down are kept (the arm reaches over a table). Per
   approach the closing axes are the minor principal axis of the seed's 3 cm neighbourhood
   projected onto the plane perpendicular to the approach, and that axis rotated about the
   approach by k * 180 deg / ``n_rotations`` (x and -x are the same grasp).
3. Each (seed, approach, closing axis) frame is tested against the cloud points transformed into
   it. The first surface along the approach is the lowest z (nearest the gripper) of the points in
   the finger-wide strip around the approach line through the seed; the tool point goes
   ``d = min(depth, local extent along the approach / 2)`` behind it. The closing region is
   ``|x| <= stroke/2, |y| <= finger_width/2, palm_z <= z <= finger_tip``; its points give the
   extent ``[xmin, xmax]`` along x; the grasp is re-centred on its middle and
   ``width = xmax - xmin``.
   With ``thin_parts``, a grasp whose fingers would then reach below ``support_z +
   table_clearance`` (a thin part lying on the table: a blade, a plate, a key) is backed off
   along its approach until they clear it, as long as the fingertips still reach
   ``min_contact`` past the first surface; the pads then close on the part's edge just above
   the table top. Its quality (step 4) is scaled
   by how far the fingertips reach past the first surface over the fingertip's 5 mm, so such a
   shallow pinch is taken where nothing deeper is.
   A candidate is rejected when: the region holds fewer than ``min_points`` points; ``width + 2 *
   clearance > stroke``; a finger box or the palm box (extended ``palm_check_depth`` behind the
   palm face) has a corner below ``support_z + table_clearance``; a cloud point lies in the palm
   box; a cloud point lies in a finger box at the opening ``width + 2 * clearance`` (the test also
   covers the clearance gap, so a surface cut off by the region bound cannot hide in it); or, with
   ``fill_below``, a finger or the palm box intersects the volume directly below an observed point
   down to the support plane (collisions are resolved to about one voxel). A single view cannot
   see behind the visible surfaces; for an object resting on a table the space under its visible
   top is solid, and without this test a finger could be put inside the hidden body of a wide
   object (e.g. pinching the edge of a slab). It is conservative for overhangs (the space under a
   handle or a raised plate counts as occupied).
4. Antipodality and quality. Per side, the contact patch is the region points within ~4.5 mm of
   the extreme, less (with ``thin_parts``) those whose normal lies within 60 deg of the approach
   (the surface the pads slide down, such as the top of a thin part near its edge, where the PCA
   normals blend with the top's); its alignment is the mean of the normals' components along the
   outward closing direction. A side whose alignment is under 0.3 is *unseen* (its bounding
   surface is on the hidden side of the view) unless the visible surface goes on outwards under
   the fingertip (with ``thin_parts``, by more than half a voxel: a wall going straight down
   does not count); an unseen side is assumed to be a wall along the visible boundary, parallel
   to the approach, whose inclination comes from the boundary profile across the pad. A
   candidate is rejected as not antipodal when a seen side, or an unseen side's assumed wall, is
   further than ``friction_cone_deg`` (40 deg) from the closing axis: below 45 deg, so no pinch
   across a right-angled edge or corner passes. Quality in [0, 1] is the geometric mean of the
   two side scores (a seen side: its alignment; an unseen side: 0.36 x its wall alignment, so
   one perfect visible side gives at most 0.6 and two give 1.0), times ``0.6 + 0.2 * point score
   + 0.2 * centring`` (region points / 40, capped at 1; how close the region points' centroid is
   to the grasp centre along x and y).
5. Candidates are sorted by quality (stable), near-duplicates (tool point within
   ``dedup_distance`` and approach and closing axis, sign-free, within ``dedup_angle_deg``) are
   dropped, and at most ``max_grasps`` are returned (and ``max_lean_grasps`` of the leaning
   approaches, `sample_grasps`'s ``lean_towards``, beside them). The budgets are filled in
   rounds over ``coverage_cell`` cubes around the tool points (each cube's best first), so a
   part whose grasps score lower than another's (a thin blade beside a round handle) keeps
   its candidates.

Every returned ``Grasp.T_world_grasp`` is a proper rotation: x the closing axis, z the approach
(gripper towards object), y = z x x, origin at the tool point between the finger tips.

Limitations: faces thinner than ``normal_radius`` (e.g. the 8 mm rim of a plate) get normals
blended with the adjacent face, so straight grasps on them may fail the friction test and tilted
pinches win; the quality is a geometric heuristic, not a learned or force-closure score; the
object is assumed to rest on (or above) the support plane.

One module over 500 lines: one sampler, whose steps (normals, approaches, closing-region
and collision tests, the back-off from the table) share the options object and the cloud's KD-tree;
each step is a function of its own below.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from perception.exceptions import NoGraspError
from perception.gripper import GEN3_GRIPPER, GripperGeometry
from perception.pointcloud import grid_keys
from perception.types import BoolArray, FloatArray, Grasp, IntArray
from perception.validation import as_vector, check_finite, check_float, check_int

MIN_CLOUD_POINTS = 30
"""Fewest input points ``sample_grasps`` accepts."""

_CLOSING_AXIS_RADIUS = 0.03  # neighbourhood for the closing-axis PCA, m
_MAX_NORMAL_NEIGHBOURS = 30
_SEEN_ALIGNMENT = 0.3  # below this the side's bounding surface is taken as unseen
_FACING_APPROACH = 0.5  # |normal . approach| above this (within 60 deg): not a side surface
_UNSEEN_SIDE = 0.36  # score of an unseen side: one perfect visible side gives 0.6
_N_REF = 40  # region points for a full point score
_PROFILE_BINS = 4  # bins across the pad width for the boundary profile of an unseen side
_DUP_APPROACH_DEG = 5.0  # approaches of one seed closer than this are merged
_CHUNK_ELEMENTS = 250_000  # candidates x points per evaluation batch (stays in cache)

Float32Array = NDArray[np.float32]  # the dense (candidate, point) coordinates
_Float = TypeVar("_Float", np.float32, np.float64)

REJECT_REASONS = (
    "few_points",
    "too_wide",
    "table_collision",
    "palm_collision",
    "finger_collision",
    "occupied_below",
    "not_antipodal",
)


_check_int = functools.partial(check_int, "SamplerOptions")
_check_float = functools.partial(check_float, "SamplerOptions")


@dataclass(frozen=True)
class SamplerOptions:
    """Parameters of :func:`sample_grasps` (lengths in m, angles in degrees).

    Attributes
    ----------
    n_seeds : seed points drawn from the downsampled cloud (all points when it has fewer).
    voxel : voxel edge for downsampling; 0 disables it.
    normal_radius : neighbourhood radius for the PCA normals.
    approach_cone_deg : largest angle between an approach and straight down (-z world).
    n_rotations : closing axes per approach, evenly spaced over 180 deg about it.
    depth : how far the tool point goes behind the first surface (capped at half the local
        extent along the approach).
    clearance : free space per side between the object extent and each open finger.
    min_points : fewest cloud points in the closing region.
    table_clearance : lowest allowed height of any finger or palm corner above the support plane.
    thin_parts : grasp thin parts lying on the table at their edges (the back-off from the
        table, the facing points left out of a side's alignment, a wall straight down under
        the tip no surface; module docstring, steps 3 and 4). Off here; the tree asks for
        it (`tree.thin_part_grasps`, on by default: docs/benchmarks.md).
    min_contact : how far past the first surface the fingertips must still reach when a grasp
        is backed off along its approach to clear the table (a thin part lying on it).
    max_grasps : most grasps returned.
    seed : seed of the random generator (seeds and approach perturbations).
    gripper : the gripper's geometry.
    n_perturbations : tilted copies of the inverted normal per seed.
    perturbation_deg : tilt of those copies.
    lean_deg : tilts from straight down of the approaches leaning towards ``lean_towards``
        (`sample_grasps`), deg.
    max_lean_grasps : most leaning grasps returned, beyond ``max_grasps`` of the others.
    palm_check_depth : length of the palm box behind the palm face checked for points.
    fill_below : treat the volume below each observed point down to the support as occupied.
    dedup_distance : tool points closer than this may be duplicates.
    dedup_angle_deg : approach and closing axes closer than this may be duplicates.
    coverage_cell : the budgets are filled in rounds over cubes of this edge around the tool
        points (each cube's best, then each one's second best, ...), so every part of the
        object keeps candidates; 0 fills them by quality alone.
    friction_cone_deg : half-angle of the pads' friction cone (40 deg: mu ~ 0.84). A visible
        contact whose mean normal is further than this from the closing axis cannot hold; since
        it is under 45 deg, no grasp pinching a right-angled edge across its two faces passes.
    """

    n_seeds: int = 400
    voxel: float = 0.003
    normal_radius: float = 0.01
    approach_cone_deg: float = 75.0
    n_rotations: int = 6
    depth: float = 0.015
    clearance: float = 0.008
    min_points: int = 8
    table_clearance: float = 0.002
    thin_parts: bool = False
    min_contact: float = 0.0005
    max_grasps: int = 300
    seed: int = 0
    gripper: GripperGeometry = field(default=GEN3_GRIPPER)
    n_perturbations: int = 2
    perturbation_deg: float = 20.0
    lean_deg: tuple[float, ...] = (40.0,)
    max_lean_grasps: int = 100
    palm_check_depth: float = 0.08
    fill_below: bool = True
    dedup_distance: float = 0.005
    dedup_angle_deg: float = 10.0
    coverage_cell: float = 0.0
    friction_cone_deg: float = 40.0

    def __post_init__(self) -> None:
        _check_int("n_seeds", self.n_seeds, 1)
        _check_float("voxel", self.voxel, 0.0, 0.1)
        _check_float("normal_radius", self.normal_radius, 0.0, 1.0, low_open=True)
        _check_float("approach_cone_deg", self.approach_cone_deg, 0.0, 180.0)
        _check_int("n_rotations", self.n_rotations, 1)
        _check_float("depth", self.depth, 0.0, 1.0)
        _check_float("clearance", self.clearance, 0.0, 1.0)
        _check_int("min_points", self.min_points, 1)
        _check_float("table_clearance", self.table_clearance, -1.0, 1.0)
        _check_float("min_contact", self.min_contact, 0.0, 1.0)
        if not isinstance(self.thin_parts, bool):
            raise ValueError(f"SamplerOptions.thin_parts must be a bool, got {self.thin_parts!r}")
        _check_int("max_grasps", self.max_grasps, 1)
        _check_int("max_lean_grasps", self.max_lean_grasps, 0)
        _check_float("coverage_cell", self.coverage_cell, 0.0, 1.0)
        _check_int("seed", self.seed, 0)
        _check_int("n_perturbations", self.n_perturbations, 0)
        _check_float("perturbation_deg", self.perturbation_deg, 0.0, 90.0)
        if not isinstance(self.lean_deg, tuple):
            raise ValueError(f"SamplerOptions.lean_deg must be a tuple, got {self.lean_deg!r}")
        for deg in self.lean_deg:
            _check_float("lean_deg", deg, 0.0, 90.0)
        _check_float("palm_check_depth", self.palm_check_depth, 0.0, 1.0)
        _check_float("dedup_distance", self.dedup_distance, 0.0, 1.0)
        _check_float("dedup_angle_deg", self.dedup_angle_deg, 0.0, 90.0)
        _check_float("friction_cone_deg", self.friction_cone_deg, 0.0, 90.0)
        if not isinstance(self.fill_below, bool):
            raise ValueError(f"SamplerOptions.fill_below must be a bool, got {self.fill_below!r}")
        g = self.gripper
        if not isinstance(g, GripperGeometry):
            raise ValueError(f"SamplerOptions.gripper must be a GripperGeometry, got {g!r}")
        for name in ("stroke", "finger_thickness", "finger_width", "finger_length",
                     "palm_width", "palm_depth"):
            v = getattr(g, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"SamplerOptions.gripper.{name} must be > 0, got {v!r}")
        if not (math.isfinite(g.finger_tip) and 0.0 <= g.finger_tip < g.finger_length):
            raise ValueError(
                f"SamplerOptions.gripper.finger_tip must be in [0, finger_length), got "
                f"{g.finger_tip!r}")
        if 2.0 * self.clearance >= g.stroke:
            raise ValueError(
                f"SamplerOptions.clearance ({self.clearance} m per side) leaves no opening for a "
                f"stroke of {g.stroke} m")


@dataclass
class SamplingStats:
    """What :func:`sample_grasps_with_stats` did (counts are of candidates unless named)."""

    n_input_points: int = 0
    n_points: int = 0  # after voxel downsampling
    n_seeds: int = 0
    n_approaches_outside_cone: int = 0
    n_candidates: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_REASONS, 0))
    n_valid: int = 0
    n_duplicates: int = 0  # valid but dropped as near-duplicates or over max_grasps
    n_returned: int = 0

    def summary(self) -> str:
        rej = ", ".join(f"{k}={v}" for k, v in self.rejected.items())
        return (f"{self.n_candidates} candidates from {self.n_seeds} seeds on {self.n_points} "
                f"points ({self.n_approaches_outside_cone} approaches outside the cone); "
                f"rejected: {rej}; valid {self.n_valid}, dropped {self.n_duplicates}, "
                f"returned {self.n_returned}")


# ----------------------------------------------------------------------------- input checks


def _as_points(value: object, name: str, min_count: int) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, 3) array of numbers: {exc}") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if arr.shape[0] < min_count:
        raise ValueError(f"{name} needs at least {min_count} points, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _as_vec3(value: object, name: str) -> FloatArray:
    return as_vector(value, name, 3)


# ----------------------------------------------------------------------------- geometry helpers


def _unit(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0.0, n, 1.0)


def _perp_basis(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors completing each row of ``a`` (unit, (n, 3)) to an orthonormal basis."""
    helper = np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = _unit(np.cross(a, helper))
    return e1, np.cross(a, e1)


def voxel_downsample(points: FloatArray, voxel: float) -> FloatArray:
    """Centroid of the points in each occupied voxel of edge ``voxel`` (m); 0 returns a copy."""
    pts = _as_points(points, "points", 1)
    if voxel <= 0.0:
        return pts.copy()
    ijk = np.floor((pts - pts.min(axis=0)) / voxel).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    out = np.empty((counts.size, 3))
    for k in range(3):
        out[:, k] = np.bincount(inverse, weights=pts[:, k], minlength=counts.size)
    return out / counts[:, None]


def estimate_normals(points: FloatArray, viewpoint: FloatArray, radius: float,
                     max_neighbours: int = _MAX_NORMAL_NEIGHBOURS) -> FloatArray:
    """Unit surface normals by PCA, oriented towards the viewpoint.

    Parameters
    ----------
    points : (N, 3) points, m.
    viewpoint : (3,) position the normals should face (the camera), m, same frame.
    radius : neighbourhood radius, m; at most ``max_neighbours`` nearest points within it are used.
    max_neighbours : cap on the neighbourhood size (keeps the cost linear in N).

    Returns
    -------
    (N, 3) unit normals with ``n . (viewpoint - p) >= 0``. Where fewer than 3 neighbours exist the
    normal is the direction to the viewpoint.
    """
    pts = _as_points(points, "points", 1)
    vp = _as_vec3(viewpoint, "viewpoint")
    if not (math.isfinite(radius) and radius > 0.0):
        raise ValueError(f"radius must be a positive finite number, got {radius!r}")
    n = pts.shape[0]
    k = max(1, min(int(max_neighbours), n))
    dist, idx = cKDTree(pts).query(pts, k=k, distance_upper_bound=radius)
    dist = dist.reshape(n, k)
    idx = idx.reshape(n, k)
    valid = np.isfinite(dist)
    padded = np.vstack([pts, np.zeros((1, 3))])  # missing neighbours index row n
    w = valid.astype(np.float64)[..., None]
    nb = padded[idx]
    count = valid.sum(axis=1)
    mean = (nb * w).sum(axis=1) / np.maximum(count, 1)[:, None]
    dev = (nb - mean[:, None, :]) * w
    cov = np.einsum("nki,nkj->nij", dev, dev)
    normals = np.linalg.eigh(cov)[1][:, :, 0]  # eigenvector of the smallest eigenvalue
    to_vp = vp - pts
    few = count < 3
    normals[few] = to_vp[few]
    normals = _unit(normals)
    normals[np.einsum("ij,ij->i", normals, to_vp) < 0.0] *= -1.0
    return normals


# ----------------------------------------------------------------------------- candidates


def _approaches(normals: FloatArray, opts: SamplerOptions, rng: np.random.Generator,
                lean: FloatArray | None = None) -> tuple[FloatArray, BoolArray, int]:
    """Approaches per seed: (S, A, 3) unit vectors, (S, A) keep mask, number outside the cone.
    ``lean`` (S, 3), unit horizontal directions or zero: approaches also come down tilted by
    each of ``lean_deg`` towards them."""
    s = normals.shape[0]
    down = np.array([0.0, 0.0, -1.0])
    a0 = -normals
    candidates = [a0]
    tilt = math.radians(opts.perturbation_deg)
    e1, e2 = _perp_basis(a0)
    for j in range(opts.n_perturbations):
        phi = rng.uniform(0.0, 2.0 * math.pi, s)
        side = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
        if j == 0:
            # Tilt towards straight down: brings side-face normals into the cone.
            towards = down - (a0 @ down)[:, None] * a0
            ok = np.linalg.norm(towards, axis=1) > 1e-6
            side[ok] = _unit(towards[ok])
        candidates.append(math.cos(tilt) * a0 + math.sin(tilt) * side)
    candidates.append(np.broadcast_to(down, (s, 3)))
    if lean is not None:  # last: a leaning one that repeats another approach is the one merged
        for deg in opts.lean_deg:
            t = math.radians(deg)
            candidates.append(math.cos(t) * down + math.sin(t) * lean)
    app = _unit(np.stack(candidates, axis=1))
    in_cone = app @ down >= math.cos(math.radians(opts.approach_cone_deg)) - 1e-12
    # Merge near-identical approaches of one seed (e.g. a top-face normal and straight down).
    dots = np.einsum("sai,sbi->sab", app, app)
    close = np.triu(dots > math.cos(math.radians(_DUP_APPROACH_DEG)), k=1)
    dup = np.zeros_like(in_cone)
    for b in range(1, app.shape[1]):
        dup[:, b] = np.any(close[:, :b, b] & in_cone[:, :b] & ~dup[:, :b], axis=1)
    return app, in_cone & ~dup, int((~in_cone).sum())


def _local_covariances(points: FloatArray, tree: cKDTree, seeds: FloatArray) -> FloatArray:
    nbrs = tree.query_ball_point(seeds, r=_CLOSING_AXIS_RADIUS)
    cov = np.zeros((len(seeds), 3, 3))
    for i, nb in enumerate(nbrs):
        if len(nb) >= 2:
            q = points[nb]
            q = q - q.mean(axis=0)
            cov[i] = q.T @ q / len(nb)
    return cov


def _candidate_frames(points: FloatArray, normals: FloatArray, tree: cKDTree, seed_idx: IntArray,
                      opts: SamplerOptions, rng: np.random.Generator,
                      lean_towards: FloatArray | None = None
                      ) -> tuple[FloatArray, IntArray, int, BoolArray]:
    """Rotations (C, 3, 3) (columns x, y, z), seed index per candidate, approaches dropped, and
    which candidates lean towards ``lean_towards``."""
    lean = None
    if lean_towards is not None:
        flat = lean_towards[None, :2] - points[seed_idx, :2]
        norm = np.linalg.norm(flat, axis=1, keepdims=True)
        lean = np.zeros((len(seed_idx), 3))
        lean[:, :2] = np.where(norm > 1e-3, flat / np.maximum(norm, 1e-12), 0.0)
    app, keep, n_out = _approaches(normals[seed_idx], opts, rng, lean)
    s_i, a_i = np.nonzero(keep)
    a = app[s_i, a_i]
    cov3 = _local_covariances(points, tree, points[seed_idx])[s_i]
    e1, e2 = _perp_basis(a)
    basis = np.stack([e1, e2], axis=2)  # (Q, 3, 2)
    cov2 = np.einsum("qia,qij,qjb->qab", basis, cov3, basis)
    minor = np.linalg.eigh(cov2)[1][:, :, 0]
    x0 = _unit(np.einsum("qia,qa->qi", basis, minor))
    ax0 = np.cross(a, x0)
    theta = np.arange(opts.n_rotations) * (math.pi / opts.n_rotations)
    x = (np.cos(theta)[None, :, None] * x0[:, None, :]
         + np.sin(theta)[None, :, None] * ax0[:, None, :])
    z = np.broadcast_to(a[:, None, :], x.shape)
    y = np.cross(z, x)
    rot = np.stack([x, y, z], axis=-1).reshape(-1, 3, 3)
    leaning = a_i >= 2 + opts.n_perturbations  # after the normal, its tilts and straight down
    return (rot, np.repeat(seed_idx[s_i], opts.n_rotations), n_out,
            np.repeat(leaning, opts.n_rotations))


# ----------------------------------------------------------------------------- evaluation


def _box_min_world_z(row: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Lowest world-z offset of boxes [lo, hi] (c, 3) in frames whose world-z row is ``row``."""
    return np.minimum(row * lo, row * hi).sum(axis=1)


def _column_tops(points: FloatArray, cell: float) -> FloatArray:
    """Highest point per ``cell`` x ``cell`` xy cell: the tops of the filled-below columns."""
    ij = np.floor((points[:, :2] - points[:, :2].min(axis=0)) / cell).astype(np.int64)
    key = ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1]
    order = np.lexsort((-points[:, 2], key))  # per cell, highest first
    first = np.ones(order.size, dtype=bool)
    first[1:] = key[order][1:] != key[order][:-1]
    return points[order[first]]


def _segments_hit_boxes(coords: list[FloatArray], u: FloatArray, length: FloatArray,
                        boxes: list[tuple[FloatArray, FloatArray]]) -> BoolArray:
    """Whether segments ``p - t u``, t in [0, length], meet any of the boxes; (c, m) bool.

    ``coords`` are the segment tops' x, y, z (each (c, m)) in the candidate frames, ``u`` (c, 3)
    world up in those frames, ``length`` (m,) and each box a (lo, hi) pair of (c, 3) corners.
    """
    us = np.where(np.abs(u) < 1e-12, 1e-12, u)  # parallel axes give huge, harmless t
    hit = np.zeros(coords[0].shape, dtype=bool)
    for lo, hi in boxes:
        t_in = np.zeros(coords[0].shape)
        t_out = np.broadcast_to(length[None, :], coords[0].shape)
        for k in range(3):
            t1 = (coords[k] - lo[:, k:k + 1]) / us[:, k:k + 1]
            t2 = (coords[k] - hi[:, k:k + 1]) / us[:, k:k + 1]
            t_in = np.maximum(t_in, np.minimum(t1, t2))
            t_out = np.minimum(t_out, np.maximum(t1, t2))
        hit |= t_in <= t_out
    return hit


def _frame_coords(points: FloatArray, origin: FloatArray, rot: FloatArray,
                  dtype: type[_Float]) -> list[NDArray[_Float]]:
    """x, y, z (each (c, m)) of ``points`` in the frames ``rot`` at ``origin``."""
    ref = points.mean(axis=0)  # small magnitudes keep float32 accurate to well under 1 um
    p = np.ascontiguousarray((points - ref).T, dtype=dtype)  # BLAS is slow on F-order here
    o = origin - ref
    out = []
    for k in range(3):
        axis = rot[:, :, k]
        v = axis.astype(dtype) @ p
        v -= np.einsum("ci,ci->c", o, axis).astype(dtype)[:, None]
        out.append(v)
    return out


def _closing_region(x: Float32Array, zp: Float32Array, strip: BoolArray, in_x: BoolArray,
                    pz: float, tip: float
                    ) -> tuple[BoolArray, BoolArray, IntArray, FloatArray, FloatArray]:
    """The finger band (strip points between the palm face and the tips, ``zp`` along the
    approach from the tool point), the closing region (the band within the stroke), its point
    count and its extent [xmin, xmax] along the closing axis."""
    band = strip & (zp >= pz)
    band &= zp <= tip
    region = band & in_x
    n_region = np.count_nonzero(region, axis=1)
    xmin = np.min(x, axis=1, where=region, initial=np.inf).astype(np.float64)
    xmax = np.max(x, axis=1, where=region, initial=-np.inf).astype(np.float64)
    return band, region, n_region, xmin, xmax


def _gripper_boxes(inner: FloatArray, outer: FloatArray, opts: SamplerOptions
                   ) -> list[tuple[FloatArray, FloatArray]]:
    """The two finger boxes at the opening and the (extended) palm box, tool frame, (c, 3)
    lower and upper corners each."""
    g = opts.gripper
    c = len(inner)
    hfw = 0.5 * g.finger_width
    pz, tip = g.palm_z, g.finger_tip
    ones = np.ones(c)
    return [
        (np.stack([inner, -hfw * ones, pz * ones], 1),
         np.stack([outer, hfw * ones, tip * ones], 1)),
        (np.stack([-outer, -hfw * ones, pz * ones], 1),
         np.stack([-inner, hfw * ones, tip * ones], 1)),
        (np.tile([-0.5 * g.palm_width, -0.5 * g.palm_depth, pz - opts.palm_check_depth], (c, 1)),
         np.tile([0.5 * g.palm_width, 0.5 * g.palm_depth, pz], (c, 1))),
    ]


def lowest_finger_z(T_world_tool: FloatArray, opening: float,
                    options: SamplerOptions | None = None) -> float:
    """World z of the lowest corner of the two finger boxes the sampler checks, with the pads
    ``opening`` apart (m), at tool pose ``T_world_tool`` (world frame, (4, 4)), m."""
    opts = options or SamplerOptions()
    T = np.asarray(T_world_tool, dtype=float)
    inner = np.array([0.5 * opening])
    fingers = _gripper_boxes(inner, inner + opts.gripper.finger_thickness, opts)[:2]
    return float(T[2, 3] + min(_box_min_world_z(T[2:3, :3], lo, hi)[0] for lo, hi in fingers))


def preshape_opening(T_world_tool: FloatArray, width: float, support_z: float,
                     options: SamplerOptions | None = None) -> float | None:
    """How far to open the fingers before approaching a grasp, m: None (fully) unless the
    fully open fingers would reach below ``support_z + table_clearance`` at the grasp pose
    ``T_world_tool`` (world frame), as they do on a grasp whose closing axis leans towards a
    thin part lying on the table; then ``width + 2 clearance``, the opening the sampler
    checked the grasp at. ``width``: the object's extent between the fingers, m; ``support_z``:
    world z of the table top, m."""
    opts = options or SamplerOptions()
    g = opts.gripper
    if lowest_finger_z(T_world_tool, g.stroke, opts) >= support_z + opts.table_clearance:
        return None
    return float(min(g.stroke, width + 2.0 * opts.clearance))


def _gripper_place(xmin: FloatArray, xmax: FloatArray, n_region: IntArray, z_tool: FloatArray,
                   origin: FloatArray, rot: FloatArray, opts: SamplerOptions
                   ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
                              FloatArray]:
    """Where the gripper goes for a closing region: (width, shift along the closing axis, the
    pads' and the fingers' outer x at the opening, the world tool point, the world z of the
    gripper's lowest corner)."""
    has = n_region > 0
    width = np.where(has, xmax - xmin, 0.0)
    shift = np.where(has, 0.5 * (xmin + xmax), 0.0)
    inner = 0.5 * width + opts.clearance  # finger pads at the opening
    outer = inner + opts.gripper.finger_thickness
    row = rot[:, 2, :]
    tool_local = np.stack([shift, np.zeros(len(shift)), z_tool], axis=1)
    tool = origin + np.einsum("cij,cj->ci", rot, tool_local)
    lowest = tool[:, 2] + np.minimum.reduce(
        [_box_min_world_z(row, lo, hi) for lo, hi in _gripper_boxes(inner, outer, opts)])
    return width, shift, inner, outer, tool, lowest


def _evaluate(points: FloatArray, normals: FloatArray, columns: FloatArray | None,
              origin: FloatArray, rot: FloatArray, support_z: float,
              opts: SamplerOptions) -> dict[str, np.ndarray]:
    """Test candidates (frames ``rot`` at seed points ``origin``) against the cloud.

    Stages run on the candidates still alive, cheapest first, so each rejection is counted under
    the first reason that applies. The dense (candidate, point) arrays are float32 and reduced
    with ``where=`` to keep the memory traffic down; that is what the run time is made of.
    """
    g = opts.gripper
    c = rot.shape[0]
    hs = 0.5 * g.stroke
    hfw = 0.5 * g.finger_width
    pz, tip = g.palm_z, g.finger_tip
    r_line = max(opts.voxel, 0.003)

    # Stage 1: first surface, depth, closing region and its extent.
    x, y, z = _frame_coords(points, origin, rot, np.float32)
    ax = np.abs(x)
    strip = np.abs(y) <= hfw
    in_x = ax <= hs
    # The seed itself lies on the approach line, so z_first is finite and <= 0.
    z_first = np.min(z, axis=1, where=strip & (ax <= r_line), initial=np.inf).astype(np.float64)
    col = strip & in_x
    col &= z >= z_first[:, None]
    extent = np.max(z, axis=1, where=col, initial=-np.inf) - z_first
    z_tool = z_first + np.minimum(opts.depth, 0.5 * extent)
    zp = z
    zp -= z_tool.astype(np.float32)[:, None]  # z is not needed any more
    band, region, n_region, xmin, xmax = _closing_region(x, zp, strip, in_x, pz, tip)

    # Stage 2: lowest corner of the finger boxes and the (extended) palm box above the table.
    row = rot[:, 2, :]  # world z of the frame axes
    width, shift, inner, outer, tool, lowest = _gripper_place(
        xmin, xmax, n_region, z_tool, origin, rot, opts)
    # A thin part lying on the table (a blade, a plate): back the grasp off along its approach
    # until the fingertips clear the table, while they still reach ``min_contact`` past the
    # first surface. The pads then close on the part's edge just above the table top.
    if opts.thin_parts:
        down = -row[:, 2]
        back = (support_z + opts.table_clearance - lowest) / np.maximum(down, 1e-9) + 1e-6
        room = z_tool - z_first + tip - opts.min_contact
        lift = np.flatnonzero((lowest < support_z + opts.table_clearance) & (down > 1e-3)
                              & (back <= room) & (n_region > 0))
        if lift.size:
            z_tool[lift] -= back[lift]
            zp[lift] += back[lift].astype(np.float32)[:, None]
            sub = _closing_region(x[lift], zp[lift], strip[lift], in_x[lift], pz, tip)
            band[lift], region[lift], n_region[lift], xmin[lift], xmax[lift] = sub
            width, shift, inner, outer, tool, lowest = _gripper_place(
                xmin, xmax, n_region, z_tool, origin, rot, opts)
    half_w = 0.5 * width
    boxes = _gripper_boxes(inner, outer, opts)

    reason = np.zeros(c, dtype=np.int64)
    reason[n_region < opts.min_points] = 1
    reason[(reason == 0) & (width + 2.0 * opts.clearance > g.stroke + 1e-12)] = 2
    reason[(reason == 0) & (lowest < support_z + opts.table_clearance - 1e-9)] = 3

    # Stage 3: cloud points in the palm box or the finger boxes (clearance gap included).
    alive = np.nonzero(reason == 0)[0]
    if alive.size:
        ya = np.abs(y[alive])
        za = zp[alive]
        xa = np.abs(x[alive] - shift[alive, None].astype(np.float32))
        palm = ((ya <= 0.5 * g.palm_depth) & (za < pz) & (za >= pz - opts.palm_check_depth)
                & (xa <= 0.5 * g.palm_width))
        reason[alive[palm.any(axis=1)]] = 4
        fingers = (band[alive] & (xa > half_w[alive, None] + 1e-6)
                   & (xa <= outer[alive, None]))
        reason[alive[(reason[alive] == 0) & fingers.any(axis=1)]] = 5
        alive = np.nonzero(reason == 0)[0]

    # Stage 4: fingers or palm inside the volume below the observed surface.
    if columns is not None and alive.size:
        coords = _frame_coords(columns, tool[alive], rot[alive], np.float64)
        length = np.maximum(columns[:, 2] - support_z, 0.0)
        hit = _segments_hit_boxes(coords, row[alive], length,
                                  [(lo[alive], hi[alive]) for lo, hi in boxes])
        reason[alive[hit.any(axis=1)]] = 6
        alive = np.nonzero(reason == 0)[0]

    # Stage 5: contact normals at the two extremes (antipodality) and the quality.
    quality = np.zeros(c)
    if alive.size:
        xs = x[alive] - shift[alive, None].astype(np.float32)
        antipodal, bad = _antipodality(normals, rot[alive], region[alive], strip[alive],
                                       zp[alive], xs, y[alive], half_w[alive], opts)
        quality[alive] = antipodal * _support_score(region[alive], xs, y[alive], half_w[alive],
                                                    n_region[alive], hfw, opts.voxel)
        reason[alive[bad]] = 7
        # A grasp backed off from the table holds the part by a shallow edge only: its quality
        # falls with how far the pads reach past the first surface (the full fingertip, 5 mm,
        # for every other grasp), so it is taken where nothing deeper is.
        if opts.thin_parts:
            reach_past = z_tool[alive] - z_first[alive] + tip
            quality[alive] *= np.clip(reach_past / max(tip, 1e-9), 0.0, 1.0)
        quality[reason != 0] = 0.0
    return {"reason": reason, "quality": quality, "width": width, "tool": tool}


def _antipodality(normals: FloatArray, rot: FloatArray, region: BoolArray, strip: BoolArray,
                  zp: Float32Array, xs: Float32Array, y: Float32Array, half_w: FloatArray,
                  opts: SamplerOptions) -> tuple[FloatArray, BoolArray]:
    """Antipodal score in [0, 1] and the not-antipodal mask of valid candidates.

    Per side the contact patch is the region points within ``patch_tol`` of the extreme, less
    those facing along the approach (``_FACING_APPROACH``); its alignment is the mean of the
    normals' components along the outward closing direction. A side with alignment below
    ``_SEEN_ALIGNMENT`` is unseen (the object's bounding surface there is on the hidden side of
    the view) unless the visible surface goes on outwards under the fingertip (then the finger
    would meet that surface, badly aligned). A seen side further than the friction cone
    from the closing axis makes the grasp not antipodal. An unseen side is assumed to be a wall
    along the visible boundary, parallel to the approach: the boundary profile across the pad
    (the outermost point in each of ``_PROFILE_BINS`` bins along y) gives its inclination, and
    a wall outside the friction cone (e.g. across the corner of a box seen from the top) also
    makes the grasp not antipodal.
    """
    g = opts.gripper
    patch_tol = max(1.5 * opts.voxel, 0.003)
    jitter = max(0.5 * opts.voxel, 1e-6) if opts.thin_parts else 1e-6
    reach = opts.clearance + g.finger_thickness
    hw = half_w[:, None].astype(np.float32)
    normals_t = np.ascontiguousarray(normals.T, dtype=np.float32)
    nx = np.ascontiguousarray(rot[:, :, 0], dtype=np.float32) @ normals_t  # . closing axis
    # Points whose normal faces along the approach lie on the surface the pads slide down, not
    # on the side they press on (the top of a thin part near its edge, whose PCA normals blend
    # with the top's): with thin_parts, they do not count in a side's alignment.
    sides = region
    if opts.thin_parts:
        sides = region & (np.abs(np.ascontiguousarray(rot[:, :, 2], dtype=np.float32)
                                 @ normals_t) <= _FACING_APPROACH)
    under_tip = strip & (zp > g.finger_tip) & (zp <= g.finger_tip + reach)
    min_align = math.cos(math.radians(opts.friction_cone_deg))
    scores = []
    bad = np.zeros(rot.shape[0], dtype=bool)
    bin_w = g.finger_width / _PROFILE_BINS
    bins = [region & (y >= -0.5 * g.finger_width + b * bin_w)
            & (y <= -0.5 * g.finger_width + (b + 1) * bin_w) for b in range(_PROFILE_BINS)]
    offset = np.arange(_PROFILE_BINS)
    for sign in (1.0, -1.0):
        sx = sign * xs
        profile = np.stack([np.max(sx, axis=1, where=inb, initial=-np.inf) for inb in bins], 1)
        top = np.argmax(profile, axis=1)
        dist = np.abs(offset[None, :] - top[:, None])
        # Boundary jitter is up to about a voxel: allow half a voxel over >= 2 bins and a whole
        # one between neighbouring bins (which still sees a wall the pad only partly covers).
        drop = profile.max(axis=1, keepdims=True) - profile
        slack = np.where(dist >= 2, 0.5 * opts.voxel, opts.voxel)
        ok = (dist >= 1) & np.isfinite(profile)
        slope = np.max(np.where(ok, (drop - slack) / np.maximum(dist, 1) / bin_w, 0.0), axis=1)
        wall_align = 1.0 / np.sqrt(1.0 + np.maximum(slope, 0.0) ** 2)
        patch = sides & (sx >= hw - patch_tol)
        align = (np.sum(sign * nx, axis=1, where=patch, dtype=np.float64)
                 / np.maximum(np.count_nonzero(patch, axis=1), 1))
        # outwards by more than the voxel's jitter: a wall going straight down under the tip
        # (the edge of a thin part on the table) is not a surface the finger would land on
        continues = np.any(under_tip & (sx > hw + jitter) & (sx <= hw + reach), axis=1)
        seen = (align >= _SEEN_ALIGNMENT) | continues
        bad |= seen & (align < min_align)
        bad |= ~seen & (wall_align < min_align)
        scores.append(np.where(seen, np.clip(align, 0.0, 1.0), _UNSEEN_SIDE * wall_align))
    return np.sqrt(scores[0] * scores[1]), bad


def _support_score(region: BoolArray, xs: Float32Array, y: Float32Array, half_w: FloatArray,
                   n_region: IntArray, hfw: float, voxel: float) -> FloatArray:
    """0.6 + 0.2 * point score + 0.2 * centring, in [0.6, 1]."""
    point_score = np.minimum(1.0, n_region / _N_REF)
    cnt = np.maximum(n_region, 1)
    mx = np.abs(np.sum(xs, axis=1, where=region, dtype=np.float64) / cnt)
    my = np.abs(np.sum(y, axis=1, where=region, dtype=np.float64) / cnt)
    centring = np.clip(1.0 - 0.5 * (mx / np.maximum(half_w, max(voxel, 1e-3)) + my / hfw),
                       0.0, 1.0)
    return 0.6 + 0.2 * point_score + 0.2 * centring


def _deduplicate(tool: FloatArray, rot: FloatArray, opts: SamplerOptions,
                 budget: int) -> IntArray:
    """Indices (into quality-sorted arrays) kept by greedy duplicate suppression, at most
    ``budget``."""
    n = tool.shape[0]
    if budget <= 0 or n == 0:
        return np.zeros(0, dtype=np.int64)
    if opts.dedup_distance <= 0.0 or n < 2:
        return np.arange(min(n, budget))
    pairs = cKDTree(tool).query_pairs(opts.dedup_distance, output_type="ndarray")
    cos_a = math.cos(math.radians(opts.dedup_angle_deg))
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        same_app = np.einsum("ni,ni->n", rot[i, :, 2], rot[j, :, 2]) >= cos_a
        same_close = np.abs(np.einsum("ni,ni->n", rot[i, :, 0], rot[j, :, 0])) >= cos_a
        pairs = pairs[same_app & same_close]
    lo = np.minimum(pairs[:, 0], pairs[:, 1]) if pairs.size else np.zeros(0, np.int64)
    hi = np.maximum(pairs[:, 0], pairs[:, 1]) if pairs.size else np.zeros(0, np.int64)
    order = np.argsort(lo, kind="stable")
    lo, hi = lo[order], hi[order]
    starts = np.searchsorted(lo, np.arange(n + 1))
    suppressed = np.zeros(n, dtype=bool)
    kept: list[int] = []
    for a in range(n):
        if suppressed[a]:
            continue
        kept.append(a)
        if len(kept) == budget:
            break
        suppressed[hi[starts[a]:starts[a + 1]]] = True
    return np.asarray(kept, dtype=np.int64)


def _cover(tool: FloatArray, cell: float, budget: int) -> IntArray:
    """Indices (into quality-sorted ``tool`` points) of at most ``budget`` grasps taken in
    rounds over the ``cell``-sized cubes their tool points fall in: each cube's best, then
    each one's second best, and so on, best first within a round. A part with lower-scoring
    grasps (a blade beside its handle) keeps its share instead of losing all of them to the
    part that scores best. Returned in quality order."""
    n = tool.shape[0]
    if n <= budget:
        return np.arange(n)
    _, cube = np.unique(grid_keys(tool, cell), return_inverse=True)
    # the rank of each grasp within its cube, in quality order
    by_cube = np.argsort(cube, kind="stable")
    starts = np.searchsorted(cube[by_cube], np.arange(cube.max() + 1))
    rank = np.empty(n, dtype=np.int64)
    rank[by_cube] = np.arange(n) - starts[cube[by_cube]]
    chosen = np.lexsort((np.arange(n), rank))[:budget]
    return np.sort(chosen)


# ----------------------------------------------------------------------------- public entry


def sample_grasps_with_stats(cloud_world: FloatArray, viewpoint_world: FloatArray,
                             support_z: float, options: SamplerOptions | None = None,
                             lean_towards: FloatArray | None = None
                             ) -> tuple[list[Grasp], SamplingStats]:
    """:func:`sample_grasps` that also returns what happened to the candidates.

    Raises
    ------
    ValueError
        Bad input (names the argument).
    NoGraspError
        Nothing survived; the message gives the rejection counts.
    """
    opts = SamplerOptions() if options is None else options
    if not isinstance(opts, SamplerOptions):
        raise ValueError(f"options must be a SamplerOptions or None, got {type(opts).__name__}")
    cloud = _as_points(cloud_world, "cloud_world", MIN_CLOUD_POINTS)
    viewpoint = _as_vec3(viewpoint_world, "viewpoint_world")
    support_z = check_finite("support_z", support_z)
    lean = None if lean_towards is None else _as_vec3(lean_towards, "lean_towards")

    stats = SamplingStats(n_input_points=cloud.shape[0])
    points = voxel_downsample(cloud, opts.voxel)
    stats.n_points = points.shape[0]
    if points.shape[0] < opts.min_points:
        raise NoGraspError(
            f"cloud_world has {points.shape[0]} points after {opts.voxel} m voxel downsampling, "
            f"fewer than min_points={opts.min_points}")
    normals = estimate_normals(points, viewpoint, opts.normal_radius)
    tree = cKDTree(points)

    rng = np.random.default_rng(opts.seed)
    m = points.shape[0]
    seed_idx = (np.arange(m) if opts.n_seeds >= m
                else np.sort(rng.choice(m, size=opts.n_seeds, replace=False)))
    stats.n_seeds = int(seed_idx.size)
    rot, cand_seed, stats.n_approaches_outside_cone, leaning = _candidate_frames(
        points, normals, tree, seed_idx, opts, rng, lean)
    n_cand = rot.shape[0]
    stats.n_candidates = n_cand

    reason = np.zeros(n_cand, dtype=np.int64)
    quality = np.zeros(n_cand)
    width = np.zeros(n_cand)
    tool = np.zeros((n_cand, 3))
    # Columns at twice the voxel: a finger (1 x 2 cm) cannot slip between them.
    columns = _column_tops(points, max(opts.voxel, 0.002)) if opts.fill_below else None
    chunk = max(1, _CHUNK_ELEMENTS // m)
    for start in range(0, n_cand, chunk):
        sl = slice(start, min(start + chunk, n_cand))
        res = _evaluate(points, normals, columns, points[cand_seed[sl]], rot[sl], support_z,
                        opts)
        reason[sl], quality[sl], width[sl], tool[sl] = (
            res["reason"], res["quality"], res["width"], res["tool"])

    for code, name in enumerate(REJECT_REASONS, start=1):
        stats.rejected[name] = int((reason == code).sum())
    valid = np.nonzero(reason == 0)[0]
    stats.n_valid = int(valid.size)
    if valid.size == 0:
        raise NoGraspError(f"no grasp candidate survived: {stats.summary()}")

    # The leaning grasps have a budget of their own: they add to the others, never crowd out
    # the best of them (a handle's grasps tilted towards it may all score higher).
    kept = []
    for group, budget in ((~leaning, opts.max_grasps), (leaning, opts.max_lean_grasps)):
        order = valid[group[valid]]
        order = order[np.argsort(-quality[order], kind="stable")]
        if opts.coverage_cell > 0.0:
            order = order[_deduplicate(tool[order], rot[order], opts, order.size)]
            kept.append(order[_cover(tool[order], opts.coverage_cell, budget)])
        else:
            kept.append(order[_deduplicate(tool[order], rot[order], opts, budget)])
    keep = np.concatenate(kept)
    keep = keep[np.argsort(-quality[keep], kind="stable")]
    stats.n_duplicates = int(valid.size - keep.size)
    grasps = []
    for i in keep:
        t = np.eye(4)
        t[:3, :3] = rot[i]
        t[:3, 3] = tool[i]
        grasps.append(Grasp(T_world_grasp=t, width=float(width[i]), quality=float(quality[i])))
    stats.n_returned = len(grasps)
    return grasps, stats


def sample_grasps(cloud_world: FloatArray, viewpoint_world: FloatArray, support_z: float,
                  options: SamplerOptions | None = None,
                  lean_towards: FloatArray | None = None) -> list[Grasp]:
    """Parallel-jaw grasp candidates on a single-view object cloud, best first.

    Parameters
    ----------
    cloud_world : (N, 3) object points in the world frame (z up), m; N >= 30.
    viewpoint_world : (3,) camera position in the world frame, m (normals face it).
    support_z : height of the supporting table plane, world frame, m.
    options : sampler parameters; defaults to ``SamplerOptions()``.
    lean_towards : (3,) a point in the world frame, m, or None. Each seed also gets approaches
        coming down tilted by ``options.lean_deg`` towards it (horizontally): given the middle
        of the part a person will hold, grasps that leave that part beyond the grasp plane, as
        a handover wants, even where no surface normal points that way.

    Returns
    -------
    Grasps in the world frame sorted by quality (descending), de-duplicated, at most
    ``options.max_grasps`` (plus ``options.max_lean_grasps`` leaning ones). Deterministic for
    a given ``options.seed``.

    Raises
    ------
    ValueError
        Wrong shape, NaN/inf, fewer than 30 points, bad viewpoint, support_z or options.
    NoGraspError
        No candidate survived; the message gives how many were rejected for which reason.
    """
    return sample_grasps_with_stats(cloud_world, viewpoint_world, support_z, options,
                                    lean_towards)[0]
