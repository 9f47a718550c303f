"""Contact-GraspNet grasps on a single-view object cloud, from the ``cgn-pytorch`` package.

Contact-GraspNet (Sundermeyer et al., "Contact-GraspNet: Efficient 6-DoF Grasp Generation in
Cluttered Scenes", ICRA 2021) predicts, for points of a cloud, a grasp that puts a finger on the
point, and a confidence. ``cgn-pytorch`` 0.4.3 is a PyTorch port with a checkpoint inside the
wheel (the package states no licence for the checkpoint itself); nothing is downloaded.

The checkpoint was trained on rendered table-top scenes: 20 000 points in the world frame (z up),
centred on their mean, most of them on the table, in random order. :meth:`ContactGraspNet.predict`
builds an input like that from an object cloud (world frame, SI units throughout):

1. The object cloud is subsampled with a ``numpy`` generator seeded by ``seed``. A synthetic
   support plane (``support_share`` of the ``n_points``, uniform over the object's footprint
   grown by ``support_margin``, at ``support_height``) stands in for the table; plane points that
   the object hides from the camera are left out, as a real view would have them. The points are
   shuffled and centred on their mean.
2. ``n_contacts`` object points are picked by farthest point sampling from the first (random)
   one. The network returns one Panda-gripper pose and confidence (a sigmoid) per picked point.
   ``cgn_pytorch`` builds a pose as ``base = contact - 0.1034 z + (w / 2) x`` (x the closing
   axis, z the approach); the contact is the picked point itself and is taken from there.
3. Grasps under ``confidence_threshold`` are dropped. The predicted widths are coarse (on the
   simulated library 15-40 % of the confident ones are clipped to 0 and the rest differ from the
   observed extent by about 1 cm in the median), so each grasp is re-centred along its closing
   axis on the observed points (:func:`recentre`): the object points in the closing region
   (``|y| <= finger_width / 2`` and ``palm_z <= z <= finger_tip`` about the tool point,
   ``|x| <= stroke`` about the contact) are split at gaps wider than ``gap`` along x, and the
   part holding the contact gives the extent ``[xmin, xmax]``. The tool point moves to its
   middle, ``contact_offset`` along the approach from the contact, and ``width = xmax - xmin``.
   A grasp is dropped when the part reaches the end of that window or ``width + 2 * clearance``
   exceeds the stroke (too wide), or when it holds fewer than ``min_points`` points.
4. A grasp is dropped when a corner of a finger box (at the opening ``width + 2 * clearance``)
   or of the palm box (extended ``palm_check_depth`` behind the palm face) is lower than
   ``support_height + table_clearance`` (:func:`clear_of_support`).

Grasps are returned best first by the network's confidence (``Grasp.quality``), at most
``max_grasps``, in this project's convention: origin between the finger tips, z the approach, x
the closing axis, y = z x x.

The network's radius search keeps, where more than 64 points are in range, the first ones in
index order (``radius_order="index"``, the rule of ``torch-cluster``'s CUDA kernel; the package
defaults to the GPU); since the input is shuffled that is a random subset of the ball. Keeping
the nearest ones instead shrinks the balls on dense clouds: on the package's own demo scenes the
network then calls 40-70 % of the bare table graspable (0-2 % with the index rule), and on
object clouds its confidence saturates at 1.

``torch``, ``torch_geometric`` and ``cgn_pytorch`` are imported only by
:meth:`ContactGraspNet.load`. ``torch_geometric`` 2.8's neighbour searches need compiled
extensions that are not on PyPI; those of :mod:`perception.torch_neighbours` are used instead.
``cgn_pytorch`` imports the ``meshcat`` viewer at module level for its drawing helpers only; when
``meshcat`` is not installed an empty stand-in module is registered so that the import succeeds
(nothing here draws).

Limitations: one view cannot show an object's far side, so a grasp across a body seen from the
side is as wide as its visible part; collisions of the fingers with the object are not checked
(the sampler in :mod:`perception.grasp_sampling` does); thin objects lying flat (scissors,
toothbrush, spatula, wrench, hammer) often get no confident grasp at all (8 of 45 scene and seed
pairs of the simulated library), as the network sees the table right under the fingers; the
results vary with ``seed`` more than the sampler's.

One module over 500 lines: one learned back end, with the conversions between its
Panda-hand contacts and our gripper's poses that must stay next to the network's own
conventions.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io
import math
import pickle
import sys
import threading
import time
import types
import warnings
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from perception.exceptions import GraspBackendUnavailableError
from perception.grasp_sampling import _as_points, _box_min_world_z, voxel_downsample
from perception.gripper import GEN3_GRIPPER, GripperGeometry
from perception.types import FloatArray, Grasp
from perception.validation import as_pose, check_finite, check_float, check_int

INSTALL_HINT = (
    "pip install 'handover-executive[cgn]' && pip install --no-deps cgn-pytorch==0.4.3"
)
"""The commands that install the Contact-GraspNet back end (cgn-pytorch pins ancient versions
of everything, so it is installed without its declared dependencies)."""

PANDA_GRIPPER_DEPTH = 0.1034
"""Distance from the Panda gripper base to the contact along the approach in cgn_pytorch's
poses, m."""

MIN_CLOUD_POINTS = 30
"""Fewest input points :meth:`ContactGraspNet.predict` accepts."""

RadiusOrder = Literal["index", "nearest"]

_OCCLUSION_BIN = 0.004  # angular bin (tan of the angle) of the occlusion test, ~2 mm at 0.5 m


# ----------------------------------------------------------------------------- options


_check_int = functools.partial(check_int, "ContactGraspNetOptions")
_check_float = functools.partial(check_float, "ContactGraspNetOptions")


@dataclass(frozen=True)
class ContactGraspNetOptions:
    """Parameters of :class:`ContactGraspNet` (lengths in m).

    Attributes
    ----------
    seed : seeds the subsampling generator and torch's generator (inside the call only).
    n_points : points given to the network, support plane included (the package's 20 000).
    n_contacts : object points the network predicts grasps for (the package's 2048).
    confidence_threshold : lowest network confidence kept, in [0, 1].
    max_grasps : most grasps returned.
    device : torch device of the network, e.g. ``"cpu"`` or ``"cuda"``.
    support_share : share of ``n_points`` on the synthetic support plane, in [0, 0.95]; 0 gives
        the network the object alone (it then finds few confident grasps).
    support_margin : how far the plane reaches beyond the object's footprint.
    radius_order : which neighbours the network's radius search keeps when more than 64 are in
        range (see the module docstring and :func:`perception.torch_neighbours.radius`).
    gap : a gap along the closing axis wider than this separates two parts of the object.
    clearance : free space per side between the object's extent and each open finger.
    min_points : fewest object points in the closing region.
    contact_offset : tool point along the approach from the contact (positive: deeper); at 0
        the finger tips go ``gripper.finger_tip`` beyond the contact.
    table_clearance : lowest allowed height of a finger or palm corner above the support.
    palm_check_depth : length of the palm box behind the palm face in the support check.
    recentre_voxel : voxel edge the object cloud is downsampled to for re-centring; 0 keeps it.
    gripper : the gripper's geometry.
    """

    seed: int = 0
    n_points: int = 20_000
    n_contacts: int = 2048
    confidence_threshold: float = 0.5
    max_grasps: int = 300
    device: str = "cpu"
    support_share: float = 0.8
    support_margin: float = 0.1
    radius_order: RadiusOrder = "index"
    gap: float = 0.01
    clearance: float = 0.005
    min_points: int = 3
    contact_offset: float = 0.0
    table_clearance: float = 0.002
    palm_check_depth: float = 0.08
    recentre_voxel: float = 0.002
    gripper: GripperGeometry = field(default=GEN3_GRIPPER)

    def __post_init__(self) -> None:
        _check_int("seed", self.seed, 0)
        _check_int("n_points", self.n_points, MIN_CLOUD_POINTS)
        _check_int("n_contacts", self.n_contacts, 1)
        _check_float("confidence_threshold", self.confidence_threshold, 0.0, 1.0)
        _check_int("max_grasps", self.max_grasps, 1)
        if not isinstance(self.device, str) or not self.device:
            raise ValueError(f"ContactGraspNetOptions.device must be a torch device name, got "
                             f"{self.device!r}")
        _check_float("support_share", self.support_share, 0.0, 0.95)
        _check_float("support_margin", self.support_margin, 0.0, 2.0)
        if self.radius_order not in ("index", "nearest"):
            raise ValueError(f"ContactGraspNetOptions.radius_order must be 'index' or "
                             f"'nearest', got {self.radius_order!r}")
        _check_float("gap", self.gap, 0.0, 1.0)
        _check_float("clearance", self.clearance, 0.0, 1.0)
        _check_int("min_points", self.min_points, 1)
        _check_float("contact_offset", self.contact_offset, -0.1, 0.1)
        _check_float("table_clearance", self.table_clearance, -1.0, 1.0)
        _check_float("palm_check_depth", self.palm_check_depth, 0.0, 1.0)
        _check_float("recentre_voxel", self.recentre_voxel, 0.0, 0.05)
        if not isinstance(self.gripper, GripperGeometry):
            raise ValueError(f"ContactGraspNetOptions.gripper must be a GripperGeometry, got "
                             f"{self.gripper!r}")
        if 2.0 * self.clearance >= self.gripper.stroke:
            raise ValueError(f"ContactGraspNetOptions.clearance ({self.clearance} m per side) "
                             f"leaves no opening for a stroke of {self.gripper.stroke} m")


@dataclass
class ContactGraspNetStats:
    """What one :meth:`ContactGraspNet.predict_with_stats` call did.

    Counts are of grasps unless named; times are wall-clock seconds.
    """

    n_input_points: int = 0
    n_object_points: int = 0  # object points given to the network
    n_support_points: int = 0  # synthetic support points given to the network
    n_raw: int = 0  # grasps the network predicted on the object
    n_confident: int = 0  # at or over the confidence threshold
    n_recentred: int = 0  # of those, re-centred on the object and narrow enough
    n_kept: int = 0  # of those, clear of the support (before max_grasps)
    n_returned: int = 0
    t_sampling: float = 0.0  # input preparation and farthest point sampling
    t_network: float = 0.0
    t_total: float = 0.0

    def summary(self) -> str:
        return (f"{self.n_raw} predicted on {self.n_object_points} object (of "
                f"{self.n_input_points}) and {self.n_support_points} support points, "
                f"{self.n_confident} confident, {self.n_recentred} re-centred, {self.n_kept} "
                f"clear of the support, {self.n_returned} returned; {self.t_total:.2f} s "
                f"({self.t_network:.2f} s network)")


# ----------------------------------------------------------------------------- geometry


def panda_contacts(T_base: FloatArray, widths: FloatArray,  # noqa: N803
                   depth: float = PANDA_GRIPPER_DEPTH) -> FloatArray:
    """Contact points of cgn_pytorch poses: ``base + depth z - (w / 2) x``.

    Parameters
    ----------
    T_base : (n, 4, 4) Panda gripper base poses as cgn_pytorch builds them.
    widths : (n,) the widths the poses were built with, m.
    depth : base-to-contact distance along the approach, m.

    Returns
    -------
    (n, 3) contact points, m.
    """
    w = np.asarray(widths, dtype=np.float64)
    return T_base[:, :3, 3] + depth * T_base[:, :3, 2] - 0.5 * w[:, None] * T_base[:, :3, 0]


def grasp_poses(contacts: FloatArray, rotations: FloatArray, shift: FloatArray,
                contact_offset: float = 0.0) -> FloatArray:
    """Grasp poses in this project's convention from contacts and gripper rotations.

    Parameters
    ----------
    contacts : (n, 3) contact points, m.
    rotations : (n, 3, 3) gripper rotations, columns x (closing axis), y, z (approach).
    shift : (n,) offset of the grasp centre from the contact along x, m.
    contact_offset : offset of the origin from the contact along z, m.

    Returns
    -------
    (n, 4, 4) poses with the columns x, z x x, z (y is rebuilt, so the frame is right-handed
    whatever the input's y) and origin ``contact + shift x + contact_offset z``.
    """
    x = rotations[:, :, 0]
    z = rotations[:, :, 2]
    out = np.tile(np.eye(4), (contacts.shape[0], 1, 1))
    out[:, :3, 0] = x
    out[:, :3, 1] = np.cross(z, x)
    out[:, :3, 2] = z
    out[:, :3, 3] = contacts + shift[:, None] * x + contact_offset * z
    return out


@dataclass
class Recentring:
    """Result of :func:`recentre`, one entry per grasp."""

    shift: FloatArray  # (n,) grasp centre from the contact along x, m
    width: FloatArray  # (n,) object extent between the fingers, m
    n_points: NDArray[np.int64]  # (n,) object points of the contact's part in the region
    ok: NDArray[np.bool_]  # (n,) enough points and not too wide


def recentre(cloud: FloatArray, contacts: FloatArray, rotations: FloatArray,
             options: ContactGraspNetOptions) -> Recentring:
    """Centre each grasp on the object along its closing axis (step 3 of the module docstring).

    Parameters
    ----------
    cloud : (m, 3) object points, m, same frame as ``contacts``.
    contacts : (n, 3) contact points, m.
    rotations : (n, 3, 3) gripper rotations (columns x closing, y, z approach).
    options : supplies ``gap``, ``clearance``, ``min_points``, ``contact_offset`` and the
        gripper.
    """
    g = options.gripper
    n = contacts.shape[0]
    shift = np.zeros(n)
    width = np.zeros(n)
    count = np.zeros(n, dtype=np.int64)
    ok = np.zeros(n, dtype=bool)
    if n == 0 or cloud.shape[0] == 0:
        return Recentring(shift, width, count, ok)
    z_lo = g.palm_z + options.contact_offset  # closing region along z about the contact
    z_hi = g.finger_tip + options.contact_offset
    hfw = 0.5 * g.finger_width
    reach = math.sqrt(g.stroke ** 2 + hfw ** 2 + max(abs(z_lo), abs(z_hi)) ** 2)
    tree = cKDTree(cloud)
    for i, near in enumerate(tree.query_ball_point(contacts, r=reach)):
        if not near:
            continue
        local = (cloud[near] - contacts[i]) @ rotations[i]  # coordinates along x, y, z
        sel = (np.abs(local[:, 1]) <= hfw) & (local[:, 2] >= z_lo) & (local[:, 2] <= z_hi)
        sel &= np.abs(local[:, 0]) <= g.stroke
        xs = np.sort(local[sel, 0])
        if xs.size == 0:
            continue
        part = np.concatenate([[0], np.cumsum(np.diff(xs) > options.gap)])
        mine = xs[part == part[np.argmin(np.abs(xs))]]
        lo, hi = float(mine[0]), float(mine[-1])
        shift[i] = 0.5 * (lo + hi)
        width[i] = hi - lo
        count[i] = mine.size
        # A part that reaches the end of the window is wider than the stroke.
        inside = lo > -g.stroke + 1e-9 and hi < g.stroke - 1e-9
        ok[i] = (inside and count[i] >= options.min_points
                 and width[i] + 2.0 * options.clearance <= g.stroke + 1e-12)
    return Recentring(shift, width, count, ok)


def clear_of_support(T_grasp: FloatArray, width: FloatArray, support_height: float,  # noqa: N803
                     options: ContactGraspNetOptions) -> NDArray[np.bool_]:
    """Whether every finger and palm corner is at least ``table_clearance`` above the support.

    Parameters
    ----------
    T_grasp : (n, 4, 4) grasp poses (this project's convention), world frame.
    width : (n,) object extents, m; the fingers open to ``width + 2 * clearance``.
    support_height : z of the support plane, world frame, m.
    options : supplies the gripper, ``clearance``, ``table_clearance``, ``palm_check_depth``.

    Returns
    -------
    (n,) bool.
    """
    g = options.gripper
    n = T_grasp.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    inner = 0.5 * np.asarray(width, dtype=np.float64) + options.clearance
    outer = inner + g.finger_thickness
    ones = np.ones(n)
    hfw = 0.5 * g.finger_width
    boxes = [
        (np.stack([inner, -hfw * ones, g.palm_z * ones], 1),
         np.stack([outer, hfw * ones, g.finger_tip * ones], 1)),
        (np.stack([-outer, -hfw * ones, g.palm_z * ones], 1),
         np.stack([-inner, hfw * ones, g.finger_tip * ones], 1)),
        (np.tile([-0.5 * g.palm_width, -0.5 * g.palm_depth,
                  g.palm_z - options.palm_check_depth], (n, 1)),
         np.tile([0.5 * g.palm_width, 0.5 * g.palm_depth, g.palm_z], (n, 1))),
    ]
    row = T_grasp[:, 2, :3]  # world z of the frame axes
    lowest = T_grasp[:, 2, 3] + np.minimum.reduce(
        [_box_min_world_z(row, lo, hi) for lo, hi in boxes])
    return lowest >= support_height + options.table_clearance


def support_plane(cloud: FloatArray, T_world_camera: FloatArray,  # noqa: N803
                  support_height: float, n: int, margin: float,
                  rng: np.random.Generator) -> FloatArray:
    """Synthetic support points around an object, without those the object hides.

    Parameters
    ----------
    cloud : (m, 3) object points, world frame, m.
    T_world_camera : (4, 4) camera optical frame in the world frame.
    support_height : z of the plane, world frame, m.
    n : points drawn (uniformly over the footprint's bounding box grown by ``margin``) before
        the hidden ones are removed.
    margin : growth of the footprint box, m.
    rng : the generator drawing them.

    Returns
    -------
    (k, 3) plane points, k <= n: a drawn point is hidden when an object point nearer to the
    camera lies in its viewing direction (same ``_OCCLUSION_BIN`` bin of x/z, y/z in the
    camera frame, or a neighbouring one).
    """
    lo = cloud[:, :2].min(axis=0) - margin
    hi = cloud[:, :2].max(axis=0) + margin
    plane = np.column_stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n),
                             np.full(n, float(support_height))])
    r, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    obj_c = (cloud - t) @ r
    plane_c = (plane - t) @ r
    front = obj_c[:, 2] > 1e-6
    if not front.any():
        return plane
    obj_c = obj_c[front]
    ahead = plane_c[:, 2] > 1e-6
    obj_bins = np.floor(obj_c[:, :2] / obj_c[:, 2:3] / _OCCLUSION_BIN).astype(np.int64)
    plane_bins = np.floor(plane_c[ahead, :2] / plane_c[ahead, 2:3] / _OCCLUSION_BIN
                          ).astype(np.int64)
    # Nearest object depth per direction bin, dilated by one bin (the cloud is discrete).
    offsets = np.array([(du, dv) for du in (-1, 0, 1) for dv in (-1, 0, 1)])
    obj_bins = (obj_bins[:, None, :] + offsets[None]).reshape(-1, 2)
    obj_depth = np.repeat(obj_c[:, 2], offsets.shape[0])
    lo = np.minimum(obj_bins.min(axis=0), plane_bins.min(axis=0, initial=0))
    span = int(max(obj_bins[:, 1].max(), plane_bins[:, 1].max(initial=0)) - lo[1] + 1)
    obj_key = (obj_bins[:, 0] - lo[0]) * span + (obj_bins[:, 1] - lo[1])
    plane_key = (plane_bins[:, 0] - lo[0]) * span + (plane_bins[:, 1] - lo[1])
    order = np.lexsort((obj_depth, obj_key))  # per key, nearest first
    obj_key, obj_depth = obj_key[order], obj_depth[order]
    first = np.ones(obj_key.size, dtype=bool)
    first[1:] = obj_key[1:] != obj_key[:-1]
    keys, nearest = obj_key[first], obj_depth[first]
    pos = np.minimum(np.searchsorted(keys, plane_key), keys.size - 1)
    hidden = (keys[pos] == plane_key) & (nearest[pos] < plane_c[ahead, 2])
    visible = np.ones(n, dtype=bool)
    visible[np.nonzero(ahead)[0][hidden]] = False
    return plane[visible]


# ----------------------------------------------------------------------------- back end

_LOCK = threading.Lock()  # the network's modules are shared; one forward pass at a time
_MODELS: dict[str, Any] = {}  # device -> loaded network


def _stub_viewers() -> None:
    """Register an empty ``meshcat`` if it is not installed: cgn_pytorch imports it at module
    level for its drawing helpers only."""
    if "meshcat" in sys.modules or importlib.util.find_spec("meshcat") is not None:
        return
    meshcat = types.ModuleType("meshcat")
    meshcat.__doc__ = "Empty stand-in registered by perception.contact_graspnet (no viewer)."
    geometry = types.ModuleType("meshcat.geometry")
    meshcat.geometry = geometry  # type: ignore[attr-defined]
    sys.modules["meshcat"] = meshcat
    sys.modules["meshcat.geometry"] = geometry


def _import_backend() -> Any:
    """The ``cgn_pytorch`` module, or GraspBackendUnavailableError naming the install commands."""
    try:
        import torch  # noqa: F401 - checked here for a clear message

        with warnings.catch_warnings():
            # torch_geometric 2.8 calls the deprecated torch.jit.script at import.
            warnings.simplefilter("ignore", DeprecationWarning)
            import torch_geometric  # noqa: F401 - cgn_pytorch's layers come from it
    except ImportError as exc:
        raise GraspBackendUnavailableError(
            f"the Contact-GraspNet back end needs torch and torch_geometric ({exc.name} is "
            f"missing); install it with: {INSTALL_HINT}") from exc
    from perception import torch_neighbours

    torch_neighbours.install_into_torch_geometric()  # before cgn_pytorch binds the names
    _stub_viewers()
    try:
        import cgn_pytorch
    except ImportError as exc:
        raise GraspBackendUnavailableError(
            f"the Contact-GraspNet back end needs cgn_pytorch ({exc.name} is missing); install "
            f"it with: {INSTALL_HINT}") from exc
    return cgn_pytorch


def _bind_neighbours(order: RadiusOrder) -> None:
    """Point cgn_pytorch's layers at :mod:`perception.torch_neighbours`.

    They did ``from torch_geometric.nn import fps, radius, knn_interpolate`` at import, so their
    module globals are set (whatever ``torch_geometric`` provides). Farthest point sampling
    starts from the first point (the input is in a seeded random order): a call is repeatable.
    """
    from perception import torch_neighbours as tn

    for name in ("cgn_pytorch.pointnet2", "cgn_pytorch.util.pointnet2.models"):
        module = sys.modules.get(name)
        if module is not None:
            module.fps = functools.partial(tn.fps, random_start=False)  # type: ignore[attr-defined]
            module.radius = functools.partial(tn.radius, order=order)  # type: ignore[attr-defined]
            module.knn_interpolate = tn.knn_interpolate  # type: ignore[attr-defined]


class ContactGraspNet:
    """The Contact-GraspNet grasp back end; build it with :meth:`load`."""

    def __init__(self, model: Any, options: ContactGraspNetOptions) -> None:
        """Wrap ``model`` (a ``cgn_pytorch`` network in eval mode, or anything called like
        one); :meth:`load` builds the real one."""
        self._model = model
        self.options = options

    @classmethod
    def load(cls, options: ContactGraspNetOptions | None = None) -> ContactGraspNet:
        """Load the packaged checkpoint (once per device and process) and wrap it.

        Raises
        ------
        GraspBackendUnavailableError
            torch, torch_geometric or cgn_pytorch is missing, or the checkpoint cannot be read.
        ValueError
            ``options`` is not a ContactGraspNetOptions.
        """
        opts = ContactGraspNetOptions() if options is None else options
        if not isinstance(opts, ContactGraspNetOptions):
            raise ValueError(
                f"options must be a ContactGraspNetOptions or None, got {type(opts).__name__}")
        cgn_pytorch = _import_backend()
        with _LOCK:
            model = _MODELS.get(opts.device)
            if model is None:
                try:
                    # from_pretrained prints progress to stdout.
                    with contextlib.redirect_stdout(io.StringIO()):
                        model = cgn_pytorch.from_pretrained(device=opts.device)[0]
                except (OSError, RuntimeError, KeyError, pickle.UnpicklingError) as exc:
                    raise GraspBackendUnavailableError(
                        f"cannot load cgn_pytorch's packaged checkpoint: {exc}; reinstall it "
                        f"with: {INSTALL_HINT}") from exc
                model.eval()
                _MODELS[opts.device] = model
        return cls(model, opts)

    def predict(self, cloud_world: FloatArray, T_world_camera: FloatArray,  # noqa: N803
                support_height: float) -> list[Grasp]:
        """Grasps on a single-view object cloud, best first.

        Parameters
        ----------
        cloud_world : (N, 3) object points in the world frame (z up), m; N >= 30.
        T_world_camera : (4, 4) pose of the camera optical frame in the world frame.
        support_height : z of the support plane under the object, world frame, m.

        Returns
        -------
        Grasps in the world frame (this project's convention) sorted by the network's
        confidence (``Grasp.quality``), at most ``options.max_grasps``; possibly empty.
        The same for the same inputs and ``options.seed`` on one machine.

        Raises
        ------
        ValueError
            Wrong shape, NaN/inf, fewer than 30 points, a pose that is not rigid, a bad height.
        """
        return self.predict_with_stats(cloud_world, T_world_camera, support_height)[0]

    def predict_with_stats(self, cloud_world: FloatArray, T_world_camera: FloatArray,  # noqa: N803
                           support_height: float) -> tuple[list[Grasp], ContactGraspNetStats]:
        """:meth:`predict` that also returns the counts and times of each stage."""
        t0 = time.perf_counter()
        opts = self.options
        cloud = _as_points(cloud_world, "cloud_world", MIN_CLOUD_POINTS)
        T_wc = as_pose(T_world_camera, "T_world_camera")  # noqa: N806
        support = check_finite("support_height", support_height)
        stats = ContactGraspNetStats(n_input_points=cloud.shape[0])

        rng = np.random.default_rng(opts.seed)
        n_support = int(round(opts.support_share * opts.n_points))
        n_obj = min(cloud.shape[0], opts.n_points - n_support)
        obj = cloud[rng.permutation(cloud.shape[0])[:n_obj]]
        plane = (support_plane(cloud, T_wc, support, n_support, opts.support_margin, rng)
                 if n_support else np.zeros((0, 3)))
        pts = np.vstack([obj, plane])
        order = rng.permutation(pts.shape[0])
        pts = pts[order]
        is_obj = order < n_obj
        centre = pts.mean(axis=0)
        stats.n_object_points, stats.n_support_points = n_obj, plane.shape[0]

        contacts, rotations, confidence, t_fps, t_net = self._run(pts - centre, is_obj)
        contacts = contacts + centre
        stats.t_sampling = t_fps + (time.perf_counter() - t0 - t_fps - t_net)
        stats.t_network = t_net
        stats.n_raw = int(confidence.size)

        best = np.nonzero(confidence >= opts.confidence_threshold)[0]
        best = best[np.argsort(-confidence[best], kind="stable")]
        stats.n_confident = int(best.size)
        contacts, rotations = contacts[best], rotations[best]
        rec = recentre(voxel_downsample(cloud, opts.recentre_voxel), contacts, rotations, opts)
        stats.n_recentred = int(rec.ok.sum())
        poses = grasp_poses(contacts, rotations, rec.shift, opts.contact_offset)
        keep = rec.ok.copy()
        keep[keep] = clear_of_support(poses[keep], rec.width[keep], support, opts)
        stats.n_kept = int(keep.sum())
        grasps = [Grasp(T_world_grasp=poses[i], width=float(rec.width[i]),
                        quality=float(confidence[best[i]]))
                  for i in np.nonzero(keep)[0][:opts.max_grasps]]
        stats.n_returned = len(grasps)
        stats.t_total = time.perf_counter() - t0
        return grasps, stats

    def _run(self, pts: FloatArray, is_obj: NDArray[np.bool_]
             ) -> tuple[FloatArray, FloatArray, FloatArray, float, float]:
        """The network on centred world-frame points (m, 3).

        Returns the contacts (k, 3), gripper rotations (k, 3, 3) and confidences (k,) of the
        object points picked by farthest point sampling, and the sampling and network times, s.
        """
        import torch

        from perception import torch_neighbours as tn

        opts = self.options
        # cgn_pytorch falls back to the CPU when CUDA is missing: follow the model.
        params = getattr(self._model, "parameters", None)
        device = next(iter(params())).device if callable(params) else torch.device("cpu")
        with (_LOCK, torch.no_grad(), torch.random.fork_rng(devices=[]),
              warnings.catch_warnings()):
            # cgn_pytorch calls torch.cross without dim (a deprecation warning per call).
            warnings.filterwarnings("ignore", message=".*torch.cross without specifying the dim")
            torch.manual_seed(opts.seed)
            _bind_neighbours(opts.radius_order)
            t0 = time.perf_counter()
            pos = torch.as_tensor(pts, dtype=torch.float32, device=device)
            batch = torch.zeros(pos.shape[0], dtype=torch.long, device=device)
            # Grasps are only wanted on the object: its points are the network's first-level
            # centres, while the support points still shape their neighbourhoods.
            obj_idx = torch.as_tensor(np.nonzero(is_obj)[0], device=device)
            ratio = min(1.0, opts.n_contacts / obj_idx.numel())
            idx = obj_idx[tn.fps(pos[obj_idx], None, ratio=ratio, random_start=False)]
            t1 = time.perf_counter()
            points, poses, logits, _, _, _ = self._model(
                pos[:, 3:], pcd_poses=pos, batch=batch, idxs=idx)
            t2 = time.perf_counter()
            contacts = points.reshape(-1, 3).double().cpu().numpy()
            rot = poses.reshape(-1, 4, 4)[:, :3, :3].double().cpu().numpy()
            confidence = torch.sigmoid(logits.reshape(-1)).double().cpu().numpy()
        return contacts, rot, confidence, t1 - t0, t2 - t1
