"""Geometric grounding: the person's and the robot's cells from the object's shape alone.

A fallback for when no vision-language model is available. It reads the object's world-frame
point cloud, its support height, its mask and the depth image; it never reads part labels,
instance segmentation or the object's name. It is deterministic.

The rule
--------
1. **Footprint and axes.** Points more than 2 mm above the support are projected onto the
   table plane and binned into 2.5 mm footprint cells. The axes are the principal axes of the
   cells (cells, not points, so the denser near side does not pull them) and the two sides of
   the cells' minimum-area rectangle, which stay on the bars of a T or a cross whose nearly
   equal moments leave the principal axes anywhere. Steps 2-4 run along each axis ``u``.
2. **Profile.** The footprint is cut into 5 mm slices along ``u``. A slice's width is the
   extent of its points across ``u`` (the outermost 0.5 % + 1 points on each side dropped as
   outliers); slices with fewer than 3 points are gaps (occlusion or a real gap).
3. **Parts.** Each run of slices between gaps is split recursively at its least-squares change
   point in log width (pieces >= 10 mm) while the median widths on the two sides differ by at
   least ``part_contrast``. End parts shorter than ``grip_length_min`` are merged into the
   nearest longer part (a rounded tip, a part cut by the image border). This yields parts of
   near-constant width: a handle, a blade, a head, a bowl, or the pieces of a round body.
4. **Handle candidates.** An end part is a candidate for the person when it is at least
   ``grip_length_min`` long (a hook grasp) and either
   a. holds a finger loop (a hole in the mask whose area-equivalent diameter, measured through
      the depth seen in the hole, lies between ``loop_diameter_min`` and ``loop_hole_max``)
      and is at most ``loop_diameter_max`` (a hand breadth) long, or
   b. fits a hand: width between ``grip_width_min`` and ``grip_width_max`` (the precision- and
      power-grip range), at least ``thin_height`` tall above the support, of near-constant
      width (interquartile ratio of its slice widths below ``part_contrast``, which rejects the
      curved tip of a round body) and elongated (at least ``handle_elongation`` times as long
      as wide), the last waived when the other end is thin (narrower than ``grip_width_min``
      or lower than ``thin_height``: a blade, shaft or shank must not be offered, so whatever
      can be held at the other end is where the person holds).
5. **Choice.** Among the candidates of all axes a finger loop wins, then the longer part (a
   handle takes the whole hand, a functional end rarely needs to; a part seen along a skew
   axis looks shorter and wider), then the narrower one. The robot's part is every other
   part along that axis, except a second candidate end that sticks out of a part wider than
   ``grip_width_max`` (a pot's second handle, a spout): the robot then takes the body.
6. **No candidate.** First, when the top ``handle_layer`` of the object is a carry handle (a
   bar a hand grips, at least ``middle_length_min`` long, over under half the footprint and
   clear of the body under it: a box's or a lid's bar on posts), the person takes it and the
   robot the body. Else, along the major principal axis, a single part no wider than
   ``grip_width_max`` and at least twice ``handle_elongation`` times as long as wide is a bar
   (a torch, a rod): it is cut at its middle and the person takes the narrower half. Anything
   else is compact (a bottle, a cup): the robot takes the top ``top_depth`` of the object
   (cap, neck, rim or knob: what a top grasp engages) and the person the body below it; when
   the body below shows too few points for a cell (a flat top seen from above), the object is
   cut in halves across the major axis at its median and the person takes the half whose
   points are lower on average.
7. **Cells.** Every point belongs to the part nearest to it along ``u``. The person's cells are
   the (at most ``k``) cells where the person's part is the majority, with the most
   person-part points at least ``clearance`` (3D) from the robot's part. The robot's cells are
   the (at most ``k``) remaining cells holding at least ``min_points`` object points with
   valid depth, pure ones (>= 90 % robot-part points) first, with the most robot-part points
   at least ``clearance`` from the person's part. The two sets are disjoint.

Known failure modes
-------------------
* Wire cages and slotted parts (a small whisk, a slotted spatula): slits between wires pass as
  finger loops when the part is at most a hand breadth long, and a loop wins over a handle.
* A functional end longer than the handle and within the grip range (a kitchen knife lying
  flat with a thick blade, a long-headed brush) is given to the person.
* Thickness is the only cue that tells a flat handle from a blade: a real spoon's 3 mm handle
  reads as thin, and a blade modelled thick enough reads as a handle.
* Two similar protrusions (a kettle's handle and its spout): the longer one is taken; a loop
  handle seen from above shows no hole.
* A uniform bar gives the robot half of it whatever its parts (a torch's head is only a fifth
  of it: the robot's cells then hold grip too).
* Objects lying on their side (a bottle): the narrow neck is read as the handle.
* Curved objects (a boomerang, a hook, a banana-shaped handle) have no straight axis to
  profile along; their parts come out short and of varying width.
* Only the visible part is measured: an object cut by the image border or half occluded is
  judged by what is seen.
* A flat-topped compact object seen from above is cut in halves, an arbitrary but valid
  answer.

One module over 500 lines: one grounder, whose shape analysis (slicing, splitting,
loops) feeds only its region choice.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from perception.exceptions import GroundingError
from perception.pointcloud import backproject, grid_keys, transform_points, voxel_thin
from perception.types import FloatArray, ObjectObservation, RegionCells
from perception.visual_prompt import VisualPrompt

Case = Literal["handle", "bar", "compact", "halves"]

_MIN_SLICE_POINTS = 3  # fewer points make a slice a gap (an extent needs a few samples)
_MIN_PART_SLICES = 2  # a part is at least two slices long
_HEIGHT_FLOOR = 0.002  # m: points lower than this above the support are table-edge pixels
_VOXEL = 0.003  # m: the cloud is thinned to this for clearance distances
_UNDER_HANDLE = 0.010  # m: the band under a carry handle's top layer holds only its posts
_SAME_AXIS = float(np.cos(np.radians(5.0)))  # axes within 5 degrees give the same profile


@dataclass(frozen=True)
class GeometricGrounderOptions:
    """Constants of the geometric rule; lengths in metres.

    Attributes
    ----------
    k : cells named per side, at most.
    grip_width_min : 10 mm. The smallest precision-grip handle diameter in ergonomic guidelines
        is about 8 mm (Eastman Kodak, *Ergonomic Design for People at Work*); 2 mm margin for
        the width measurement. Thinner parts are blades, shafts, wires.
    grip_width_max : 50 mm. The upper end of the 30-50 mm power-grip handle diameter range of
        the same guideline (about the largest cylinder an adult hand still closes around).
    grip_length_min : 20 mm. About one finger breadth (adult index finger 16-20 mm): the
        shortest part a hook grasp (a mug's handle) can use.
    handle_elongation : 1.5. A grip runs along the part, so a handle is clearly longer than it
        is wide; a part about as long as wide is a knob, a bowl or a round body.
    thin_height : 5 mm. A part less tall than this above the table is a plate or blade edge.
    part_contrast : 1.25. Width ratio that separates two parts: a quarter wider or narrower,
        several times the ~1 mm width measurement error of a 10-20 mm part.
    height_contrast : 1.5. Height ratio (top above the support) that also separates two parts
        of one width: a blade on a handle's middle plane tops out at about 0.6 of the handle,
        a ball head at twice a flat handle. Between two parts that could both be held, one
        this much lower and ``flat_aspect`` times wider than tall is a blade or a plate, and
        the taller one is the handle (a brush's head is taller than its handle, but not
        flat). Higher than ``part_contrast``: a top seen obliquely reads a few mm low. None:
        widths only.
    flat_aspect : 2.0. Width over height above the support of a blade or plate; a round
        handle is about 1, a flat one 1.5-2.5.
    middle_handles : an inner part can be the handle too (a double-ended tool held between
        its heads), when it fits a hand, is elongated on its own and is at least
        ``middle_length_min`` long; the longest wins.
    handle_layer : 15 mm. A compact body's top this deep is a carry handle (a box's, a
        lid's bar on posts) when it is a bar as wide as a hand grips, at least
        ``middle_length_min`` long, over under half the footprint and standing clear of the
        body (few points in the 10 mm under it): the person takes it and the robot the
        body. A carry bar is 8-25 mm thick; a neck, a cap or a rim seen from above is round.
        None: the robot always takes the top.
    middle_length_min : 60 mm. A hand holding a part between two heads wraps it with three
        or four fingers (a palm is 70-95 mm broad); a shorter inner part is a neck.
    clearance : 30 mm. Preferred distance between the two sides: one finger breadth (20 mm)
        for the person's outer finger plus half the gripper's 20 mm finger pad.
    top_depth : 30 mm. What a top grasp engages on a compact object: the 20 mm pad plus the
        5 mm the fingertips reach below the grasp point, plus 5 mm margin.
    loop_diameter_min, loop_diameter_max : 12 mm and 90 mm. A hole in the silhouette at
        least a little finger's breadth across can be a finger loop (scissors), on a part at
        most a hand's breadth (adult palm 70-95 mm) long.
    loop_hole_max : 55 mm. The largest hole (area-equivalent diameter) that is a finger loop:
        three fingers side by side and a key's bow (up to 54 mm in the generator); a rounder,
        larger one is a frame the hand passes through or holds (a magnifier's lens frame, a
        racket's head).
    cell_size : 2.5 mm footprint cells (about 3 pixels at 0.5 m with a 615 px focal length).
    slice_length : 5 mm profile slices along the principal axis.
    min_points : object points with valid depth each side must hold (as ``region_masks``).
    """

    k: int = 3
    grip_width_min: float = 0.010
    grip_width_max: float = 0.050
    grip_length_min: float = 0.020
    handle_elongation: float = 1.5
    thin_height: float = 0.005
    part_contrast: float = 1.25
    height_contrast: float | None = 1.5
    flat_aspect: float = 2.0
    middle_handles: bool = True
    middle_length_min: float = 0.060
    handle_layer: float | None = 0.015
    clearance: float = 0.030
    top_depth: float = 0.030
    loop_diameter_min: float = 0.012
    loop_diameter_max: float = 0.090
    loop_hole_max: float = 0.055
    cell_size: float = 0.0025
    slice_length: float = 0.005
    min_points: int = 10

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if not 0.0 < self.grip_width_min < self.grip_width_max:
            raise ValueError("need 0 < grip_width_min < grip_width_max")
        if not 0.0 < self.loop_diameter_min < self.loop_diameter_max:
            raise ValueError("need 0 < loop_diameter_min < loop_diameter_max")
        if not self.loop_diameter_min < self.loop_hole_max:
            raise ValueError("need loop_diameter_min < loop_hole_max")
        if self.handle_elongation <= 0.0:
            raise ValueError(f"handle_elongation must be positive, got {self.handle_elongation}")
        if self.part_contrast <= 1.0:
            raise ValueError(f"part_contrast must be > 1, got {self.part_contrast}")
        if self.handle_layer is not None and not self.handle_layer > 0.0:
            raise ValueError(f"handle_layer must be positive or None, got {self.handle_layer}")
        if self.height_contrast is not None and not self.height_contrast > 1.0:
            raise ValueError(f"height_contrast must be > 1 or None, got {self.height_contrast}")
        for name in ("grip_length_min", "thin_height", "clearance", "top_depth", "cell_size",
                     "slice_length", "middle_length_min", "flat_aspect"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.min_points < 1:
            raise ValueError(f"min_points must be >= 1, got {self.min_points}")


@dataclass(frozen=True)
class ShapePart:
    """A run of profile slices of near-constant width.

    ``s0``, ``s1`` bound it along the principal axis (m); ``width`` is the median slice width,
    ``width_iqr_ratio`` the ratio of its 75th to 25th percentile slice width, ``height`` the
    90th percentile height of its points above the support (m); ``loops`` the number of
    finger-sized holes whose centre lies on it.
    """

    s0: float
    s1: float
    width: float
    width_iqr_ratio: float
    height: float
    loops: int

    @property
    def length(self) -> float:
        return self.s1 - self.s0


@dataclass
class ShapeAnalysis:
    """What the rule saw and decided, for inspection.

    ``human`` and ``robot`` select rows of ``points`` (the finite in-mask cloud, world frame);
    ``rows`` are their indices into ``observation.cloud_world``.
    """

    case: Case
    reason: str
    axis: FloatArray  # (2,) unit principal axis in the table plane
    centre: FloatArray  # (2,) footprint centre, world xy, m
    parts: list[ShapePart]
    points: FloatArray
    rows: NDArray[np.int64]
    human: NDArray[np.bool_]
    robot: NDArray[np.bool_]
    human_part: int | None = None  # index into parts
    details: dict[str, float] = field(default_factory=dict)


def _trimmed_extent(t: FloatArray) -> float:
    """Extent of the values less the outermost 0.5 % + 1 on each side (flying pixels)."""
    n = len(t)
    k = int(0.005 * n) + 1 if n > 10 else 0
    ts = np.sort(t)
    return float(ts[n - 1 - k] - ts[k])


def _finite_median(v: FloatArray) -> float:
    """Median of the finite values, NaN when there are none."""
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else float("nan")


def _split(x: FloatArray, lo: int, hi: int, out: list[tuple[int, int]]) -> None:
    """Recursive least-squares change point on ``x[lo:hi]`` ((n, c) profiles, each channel a
    log width or height over the log of its contrast); keeps splits where some channel's side
    medians differ by at least 1 (that channel's contrast)."""
    n = hi - lo
    if n < 2 * _MIN_PART_SLICES:
        out.append((lo, hi))
        return
    seg = x[lo:hi]
    c1 = np.cumsum(seg, axis=0)
    c2 = np.cumsum(seg * seg, axis=0)
    best, best_i = np.inf, -1
    for i in range(_MIN_PART_SLICES, n - _MIN_PART_SLICES + 1):
        left = c2[i - 1] - c1[i - 1] ** 2 / i
        rs, rs2 = c1[-1] - c1[i - 1], c2[-1] - c2[i - 1]
        right = rs2 - rs**2 / (n - i)
        cost = float(np.sum(left + right))
        if cost < best - 1e-12:
            best, best_i = cost, i
    step = np.abs(np.median(seg[:best_i], axis=0) - np.median(seg[best_i:], axis=0))
    if not np.any(step >= 1.0):
        out.append((lo, hi))
        return
    _split(x, lo, lo + best_i, out)
    _split(x, lo + best_i, hi, out)


def _merge_tails(ranges: list[tuple[int, int]], min_slices: float) -> list[tuple[int, int]]:
    """Merge the end parts shorter than ``min_slices`` into the nearest longer part (across
    gaps too).

    Such a tail cannot be held on its own: it is the partly seen tip of the next part, a
    rounded end, or a part cut by the image border.
    """
    if not ranges:
        return []
    long_ = [i for i, (a, b) in enumerate(ranges) if b - a >= min_slices]
    if not long_:
        return [(ranges[0][0], ranges[-1][1])]
    first, last = long_[0], long_[-1]
    out = list(ranges)
    out[last:] = [(out[last][0], out[-1][1])]
    out[: first + 1] = [(out[0][0], out[first][1])]
    return out


def _finger_loops(observation: ObjectObservation, opts: GeometricGrounderOptions
                  ) -> list[FloatArray]:
    """World (x, y) (m) of the finger-sized holes in the object's silhouette.

    A hole is background enclosed by the mask; its metric area comes from the depth seen
    through it (pixel area (z/fx)(z/fy)), its position from back-projecting those pixels.
    """
    frame = observation.frame
    m = observation.mask.astype(np.uint8)
    contours, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hier is None:
        return []
    K = frame.intrinsics.K
    out: list[FloatArray] = []
    for i, contour in enumerate(contours):
        if hier[0][i][3] < 0:  # outer boundary, not a hole
            continue
        fill = np.zeros_like(m)
        cv2.drawContours(fill, [contour], -1, 1, thickness=cv2.FILLED)
        hole = fill.astype(bool) & ~observation.mask
        if not hole.any():
            continue
        pts_c, _ = backproject(frame.depth, K, hole)
        if len(pts_c) < _MIN_SLICE_POINTS:
            continue
        area = float(np.sum(pts_c[:, 2] ** 2) / (K[0, 0] * K[1, 1]))
        diameter = 2.0 * np.sqrt(area / np.pi)
        if opts.loop_diameter_min <= diameter <= opts.loop_hole_max:
            xy = transform_points(frame.T_world_camera, pts_c)[:, :2]
            out.append(np.median(xy, axis=0))
    return out


def _distance_to(points: FloatArray, others: FloatArray) -> FloatArray:
    """Distance (m) from each point to the nearest of ``others``, inf when there are none.

    Both sets are thinned to ``_VOXEL`` cells first (each point takes its cell's distance), so
    the result is within a cell diagonal (~5 mm) of the exact one, at a fraction of the cost.
    """
    if len(others) == 0:
        return np.full(len(points), np.inf)
    if len(points) == 0:
        return np.zeros(0)
    _, first, inverse = np.unique(grid_keys(points, _VOXEL), return_index=True,
                                  return_inverse=True)
    d, _ = cKDTree(voxel_thin(others, _VOXEL)).query(points[first])
    return np.asarray(d, dtype=float)[inverse.ravel()]


def analyse_shape(observation: ObjectObservation,
                  options: GeometricGrounderOptions | None = None) -> ShapeAnalysis:
    """Apply the module's rule to an observation: which points the person and the robot get.

    Raises
    ------
    GroundingError
        On too few finite points, a cloud without extent, or malformed arrays.
    """
    opts = options or GeometricGrounderOptions()
    cloud = np.asarray(observation.cloud_world, dtype=float)
    pixels = np.asarray(observation.pixels)
    mask = np.asarray(observation.mask, dtype=bool)
    if cloud.ndim != 2 or cloud.shape[1] != 3:
        raise GroundingError(f"cloud_world must be (N, 3), got shape {cloud.shape}")
    if pixels.shape != (len(cloud), 2):
        raise GroundingError(
            f"pixels must be ({len(cloud)}, 2) to match the cloud, got {pixels.shape}")
    if not np.isfinite(observation.support_height):
        raise GroundingError(f"support height is {observation.support_height}")
    if observation.frame.depth.shape != mask.shape:
        raise GroundingError(
            f"depth {observation.frame.depth.shape} and mask {mask.shape} differ in size")
    h_img, w_img = mask.shape
    inside = ((pixels[:, 0] >= 0) & (pixels[:, 0] < h_img) & (pixels[:, 1] >= 0)
              & (pixels[:, 1] < w_img))
    ok = np.isfinite(cloud).all(axis=1) & inside
    ok[ok] = mask[pixels[ok, 0], pixels[ok, 1]]
    rows = np.flatnonzero(ok)
    need = 2 * opts.min_points
    if len(rows) < need:
        raise GroundingError(
            f"only {len(rows)} object points with valid depth (need {need})")
    pts = cloud[rows]
    height = pts[:, 2] - observation.support_height
    raised = height > _HEIGHT_FLOOR
    if np.count_nonzero(raised) < need:
        raise GroundingError(
            f"only {np.count_nonzero(raised)} object points stand above the support "
            f"(need {need})")

    # 1. footprint cells and principal axes
    xy_r = pts[raised, :2]
    _, first = np.unique(grid_keys(xy_r, opts.cell_size), return_index=True)
    centres = (np.floor(xy_r[first] / opts.cell_size) + 0.5) * opts.cell_size
    centre = centres.mean(axis=0)
    if len(centres) < 3:
        raise GroundingError(f"the footprint covers only {len(centres)} cells")
    evals, evecs = np.linalg.eigh(np.cov((centres - centre).T))
    major, minor = (_signed(evecs[:, k]) for k in (1, 0))
    length = float(np.ptp(xy_r @ major))
    if length < 2 * opts.slice_length or evals[1] <= 0.0:
        raise GroundingError(f"degenerate cloud: {length * 1000:.1f} mm along its main axis")
    loops = _finger_loops(observation, opts)
    elongation = float(np.sqrt(evals[1] / max(evals[0], 1e-12)))

    # 2.-5. handle candidates along the principal axes and the sides of the footprint's
    # minimum-area rectangle (they stay on the bars of a T or a cross, whose nearly equal
    # moments leave the principal axes anywhere), ranked together
    def along_axes(heights: bool) -> list[_Profile]:
        out = [_Profile(pts, raised, height, centre, major, loops, opts, heights)]
        for ax in [minor, *_rectangle_axes(centres)]:
            if all(abs(float(ax @ q.axis)) < _SAME_AXIS for q in out) and float(
                    np.ptp(xy_r @ ax)) >= 2 * opts.slice_length:
                out.append(_Profile(pts, raised, height, centre, ax, loops, opts, heights))
        return out

    def ranked_of(profiles: list[_Profile]) -> list[tuple[tuple[float, ...], int, int]]:
        return sorted((key, k, e) for k, prof in enumerate(profiles)
                      for key, e in prof.candidates())

    profiles = along_axes(False)
    profile = profiles[0]
    ranked = ranked_of(profiles)
    if not ranked and opts.height_contrast is not None:
        # parts of one width told apart by their height (a blade on a handle's middle
        # plane, a ball head on a flat handle): only where widths found no handle, since
        # a handle's own height varies (a ladle's rises, scissors' bows)
        by_height = along_axes(True)
        ranked = ranked_of(by_height)
        if ranked:
            profiles = by_height
    result = profiles[ranked[0][1]].handle(ranked[0][2], rows) if ranked else None
    # 6. no handle: a bar, or a compact body
    if result is None:
        result = profile.bar_or_compact(rows)
    result.details["extent"] = profile.extent
    result.details["elongation"] = elongation
    return result


def _rectangle_axes(centres: FloatArray) -> list[FloatArray]:
    """The two side directions of the minimum-area rectangle around the footprint cells."""
    (_, _), (_, _), angle = cv2.minAreaRect(centres.astype(np.float32))
    a = np.radians(angle)
    return [_signed(np.array([np.cos(a), np.sin(a)])), _signed(np.array([-np.sin(a), np.cos(a)]))]


def _signed(axis: FloatArray) -> FloatArray:
    """The axis with its larger component positive (a deterministic sign)."""
    return -axis if axis[int(np.argmax(np.abs(axis)))] < 0 else axis


class _Profile:
    """Steps 2-6 of the rule along one axis: slice widths, parts, and the decision."""

    def __init__(self, pts: FloatArray, raised: NDArray[np.bool_], height: FloatArray,
                 centre: FloatArray, axis: FloatArray, loops: list[FloatArray],
                 opts: GeometricGrounderOptions, heights: bool = False) -> None:
        self.pts, self.height, self.centre, self.axis, self.opts = pts, height, centre, axis, opts
        across = np.array([-axis[1], axis[0]])
        self.s_all = (pts[:, :2] - centre) @ axis
        s_r = self.s_all[raised]
        t_r = (pts[raised, :2] - centre) @ across
        self.extent = float(s_r.max() - s_r.min())
        # 2. profile
        step = opts.slice_length
        n_sl = max(int(np.ceil(self.extent / step)), 1)
        self.s_min = float(s_r.min())
        sl_r = np.clip(((s_r - self.s_min) / step).astype(np.int64), 0, n_sl - 1)
        order = np.argsort(sl_r, kind="stable")
        bounds = np.searchsorted(sl_r[order], np.arange(n_sl + 1))
        h_r = height[raised]
        widths = np.full(n_sl, np.nan)
        tops = np.full(n_sl, np.nan)
        for i in range(n_sl):
            sel = order[bounds[i]:bounds[i + 1]]
            if len(sel) >= _MIN_SLICE_POINTS:
                widths[i] = _trimmed_extent(t_r[sel])
                tops[i] = np.percentile(h_r[sel], 90)
        valid = np.isfinite(widths)
        widths[valid] = np.maximum(widths[valid], opts.cell_size)  # at least one cell
        self.widths = widths
        channels = [np.log(widths) / np.log(opts.part_contrast)]
        if heights and opts.height_contrast is not None:
            # floored at the thin height: the tops of plates lying on the table are noise
            channels.append(np.log(np.maximum(tops, opts.thin_height))
                            / np.log(opts.height_contrast))
        signal = np.stack(channels, axis=1)
        # 3. parts: runs of valid slices split at width changes, end tails merged
        ranges: list[tuple[int, int]] = []
        i = 0
        while i < n_sl:
            if not valid[i]:
                i += 1
                continue
            j = i
            while j < n_sl and valid[j]:
                j += 1
            _split(signal, i, j, ranges)
            i = j
        ranges = _merge_tails(ranges, opts.grip_length_min / step)
        loops_s = [float((xy - centre) @ axis) for xy in loops]
        self.parts: list[ShapePart] = []
        for a, b in ranges:
            w = widths[a:b][valid[a:b]]
            in_part = (sl_r >= a) & (sl_r < b)
            s0, s1 = self.s_min + a * step, self.s_min + b * step
            q25, q75 = np.percentile(w, [25, 75])
            self.parts.append(ShapePart(
                s0=s0, s1=s1, width=float(np.median(w)), width_iqr_ratio=float(q75 / q25),
                height=float(np.percentile(h_r[in_part], 90)) if in_part.any() else 0.0,
                loops=sum(1 for s in loops_s if s0 <= s < s1)))
        # every point (raised or not) belongs to the part nearest along the axis
        mids = np.array([0.5 * (p.s0 + p.s1) for p in self.parts])
        halfs = np.array([0.5 * p.length for p in self.parts])
        self.part_of = np.argmin(
            np.maximum(np.abs(self.s_all[:, None] - mids[None, :]) - halfs[None, :], 0.0),
            axis=1)

    def _thin(self, p: ShapePart) -> bool:
        return p.width < self.opts.grip_width_min or p.height < self.opts.thin_height

    def _qualifies(self, p: ShapePart, other_end_thin: bool) -> bool:
        opts = self.opts
        if p.length < opts.grip_length_min - 1e-9:
            return False
        if p.loops > 0:  # held through the loop: its outer width does not matter
            return p.length <= opts.loop_diameter_max
        # beside a blade or a shaft, whatever can be held is where the person must hold
        elongated = other_end_thin or p.length >= opts.handle_elongation * p.width
        return (elongated and not self._thin(p) and p.width <= opts.grip_width_max
                and p.width_iqr_ratio < opts.part_contrast)

    def _analysis(self, case: Case, reason: str, rows: NDArray[np.int64],
                  human: NDArray[np.bool_], robot: NDArray[np.bool_],
                  human_part: int | None = None) -> ShapeAnalysis:
        return ShapeAnalysis(case, reason, self.axis, self.centre, self.parts, self.pts, rows,
                             human, robot, human_part=human_part)

    def candidates(self) -> list[tuple[tuple[float, ...], int]]:
        """Step 4: (ranking key, part index) of each part that could be the handle: the end
        parts, and with ``middle_handles`` the inner ones that qualify on their own.

        The key sorts a finger loop first, then a part that is not a blade or a plate (not
        ``height_contrast`` lower than the tallest candidate and ``flat_aspect`` times wider
        than tall), then the longer part, then the narrower one.
        """
        parts, n, opts = self.parts, len(self.parts), self.opts
        if n < 2:
            return []
        found = [e for e in dict.fromkeys((0, n - 1))
                 if self._qualifies(parts[e], self._thin(parts[n - 1 - e]))]
        if opts.middle_handles:
            # held by its grip, not a loop: a hole beside a pot's body is its handle's
            found += [m for m in range(1, n - 1) if parts[m].length >= opts.middle_length_min
                      and parts[m].loops == 0 and self._qualifies(parts[m], False)]
        if not found:
            return []
        top = max(parts[e].height for e in found)
        contrast = opts.height_contrast

        def low(p: ShapePart) -> bool:
            return (contrast is not None and p.height * contrast <= top
                    and p.width >= opts.flat_aspect * p.height)

        return [((-parts[e].loops, float(low(parts[e])), -round(parts[e].length, 6),
                  parts[e].width), e) for e in found]

    def handle(self, hp: int, rows: NDArray[np.int64]) -> ShapeAnalysis:
        """Step 5: part ``hp`` is the person's; the robot's parts are the others."""
        parts, n = self.parts, len(self.parts)
        human = self.part_of == hp
        robot = ~human
        end = hp in (0, n - 1)
        other = n - 1 - hp
        neighbour = other + (1 if other == 0 else -1)
        if (end and neighbour != hp and parts[neighbour].width > self.opts.grip_width_max
                and any(e == other for _, e in self.candidates())):
            robot &= self.part_of != other  # a second handle or a spout: the robot takes the body
        p = parts[hp]
        reason = (f"{'finger loop' if p.loops else 'handle'} "
                  f"{'at one end' if end else 'between the ends'}: "
                  f"{p.length * 1000:.0f} mm long, {p.width * 1000:.0f} mm wide")
        return self._analysis("handle", reason, rows, human, robot, hp)

    def bar_or_compact(self, rows: NDArray[np.int64]) -> ShapeAnalysis:
        """Step 6: a uniform bar cut at its middle, or a compact body whose top is the robot's."""
        opts, parts = self.opts, self.parts
        top = float(np.percentile(self.height, 99.5))  # one flying pixel must not move the top
        carry = self._carry_handle(top)
        if carry is not None:  # before the bar: a long box with a bar on top is not one
            return self._analysis("compact", "carry handle on top of a compact body: the person "
                                  "takes the handle, the robot the body", rows, carry, ~carry)
        if (len(parts) == 1 and parts[0].width <= opts.grip_width_max
                and parts[0].length >= 2.0 * opts.handle_elongation * parts[0].width):
            mid = 0.5 * (parts[0].s0 + parts[0].s1)
            low = self.s_all < mid
            centres_s = self.s_min + (np.arange(len(self.widths)) + 0.5) * opts.slice_length
            w_low = _finite_median(self.widths[centres_s < mid])
            w_high = _finite_median(self.widths[centres_s >= mid])
            human = low if not w_high < w_low else ~low  # ties (and an empty half) go low
            return self._analysis("bar", "uniform bar: the person takes the narrower half",
                                  rows, human, ~human)
        robot = self.height >= top - opts.top_depth
        return self._analysis("compact", "compact body: the robot takes the top", rows,
                              ~robot, robot)

    def _carry_handle(self, top: float) -> NDArray[np.bool_] | None:
        """The points of a bar standing on top of the body (a box's or a lid's carry handle):
        the top ``handle_layer`` of the object, when it is a hand-wide bar at least
        ``middle_length_min`` long over under half the footprint, with under a quarter as
        many points in the 10 mm below it (its posts, not a body going on down); else None."""
        opts = self.opts
        if opts.handle_layer is None:
            return None
        layer = self.height >= top - opts.handle_layer
        if np.count_nonzero(layer) < 2 * opts.min_points:
            return None
        xy = self.pts[layer, :2]
        cells = np.unique(grid_keys(xy, opts.cell_size), axis=0)
        footprint = np.unique(grid_keys(self.pts[self.height > _HEIGHT_FLOOR, :2],
                                        opts.cell_size), axis=0)
        # on posts, clear of the body: little just under it, and not most of the footprint
        below = (self.height < top - opts.handle_layer) & (
            self.height >= top - opts.handle_layer - _UNDER_HANDLE)
        if len(cells) * 2 >= len(footprint) or 4 * np.count_nonzero(below) >= len(xy):
            return None
        centred = xy - xy.mean(axis=0)
        _, vecs = np.linalg.eigh(np.cov(centred.T))
        length = _trimmed_extent(centred @ vecs[:, 1])
        width = _trimmed_extent(centred @ vecs[:, 0])
        if not (opts.grip_width_min <= width <= opts.grip_width_max
                and length >= max(opts.middle_length_min, opts.handle_elongation * width)):
            return None
        return layer


def _halves(analysis: ShapeAnalysis, height: FloatArray) -> None:
    """Cut the object across its axis at the median; the person takes the lower half."""
    s = (analysis.points[:, :2] - analysis.centre) @ analysis.axis
    low = s < np.median(s)
    human = low if np.mean(height[low]) <= np.mean(height[~low]) else ~low
    analysis.case = "halves"
    analysis.reason = "compact body with a flat top: cut in halves along its axis"
    analysis.human, analysis.robot = human, ~human


class GeometricGrounder:
    """Names the person's and the robot's cells from the object's shape (see the module)."""

    name = "geometric"

    def __init__(self, options: GeometricGrounderOptions | None = None) -> None:
        self.options = options or GeometricGrounderOptions()

    def ground(self, prompt: VisualPrompt, observation: ObjectObservation) -> RegionCells:
        """Name at most ``k`` cells for the person and for the robot, disjoint.

        Raises
        ------
        GroundingError
            On bad input (too few points, a degenerate cloud) or when no cell holds enough
            points of a side.
        """
        opts = self.options
        if prompt.image.shape[:2] != observation.mask.shape:
            raise GroundingError(
                f"prompt image {prompt.image.shape[:2]} and mask {observation.mask.shape} "
                "differ in size")
        analysis = analyse_shape(observation, opts)
        cell_of = self._cell_of_points(prompt, observation, analysis)
        height = analysis.points[:, 2] - observation.support_height
        try:
            return self._choose(prompt, analysis, cell_of)
        except GroundingError:
            if analysis.case != "compact":
                raise
        _halves(analysis, height)  # the body below the top showed too few points
        return self._choose(prompt, analysis, cell_of)

    @staticmethod
    def _cell_of_points(prompt: VisualPrompt, observation: ObjectObservation,
                        analysis: ShapeAnalysis) -> NDArray[np.int64]:
        """0-based cell of each analysed point, -1 outside the grid."""
        label = np.full(observation.mask.shape, -1, dtype=np.int64)
        for idx, (c0, r0, c1, r1) in enumerate(prompt.cell_boxes):
            label[r0:r1, c0:c1] = idx
        px = np.asarray(observation.pixels)[analysis.rows]
        return label[px[:, 0], px[:, 1]]

    def _choose(self, prompt: VisualPrompt, analysis: ShapeAnalysis,
                cell_of: NDArray[np.int64]) -> RegionCells:
        opts = self.options
        n = prompt.n_cells
        pts = analysis.points
        in_grid = cell_of >= 0
        human, robot = analysis.human & in_grid, analysis.robot & in_grid
        if np.count_nonzero(human) < opts.min_points:
            raise GroundingError(
                f"{analysis.case}: the person's part has only {np.count_nonzero(human)} "
                f"points inside the grid (need {opts.min_points})")
        if np.count_nonzero(robot) < opts.min_points:
            raise GroundingError(
                f"{analysis.case}: the robot's part has only {np.count_nonzero(robot)} "
                f"points inside the grid (need {opts.min_points})")
        d_h = _distance_to(pts[human], pts[robot])
        d_r = _distance_to(pts[robot], pts[human])

        def count(sel: NDArray[np.bool_], weights: NDArray[np.bool_] | None = None
                  ) -> FloatArray:
            idx = cell_of[sel]
            w = None if weights is None else weights.astype(float)
            return np.bincount(idx, weights=w, minlength=n).astype(float)

        total = count(in_grid)
        n_h = count(human)
        n_h_far = count(human, d_h >= opts.clearance)
        n_r = count(robot)
        n_r_far = count(robot, d_r >= opts.clearance)

        share_h = n_h / np.maximum(total, 1.0)
        h_order = np.lexsort((np.arange(n), -n_h, -n_h_far, ~(share_h > 0.5)))
        h_cells = [int(i) for i in h_order if n_h[i] > 0 and share_h[i] > 0.5][: opts.k]
        if not h_cells:
            h_cells = [int(h_order[0])]
        if total[h_cells].sum() < opts.min_points:
            raise GroundingError(
                f"the person's cells hold only {int(total[h_cells].sum())} object points "
                f"(need {opts.min_points})")

        share_r = n_r / np.maximum(total, 1.0)
        free = np.ones(n, dtype=bool)
        free[h_cells] = False
        r_order = np.lexsort((np.arange(n), -n_r, -n_r_far, ~(share_r >= 0.9)))
        r_cells = [int(i) for i in r_order
                   if free[i] and n_r[i] > 0 and total[i] >= opts.min_points][: opts.k]
        if not r_cells:
            raise GroundingError(
                f"{analysis.case}: no cell outside the person's {sorted(c + 1 for c in h_cells)}"
                f" holds {opts.min_points} points of the robot's part")
        return RegionCells(human=tuple(c + 1 for c in h_cells),
                           robot=tuple(c + 1 for c in r_cells), grounder=self.name)


__all__ = ["GeometricGrounder", "GeometricGrounderOptions", "ShapeAnalysis", "ShapePart",
           "analyse_shape"]
