"""2-D pose detectors for the receiving person: MediaPipe's BlazePose (`MediaPipePoseDetector`) or
an ONNX MoveNet (`OnnxPoseDetector`), each giving pixel keypoints (`Keypoints2D`).

Pixel convention: ``(u, v)`` = (column, row) in the pixel-index coordinates of
:class:`~perception.types.CameraIntrinsics` and :func:`~perception.pointcloud.backproject`: the
centre of the top-left pixel is (0, 0). Detectors that output coordinates normalised to the
image edges (0 = left/top edge, 1 = right/bottom edge) are mapped with ``u = x * width - 0.5``.

"Right" and "left" are the person's own (anatomical) sides, as both BlazePose and COCO name them;
the camera image must not be mirrored.

``mediapipe`` and ``onnxruntime`` are imported only when a detector builds its model, so this
module imports without them; when one is missing a ``DetectorUnavailableError`` says what to
install. No model is ever downloaded: the caller gives the model file.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from perception.exceptions import DetectorUnavailableError, PerceptionError
from perception.validation import check_finite, check_float, check_int

JOINT_NAMES = ("right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "nose")
"""The joints a :class:`Keypoints2D` carries."""

REQUIRED_JOINTS = ("right_shoulder", "right_elbow", "right_wrist")
"""The joints without which no person is reported."""

BLAZEPOSE_INDEX = {"nose": 0, "left_shoulder": 11, "right_shoulder": 12, "right_elbow": 14,
                   "right_wrist": 16}
"""Indices of the named joints among MediaPipe's 33 BlazePose landmarks."""

COCO17_INDEX = {"nose": 0, "left_shoulder": 5, "right_shoulder": 6, "right_elbow": 8,
                "right_wrist": 10}
"""Indices of the named joints among the 17 COCO keypoints (MoveNet's order)."""

MEDIAPIPE_INSTALL_HINT = ("pip install mediapipe==0.10.9 (later releases clash with kortex_api's "
                          "protobuf; docs/hardware.md)")
ONNXRUNTIME_INSTALL_HINT = "pip install 'onnxruntime>=1.17'"


class PoseDetectionError(PerceptionError):
    """A pose model returned output of an unexpected shape or kind."""


# --- 2-D keypoints -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Joint2D:
    """One detected joint: pixel (u, v) = (column, row), px, and a confidence in [0, 1]."""

    u: float
    v: float
    confidence: float

    def __post_init__(self) -> None:
        check_finite("Joint2D.u", self.u)
        check_finite("Joint2D.v", self.v)
        check_float("Joint2D", "confidence", self.confidence, 0.0, 1.0)


@dataclass(frozen=True)
class Keypoints2D:
    """One person's named joints in an image of ``width`` x ``height`` pixels (None: missing).

    Joints may lie outside the image (detectors extrapolate); lifting treats those as missing.
    """

    width: int
    height: int
    right_shoulder: Joint2D | None = None
    right_elbow: Joint2D | None = None
    right_wrist: Joint2D | None = None
    left_shoulder: Joint2D | None = None
    nose: Joint2D | None = None

    def __post_init__(self) -> None:
        check_int("Keypoints2D", "width", self.width, 1)
        check_int("Keypoints2D", "height", self.height, 1)

    def joint(self, name: str) -> Joint2D | None:
        """The joint called ``name`` (one of JOINT_NAMES)."""
        if name not in JOINT_NAMES:
            raise KeyError(f"unknown joint {name!r}; expected one of {JOINT_NAMES}")
        value: Joint2D | None = getattr(self, name)
        return value


class PoseDetector(Protocol):
    """What :class:`PersonPoseEstimator` needs of a 2-D pose detector."""

    def detect(self, rgb: NDArray[np.uint8]) -> list[Keypoints2D]:
        """Every person found in an (H, W, 3) uint8 RGB image."""
        ...


