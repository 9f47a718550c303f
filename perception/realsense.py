"""The wrist-mounted Intel RealSense D435i as an RGB-D source, over ``pyrealsense2``.

``pyrealsense2`` is imported only when a camera is built (:func:`load_pyrealsense2`), so this
module imports without it; when it is missing a :class:`RealSenseUnavailableError` says how to
install it. :class:`RealSenseCamera` streams colour (``rgb8``) and depth (``z16``) at the same
resolution, aligns depth to the colour camera (``rs.align(rs.stream.color)``) and returns depth
in metres, so both images share the colour stream's intrinsics and its optical frame.

Camera calibration file
-----------------------
:func:`load_camera_calibration` reads the hand-eye calibration ``T_endeffector_camera``: the pose
of the colour camera's optical frame in the arm's end-effector frame. The optical frame follows
the usual convention: z forward along the view, x right and y down in the image. The file is
JSON (``.json``) or YAML (``.yaml`` / ``.yml``) holding one mapping::

    parent_frame: end_effector_link          # must equal the expected parent frame
    child_frame: camera_color_optical_frame  # must equal the expected child frame
    translation_m: [0.0, -0.055, 0.02]       # child origin in the parent frame, m
    rotation:                                # exactly one of:
      quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]  #   unit quaternion (x, y, z, w)
      # rpy_rad: [0.0, 0.0, 1.5708]          #   fixed-axis roll, pitch, yaw about the
                                             #   parent's x, y, z (R = Rz(yaw) Ry(pitch) Rx(roll))
    metadata: {}                             # optional free-form mapping, ignored

The frame names are checked so that a file written the other way round (camera to end effector)
is refused rather than silently inverted. Any other key is refused as a likely typo.

One module over 500 lines: one device and its calibration file, whose checks (frame names,
finite numbers, rotations) are most of it.
"""

from __future__ import annotations

import importlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType, TracebackType
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from perception.exceptions import PerceptionError
from perception.types import CameraIntrinsics, FloatArray
from perception.validation import check_float, check_int

INSTALL_HINT = (
    "pip install pyrealsense2 (on Linux also install the librealsense udev rules, e.g."
    " 99-realsense-libusb.rules from the librealsense repository, so the camera is accessible"
    " without root)"
)
"""How to install the RealSense SDK's Python bindings."""

PARENT_FRAME = "end_effector_link"
"""The frame a calibration file must express the camera pose in."""

CHILD_FRAME = "camera_color_optical_frame"
"""The frame a calibration file must give the pose of (the colour camera's optical frame)."""

MAX_CALIBRATION_TRANSLATION = 0.5  # m: a wrist camera sits within a hand's length of the flange
QUATERNION_NORM_TOL = 1e-3  # a stored quaternion this far from unit length is a corrupt file
_DISTORTION_ZERO = 1e-6  # coefficients below this are taken as "no distortion"

_CALIBRATION_KEYS = {"parent_frame", "child_frame", "translation_m", "rotation", "metadata"}
_ROTATION_KEYS = ("quaternion_xyzw", "rpy_rad")


class RealSenseError(PerceptionError):
    """The RealSense camera failed (other than a frame timeout, which is a TimeoutError)."""


class RealSenseUnavailableError(RealSenseError):
    """``pyrealsense2`` is not installed or cannot be loaded."""


class CalibrationError(ValueError):
    """A camera calibration file is missing, unreadable or invalid; the message names the file
    and the field."""


def load_pyrealsense2() -> ModuleType:
    """The ``pyrealsense2`` module.

    Raises
    ------
    RealSenseUnavailableError
        When the package is not installed or its native library fails to load.
    """
    try:
        return importlib.import_module("pyrealsense2")
    except ImportError as exc:
        raise RealSenseUnavailableError(
            f"the RealSense camera needs pyrealsense2, which cannot be imported ({exc});"
            f" install it with: {INSTALL_HINT}"
        ) from exc


# --- calibration -------------------------------------------------------------------------------


def _rotation_from_quaternion(q: FloatArray) -> FloatArray:
    x, y, z, w = q
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ])