def _check_rgb(rgb: object) -> tuple[int, int]:
    """(height, width) of a valid (H, W, 3) uint8 image, else ValueError."""
    if not isinstance(rgb, np.ndarray):
        raise ValueError(f"rgb must be a numpy array, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ValueError(f"rgb must be (H, W, 3) with H, W > 0, got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
    return int(rgb.shape[0]), int(rgb.shape[1])


def _check_model_file(path: str | Path, suffix: str, what: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise DetectorUnavailableError(f"the {what} model file {p} does not exist")
    if not p.is_file():
        raise DetectorUnavailableError(f"the {what} model path {p} is not a file")
    if p.suffix.lower() != suffix:
        raise DetectorUnavailableError(
            f"the {what} model file {p} must have the suffix {suffix}, got {p.suffix!r}"
        )
    return p


def _clip_confidence(value: object) -> float:
    c = float(value)  # type: ignore[arg-type]
    return min(max(c, 0.0), 1.0) if math.isfinite(c) else 0.0


# --- MediaPipe ---------------------------------------------------------------------------------


def load_mediapipe() -> tuple[ModuleType, ModuleType, ModuleType]:
    """``mediapipe``, ``mediapipe.tasks.python`` and ``mediapipe.tasks.python.vision``.

    Raises
    ------
    DetectorUnavailableError
        When mediapipe is not installed.
    """
    try:
        mp = importlib.import_module("mediapipe")
        tasks = importlib.import_module("mediapipe.tasks.python")
        vision = importlib.import_module("mediapipe.tasks.python.vision")
    except ImportError as exc:
        raise DetectorUnavailableError(
            f"the MediaPipe pose detector needs mediapipe, which cannot be imported ({exc});"
            f" install it with: {MEDIAPIPE_INSTALL_HINT}"
        ) from exc
    return mp, tasks, vision


class MediaPipePoseDetector:
    """2-D pose from MediaPipe Tasks' ``PoseLandmarker`` (BlazePose, 33 landmarks), IMAGE mode.

    Parameters
    ----------
    model_path : a local ``pose_landmarker_*.task`` bundle (never downloaded).
    num_poses : most people reported per image.
    min_confidence : the landmarker's minimum pose detection, presence and tracking confidence.
    landmarker : a ready landmarker with ``detect(image)`` returning an object with
        ``pose_landmarks`` (a list per person of landmarks with normalised ``x``, ``y`` and
        ``visibility``); None builds MediaPipe's from ``model_path``.
    image_factory : turns the RGB array into what ``landmarker.detect`` takes; None uses
        ``mediapipe.Image`` (SRGB) for the built landmarker and passes the array unchanged to an
        injected one.

    Each joint's confidence is the landmark's ``visibility`` (else its ``presence``, else 1),
    clipped to [0, 1].

    Raises
    ------
    DetectorUnavailableError
        When the model file is missing, not a file or not ``.task``, when mediapipe is not
        installed, or when MediaPipe cannot build the landmarker from the file.
    """

    def __init__(
        self,
        model_path: str | Path,
        num_poses: int = 1,
        min_confidence: float = 0.5,
        *,
        landmarker: Any = None,
        image_factory: Callable[[NDArray[np.uint8]], Any] | None = None,
    ) -> None:
        self.model_path = _check_model_file(model_path, ".task", "MediaPipe pose")
        check_int("MediaPipePoseDetector", "num_poses", num_poses, 1)
        check_float("MediaPipePoseDetector", "min_confidence", min_confidence, 0.0, 1.0)
        self.num_poses = int(num_poses)
        self.min_confidence = float(min_confidence)
        if landmarker is None:
            mp, tasks, vision = load_mediapipe()
            options = vision.PoseLandmarkerOptions(
                base_options=tasks.BaseOptions(model_asset_path=str(self.model_path)),
                running_mode=vision.RunningMode.IMAGE,
                num_poses=self.num_poses,
                min_pose_detection_confidence=self.min_confidence,
                min_pose_presence_confidence=self.min_confidence,
                min_tracking_confidence=self.min_confidence,
            )
            try:
                landmarker = vision.PoseLandmarker.create_from_options(options)
            except (ValueError, RuntimeError) as exc:
                raise DetectorUnavailableError(
                    f"MediaPipe cannot build a pose landmarker from {self.model_path}: {exc}"
                ) from exc
            if image_factory is None:
                def image_factory(rgb: NDArray[np.uint8]) -> Any:
                    return mp.Image(image_format=mp.ImageFormat.SRGB, data=rgb)
        self._landmarker = landmarker
        self._image_factory = image_factory if image_factory is not None else (lambda rgb: rgb)

    def detect(self, rgb: NDArray[np.uint8]) -> list[Keypoints2D]:
        """Up to ``num_poses`` people in an (H, W, 3) uint8 RGB image.

        Raises
        ------
        ValueError
            When ``rgb`` is not an (H, W, 3) uint8 array.
        PoseDetectionError
            When a pose has fewer than 33 landmarks or a landmark lacks its coordinates.
        """
        h, w = _check_rgb(rgb)
        result = self._landmarker.detect(self._image_factory(np.ascontiguousarray(rgb)))
        people: list[Keypoints2D] = []
        for landmarks in list(getattr(result, "pose_landmarks", None) or [])[:self.num_poses]:
            if len(landmarks) < 33:
                raise PoseDetectionError(
                    f"a MediaPipe pose has {len(landmarks)} landmarks, expected 33 (BlazePose)"
                )
            joints: dict[str, Joint2D] = {}
            for name, index in BLAZEPOSE_INDEX.items():
                lm = landmarks[index]
                if lm.x is None or lm.y is None:
                    raise PoseDetectionError(f"MediaPipe landmark {index} ({name}) has no x, y")
                score = lm.visibility if getattr(lm, "visibility", None) is not None else (
                    lm.presence if getattr(lm, "presence", None) is not None else 1.0)
                joints[name] = Joint2D(
                    u=float(lm.x) * w - 0.5, v=float(lm.y) * h - 0.5,
                    confidence=_clip_confidence(score),
                )
            people.append(Keypoints2D(width=w, height=h, **joints))
        return people

    def close(self) -> None:
        """Release the landmarker."""
        close = getattr(self._landmarker, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> MediaPipePoseDetector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- ONNX (MoveNet) ----------------------------------------------------------------------------


def load_onnxruntime() -> ModuleType:
    """The ``onnxruntime`` module, or a DetectorUnavailableError saying how to install it."""
    try:
        return importlib.import_module("onnxruntime")
    except ImportError as exc:
        raise DetectorUnavailableError(
            f"the ONNX pose detector needs onnxruntime, which cannot be imported ({exc});"
            f" install it with: {ONNXRUNTIME_INSTALL_HINT}"
        ) from exc


_ONNX_DTYPES: dict[str, type[np.generic]] = {
    "tensor(int32)": np.int32, "tensor(uint8)": np.uint8, "tensor(float)": np.float32,
}


@dataclass(frozen=True)
class Letterbox:
    """How an image of ``width`` x ``height`` px was fitted into the model input: scaled to
    ``scaled_width`` x ``scaled_height`` px, its top-left corner at (``pad_left``, ``pad_top``)
    px of the input, the rest zero."""

    width: int
    height: int
    scaled_width: int
    scaled_height: int
    pad_left: int
    pad_top: int

    def to_image(self, x_norm: float, y_norm: float, input_w: int, input_h: int
                 ) -> tuple[float, float]:
        """Original-image pixel (u, v) of a point at normalised input coordinates."""
        x_img = (x_norm * input_w - self.pad_left) * self.width / self.scaled_width
        y_img = (y_norm * input_h - self.pad_top) * self.height / self.scaled_height
        return x_img - 0.5, y_img - 0.5


def letterbox(rgb: NDArray[np.uint8], input_size: tuple[int, int]
              ) -> tuple[NDArray[np.uint8], Letterbox]:
    """Fit ``rgb`` into an ``input_size`` = (height, width) canvas keeping its aspect ratio,
    centred, padded with zeros (as MoveNet's ``resize_with_pad`` preprocessing)."""
    h, w = _check_rgb(rgb)
    in_h, in_w = input_size
    scale = min(in_h / h, in_w / w)
    sw, sh = max(1, min(in_w, round(w * scale))), max(1, min(in_h, round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
    resized = cv2.resize(rgb, (sw, sh), interpolation=interp)
    top, left = (in_h - sh) // 2, (in_w - sw) // 2
    canvas = np.zeros((in_h, in_w, 3), dtype=np.uint8)
    canvas[top:top + sh, left:left + sw] = resized
    return canvas, Letterbox(w, h, sw, sh, left, top)


class OnnxPoseDetector:
    """2-D pose from a MoveNet-SinglePose-style ONNX model run by ``onnxruntime``.

    Model contract (``layout="movenet"``)
    ------------------------------------
    - exactly one input, shape (1, H, W, 3) with (H, W) = ``input_size`` (dynamic dimensions are
      accepted), RGB, channel last, values 0..255 unnormalised, element type int32, uint8 or
      float32 (the float input is not scaled to [0, 1]);
    - the first output holds 51 numbers, shape (1, 1, 17, 3) (any shape of 51 elements is read
      as 17 rows): per COCO-17 keypoint (nose 0, left eye, right eye, left ear, right ear, left
      shoulder 5, right shoulder 6, left elbow, right elbow 8, left wrist, right wrist 10, ...)
      the row (y, x, score) with y, x normalised to the model input's edges (0 top/left,
      1 bottom/right) and score in [0, 1];
    - one person per image (single-pose).

    The image is letterboxed (aspect kept, centred, zero padding) into the input and keypoints
    are mapped back to original pixels; a keypoint in the padding is reported missing.

    Parameters
    ----------
    model_path : a local ``.onnx`` file (never downloaded).
    input_size : the model's input (height, width), px: (192, 192) for MoveNet Lightning,
        (256, 256) for Thunder.
    layout : the output layout; only ``"movenet"``.
    session : a ready session with ``get_inputs()`` and ``run(None, feed)``; None builds an
        ``onnxruntime.InferenceSession`` on ``providers``.
    providers : onnxruntime execution providers; None uses the CPU.
    min_pose_score : no person is reported when the mean score of the named joints is below it.

    Raises
    ------
    DetectorUnavailableError
        When the model file is missing, not a file or not ``.onnx``, when onnxruntime is not
        installed or cannot load the model, or when the model's input breaks the contract.
    """

    def __init__(
        self,
        model_path: str | Path,
        input_size: tuple[int, int] = (192, 192),
        layout: str = "movenet",
        *,
        session: Any = None,
        providers: Sequence[str] | None = None,
        min_pose_score: float = 0.2,
    ) -> None:
        self.model_path = _check_model_file(model_path, ".onnx", "ONNX pose")
        if layout != "movenet":
            raise ValueError(f"OnnxPoseDetector.layout must be 'movenet', got {layout!r}")
        if len(input_size) != 2:
            raise ValueError(f"OnnxPoseDetector.input_size must be (height, width),"
                             f" got {input_size!r}")
        check_int("OnnxPoseDetector", "input_size[0]", input_size[0], 1)
        check_int("OnnxPoseDetector", "input_size[1]", input_size[1], 1)
        check_float("OnnxPoseDetector", "min_pose_score", min_pose_score, 0.0, 1.0)
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.layout = layout
        self.min_pose_score = float(min_pose_score)
        if session is None:
            ort = load_onnxruntime()
            try:
                session = ort.InferenceSession(
                    str(self.model_path), providers=list(providers or ["CPUExecutionProvider"])
                )
            except Exception as exc:  # onnxruntime raises its own untyped errors on bad files
                raise DetectorUnavailableError(
                    f"onnxruntime cannot load {self.model_path}: {exc}"
                ) from exc
        self._session = session
        self._input_name, self._input_dtype = self._check_input()

    def _check_input(self) -> tuple[str, type[np.generic]]:
        inputs = list(self._session.get_inputs())
        where = f"the ONNX pose model {self.model_path}"
        if len(inputs) != 1:
            raise DetectorUnavailableError(f"{where} has {len(inputs)} inputs, expected 1")
        arg = inputs[0]
        dtype = _ONNX_DTYPES.get(str(arg.type))
        if dtype is None:
            raise DetectorUnavailableError(
                f"{where} takes {arg.type}, expected one of {sorted(_ONNX_DTYPES)}"
            )
        shape = list(arg.shape)
        expected = [1, self.input_size[0], self.input_size[1], 3]
        if len(shape) != 4 or any(
            isinstance(d, int) and d != e for d, e in zip(shape, expected, strict=True)
        ):
            raise DetectorUnavailableError(
                f"{where} takes shape {shape}, expected {expected} (batch, height, width, RGB)"
            )
        return str(arg.name), dtype

    def detect(self, rgb: NDArray[np.uint8]) -> list[Keypoints2D]:
        """The one person in an (H, W, 3) uint8 RGB image, or [] when the model is not
        confident there is one.

        Raises
        ------
        ValueError
            When ``rgb`` is not an (H, W, 3) uint8 array.
        PoseDetectionError
            When the model's output is not 17 finite (y, x, score) rows.
        """
        h, w = _check_rgb(rgb)
        canvas, box = letterbox(rgb, self.input_size)
        tensor = canvas[None].astype(self._input_dtype)
        outputs = self._session.run(None, {self._input_name: tensor})
        if not outputs:
            raise PoseDetectionError("the ONNX pose model returned no output")
        raw = np.asarray(outputs[0], dtype=np.float64)
        if raw.size != 17 * 3:
            raise PoseDetectionError(
                f"the ONNX pose model's output has shape {raw.shape}, expected (1, 1, 17, 3)"
            )
        rows = raw.reshape(17, 3)
        if not np.all(np.isfinite(rows)):
            raise PoseDetectionError("the ONNX pose model's output holds NaN or infinite values")
        in_h, in_w = self.input_size
        joints: dict[str, Joint2D | None] = {}
        scores = []
        for name, index in COCO17_INDEX.items():
            y, x, score = rows[index]
            scores.append(_clip_confidence(score))
            u, v = box.to_image(float(x), float(y), in_w, in_h)
            inside = -0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5
            joints[name] = Joint2D(u, v, _clip_confidence(score)) if inside else None
        if float(np.mean(scores)) < self.min_pose_score:
            return []
        return [Keypoints2D(width=w, height=h, **joints)]