def _rotation_from_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def _numbers(path: Path, field: str, value: object, size: int) -> FloatArray:
    """``value`` as ``size`` finite floats, else CalibrationError naming the file and field."""
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise CalibrationError(f"{path}: {field} must be a list of {size} numbers, got {value!r}")
    out = np.empty(size)
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            raise CalibrationError(f"{path}: {field}[{i}] must be a number, got {item!r}")
        if not math.isfinite(item):
            raise CalibrationError(f"{path}: {field}[{i}] must be finite, got {item!r}")
        out[i] = float(item)
    return out


def _read_mapping(path: Path) -> dict[str, Any]:
    suffix = path.suffix.lower()
    if suffix not in (".json", ".yaml", ".yml"):
        raise CalibrationError(
            f"{path}: unsupported calibration file type {suffix!r} (use .json, .yaml or .yml)"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read the calibration file: {exc}") from exc
    try:
        data = json.loads(text) if suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise CalibrationError(f"{path}: cannot parse the calibration file: {exc}") from exc
    if not isinstance(data, dict):
        raise CalibrationError(
            f"{path}: the calibration file must hold a mapping, got {type(data).__name__}"
        )
    return data


def load_camera_calibration(
    path: str | Path, parent_frame: str = PARENT_FRAME, child_frame: str = CHILD_FRAME
) -> FloatArray:
    """Read ``T_endeffector_camera`` from a calibration file (format in the module docstring).

    Parameters
    ----------
    path : the ``.json``, ``.yaml`` or ``.yml`` file.
    parent_frame : the frame name the file's ``parent_frame`` must equal.
    child_frame : the frame name the file's ``child_frame`` must equal.

    Returns
    -------
    (4, 4) pose of the colour optical frame in the end-effector frame (m); the quaternion is
    normalised, so the rotation block is orthonormal to machine precision.

    Raises
    ------
    CalibrationError
        When the file is missing, unreadable or unparsable, a key is missing or unknown, a frame
        name differs, a value is not 3 (or 4) finite numbers, the quaternion's norm is more than
        1e-3 from 1, or the translation is 0.5 m or longer.
    """
    p = Path(path)
    if not p.exists():
        raise CalibrationError(f"{p}: the calibration file does not exist")
    if not p.is_file():
        raise CalibrationError(f"{p}: the calibration path is not a file")
    data = _read_mapping(p)
    unknown = sorted(set(map(str, data)) - _CALIBRATION_KEYS)
    if unknown:
        raise CalibrationError(f"{p}: unknown key(s) {unknown} (allowed:"
                               f" {sorted(_CALIBRATION_KEYS)})")
    for key in ("parent_frame", "child_frame", "translation_m", "rotation"):
        if key not in data:
            raise CalibrationError(f"{p}: missing key {key!r}")
    for key, expected in (("parent_frame", parent_frame), ("child_frame", child_frame)):
        if data[key] != expected:
            raise CalibrationError(
                f"{p}: {key} must be {expected!r}, got {data[key]!r} (is the transform inverted?)"
            )
    if "metadata" in data and not isinstance(data["metadata"], dict):
        raise CalibrationError(f"{p}: metadata must be a mapping, got {data['metadata']!r}")
    translation = _numbers(p, "translation_m", data["translation_m"], 3)
    if np.linalg.norm(translation) >= MAX_CALIBRATION_TRANSLATION:
        raise CalibrationError(
            f"{p}: translation_m has length {np.linalg.norm(translation):.3f} m; a wrist camera"
            f" must be within {MAX_CALIBRATION_TRANSLATION} m of the end effector (units not m?)"
        )
    rotation = data["rotation"]
    if not isinstance(rotation, dict):
        raise CalibrationError(f"{p}: rotation must be a mapping, got {rotation!r}")
    given = [k for k in rotation if k in _ROTATION_KEYS]
    extra = sorted(set(map(str, rotation)) - set(_ROTATION_KEYS))
    if extra:
        raise CalibrationError(f"{p}: unknown key(s) {extra} in rotation (allowed:"
                               f" {list(_ROTATION_KEYS)})")
    if len(given) != 1:
        raise CalibrationError(
            f"{p}: rotation must hold exactly one of {list(_ROTATION_KEYS)}, got {given}"
        )
    if given[0] == "quaternion_xyzw":
        q = _numbers(p, "rotation.quaternion_xyzw", rotation["quaternion_xyzw"], 4)
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            raise CalibrationError(
                f"{p}: rotation.quaternion_xyzw must be a unit quaternion, norm is {norm:.6f}"
            )
        rot = _rotation_from_quaternion(q / norm)
    else:
        rpy = _numbers(p, "rotation.rpy_rad", rotation["rpy_rad"], 3)
        rot = _rotation_from_rpy(*(float(a) for a in rpy))
    T = np.eye(4)
    T[:3, :3] = rot
    T[:3, 3] = translation
    return T


# --- camera ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RealSenseOptions:
    """Settings of :class:`RealSenseCamera`.

    Attributes
    ----------
    serial : serial number of the camera to open; None opens the first one found.
    width, height : resolution of both streams, pixels.
    fps : frame rate of both streams, Hz.
    frame_timeout : longest wait for one frameset in ``read``, s.
    depth_min, depth_max : depths outside [depth_min, depth_max] m are marked invalid (0); the
        D435i's stereo depth is unreliable below about 0.1 m and noisy beyond about 3 m.
    spatial_filter, temporal_filter : run the SDK's edge-preserving spatial and temporal depth
        filters (before alignment, as the SDK recommends).
    warmup_frames : framesets discarded in ``start`` so auto exposure settles.
    calibration : calibration file giving ``T_endeffector_camera``; None leaves it the identity
        (and says so in ``RealSenseCamera.warnings``).
    """

    serial: str | None = None
    width: int = 640
    height: int = 480
    fps: int = 30
    frame_timeout: float = 1.0
    depth_min: float = 0.1
    depth_max: float = 3.0
    spatial_filter: bool = False
    temporal_filter: bool = False
    warmup_frames: int = 10
    calibration: str | Path | None = None

    def __post_init__(self) -> None:
        owner = "RealSenseOptions"
        if self.serial is not None and (not isinstance(self.serial, str) or not self.serial):
            raise ValueError(f"{owner}.serial must be a non-empty string or None,"
                             f" got {self.serial!r}")
        check_int(owner, "width", self.width, 1)
        check_int(owner, "height", self.height, 1)
        check_int(owner, "fps", self.fps, 1)
        check_int(owner, "warmup_frames", self.warmup_frames, 0)
        check_float(owner, "frame_timeout", self.frame_timeout, 0.0, 60.0, low_open=True)
        check_float(owner, "depth_min", self.depth_min, 0.0)
        check_float(owner, "depth_max", self.depth_max, 0.0, low_open=True)
        if self.depth_min >= self.depth_max:
            raise ValueError(f"{owner}.depth_min ({self.depth_min}) must be below depth_max"
                             f" ({self.depth_max})")
        for name in ("spatial_filter", "temporal_filter"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{owner}.{name} must be a bool, got {getattr(self, name)!r}")
        if self.calibration is not None and not isinstance(self.calibration, (str, Path)):
            raise ValueError(f"{owner}.calibration must be a path or None,"
                             f" got {self.calibration!r}")


class RealSenseCamera:
    """Colour and depth-aligned-to-colour frames from a RealSense D435i.

    Parameters
    ----------
    options : stream, validity and calibration settings.
    rs : the ``pyrealsense2`` module (or a stand-in with the same API); None imports it.

    Attributes
    ----------
    T_endeffector_camera : (4, 4) pose of the colour optical frame in the end-effector frame;
        from ``options.calibration``, else the identity.
    warnings : what the caller should know is approximate: a missing calibration, ignored lens
        distortion. Filled in the constructor and in ``start``.
    intrinsics : the colour stream's pinhole intrinsics, set by ``start`` (None before).
    depth_scale : metres per raw depth unit, set by ``start`` (None before).
    distortion_model : name of the colour stream's distortion model, set by ``start``.
    distortion_coeffs : its five coefficients, set by ``start``; ignored (see ``start``).
    timestamp_domain : name of the clock of the frame stamps, set by the first ``read``.

    Raises
    ------
    RealSenseUnavailableError
        When ``rs`` is None and ``pyrealsense2`` cannot be imported.
    CalibrationError
        When ``options.calibration`` names an invalid file.
    """

    def __init__(self, options: RealSenseOptions | None = None, rs: Any = None) -> None:
        self.options = options if options is not None else RealSenseOptions()
        self._rs = rs if rs is not None else load_pyrealsense2()
        self.warnings: list[str] = []
        if self.options.calibration is not None:
            self.T_endeffector_camera = load_camera_calibration(self.options.calibration)
        else:
            self.T_endeffector_camera = np.eye(4)
            self.warnings.append(
                "no camera calibration given: T_endeffector_camera is the identity"
            )
        self.intrinsics: CameraIntrinsics | None = None
        self.depth_scale: float | None = None
        self.distortion_model: str | None = None
        self.distortion_coeffs: tuple[float, ...] = ()
        self.timestamp_domain: str | None = None
        self._pipeline: Any = None
        self._align: Any = None
        self._filters: list[Any] = []

    @property
    def started(self) -> bool:
        """True between ``start`` and ``stop``."""
        return self._pipeline is not None

    def start(self) -> None:
        """Open the camera and start streaming colour (rgb8) and depth (z16).

        Reads the depth scale from the depth sensor and the colour stream's intrinsics. Lens
        distortion is ignored: the intrinsics are used as a pinhole model. D400 colour streams
        report (inverse) Brown-Conrady with all-zero coefficients, so nothing is lost there;
        non-zero coefficients are recorded in ``distortion_coeffs`` and noted in ``warnings``.

        Raises
        ------
        RealSenseError
            When the pipeline cannot start (no camera, wrong serial, unsupported mode) or the
            started streams differ from the requested resolution.
        TimeoutError
            When a warm-up frameset does not arrive within ``options.frame_timeout``.
        """
        if self.started:
            return
        rs, opt = self._rs, self.options
        config = rs.config()
        if opt.serial is not None:
            config.enable_device(opt.serial)
        config.enable_stream(rs.stream.color, opt.width, opt.height, rs.format.rgb8, opt.fps)
        config.enable_stream(rs.stream.depth, opt.width, opt.height, rs.format.z16, opt.fps)
        pipeline = rs.pipeline()
        which = f"serial {opt.serial}" if opt.serial else "the first camera"
        try:
            profile = pipeline.start(config)
        except RuntimeError as exc:
            raise RealSenseError(
                f"cannot start the RealSense pipeline on {which} at {opt.width}x{opt.height}"
                f" @ {opt.fps} Hz: {exc}"
            ) from exc
        try:
            self._configure(profile)
        except BaseException:
            pipeline.stop()
            raise
        self._pipeline = pipeline
        try:
            for _ in range(opt.warmup_frames):
                self._wait_for_frames()
        except BaseException:
            self.stop()
            raise

    def _configure(self, profile: Any) -> None:
        rs, opt = self._rs, self.options
        scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        if not math.isfinite(scale) or scale <= 0.0:
            raise RealSenseError(f"the depth sensor reports an unusable depth scale {scale!r}")
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        if (int(intr.width), int(intr.height)) != (opt.width, opt.height):
            raise RealSenseError(
                f"the colour stream started at {intr.width}x{intr.height}, not the requested"
                f" {opt.width}x{opt.height}"
            )
        self.depth_scale = scale
        self.intrinsics = CameraIntrinsics(
            fx=float(intr.fx), fy=float(intr.fy), cx=float(intr.ppx), cy=float(intr.ppy),
            width=int(intr.width), height=int(intr.height),
        )
        model = getattr(intr, "model", None)
        self.distortion_model = getattr(model, "name", None) or str(model)
        self.distortion_coeffs = tuple(float(c) for c in getattr(intr, "coeffs", ()))
        if any(abs(c) > _DISTORTION_ZERO for c in self.distortion_coeffs):
            self.warnings.append(
                f"the colour stream reports {self.distortion_model} distortion"
                f" {list(self.distortion_coeffs)}, which is ignored (pinhole model)"
            )
        self._align = rs.align(rs.stream.color)
        self._filters = []
        if opt.spatial_filter:
            self._filters.append(rs.spatial_filter())
        if opt.temporal_filter:
            self._filters.append(rs.temporal_filter())

    def _wait_for_frames(self) -> tuple[Any, Any]:
        """The next (colour, aligned depth) frame pair, retrying incomplete framesets until
        ``options.frame_timeout`` has passed; TimeoutError after that."""
        timeout = self.options.frame_timeout
        t0 = time.monotonic()
        while True:
            remaining = timeout - (time.monotonic() - t0)
            if remaining <= 0.0:
                raise TimeoutError(
                    f"no complete RealSense frameset within {time.monotonic() - t0:.3f} s"
                    f" (timeout {timeout:.3f} s)"
                )
            try:
                frames = self._pipeline.wait_for_frames(timeout_ms=max(1, round(remaining * 1e3)))
            except RuntimeError as exc:
                # pyrealsense2 reports a timeout as RuntimeError("Frame didn't arrive within N")
                waited = time.monotonic() - t0
                if "didn't arrive" in str(exc) or waited >= timeout:
                    raise TimeoutError(
                        f"no RealSense frameset within {waited:.3f} s (timeout {timeout:.3f} s):"
                        f" {exc}"
                    ) from exc
                raise RealSenseError(f"reading the RealSense camera failed: {exc}") from exc
            for block in self._filters:
                frames = block.process(frames).as_frameset()
            aligned = self._align.process(frames)
            color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
            if color and depth:
                return color, depth

    def read(self) -> tuple[NDArray[np.uint8], NDArray[np.float32], CameraIntrinsics, float]:
        """One frame: colour, depth aligned to colour, intrinsics and stamp.

        Returns
        -------
        rgb : (H, W, 3) uint8, a copy owned by the caller.
        depth : (H, W) float32, metres along the colour camera's optical axis, aligned to the
            colour pixels; 0 where the sensor gave no depth or it is outside
            [depth_min, depth_max].
        intrinsics : the colour stream's pinhole intrinsics (of both images).
        stamp : the colour frame's timestamp, s, on the clock named by ``timestamp_domain``
            (usually the host's system time; not the platform's clock).

        Raises
        ------
        RealSenseError
            When the camera was not started, or reading fails other than by a timeout, or a
            frame has an unexpected shape.
        TimeoutError
            When no complete frameset arrives within ``options.frame_timeout``.
        """
        if not self.started or self.intrinsics is None or self.depth_scale is None:
            raise RealSenseError("read() before start(): the RealSense camera is not streaming")
        color, depth_frame = self._wait_for_frames()
        h, w = self.intrinsics.height, self.intrinsics.width
        rgb = np.array(np.asanyarray(color.get_data()), dtype=np.uint8, copy=True)
        raw = np.asanyarray(depth_frame.get_data())
        if rgb.shape != (h, w, 3):
            raise RealSenseError(f"the colour frame has shape {rgb.shape}, expected {(h, w, 3)}")
        if raw.shape != (h, w):
            raise RealSenseError(f"the aligned depth frame has shape {raw.shape},"
                                 f" expected {(h, w)}")
        metres = raw.astype(np.float64) * self.depth_scale  # float64 so the bounds are exact
        opt = self.options
        metres[(raw == 0) | (metres < opt.depth_min) | (metres > opt.depth_max)] = 0.0
        depth = metres.astype(np.float32)
        domain = color.get_frame_timestamp_domain() if hasattr(
            color, "get_frame_timestamp_domain") else None
        self.timestamp_domain = None if domain is None else (
            getattr(domain, "name", None) or str(domain))
        stamp = float(color.get_timestamp()) * 1e-3  # the SDK stamps frames in ms
        return rgb, depth, self.intrinsics, stamp

    def stop(self) -> None:
        """Stop streaming and release the camera; safe to call when not started."""
        pipeline, self._pipeline = self._pipeline, None
        if pipeline is not None:
            pipeline.stop()

    def __enter__(self) -> RealSenseCamera:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
