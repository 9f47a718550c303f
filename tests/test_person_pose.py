"""Person pose on real frames: 2-D detector adapters (with stand-ins for MediaPipe and
onnxruntime), lifting to 3-D on rendered depth, the One-Euro tracker and ``people()``."""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from perception.exceptions import DetectorUnavailableError
from perception.person_pose import PersonPoseEstimator
from perception.person_tracking import OneEuroFilter, PersonTracker, PersonTrackerOptions
from perception.pose_detectors import (
    BLAZEPOSE_INDEX,
    COCO17_INDEX,
    Joint2D,
    Keypoints2D,
    MediaPipePoseDetector,
    OnnxPoseDetector,
    PoseDetectionError,
    letterbox,
    load_mediapipe,
    load_onnxruntime,
)
from perception.pose_lifting import (
    LiftOptions,
    PoseLiftError,
    lift_keypoints,
    lift_keypoints_or_raise,
)
from perception.types import CameraIntrinsics, HumanKeypoints, RGBDFrame

INTR = CameraIntrinsics(fx=600.0, fy=600.0, cx=319.5, cy=239.5, width=640, height=480)
BACKGROUND = 2.8  # m, a wall behind the person

# camera 1.2 m up, looking along world +x: optical x = -y, optical y = -z, optical z = +x
T_WORLD_CAMERA = np.array([
    [0.0, 0.0, 1.0, 0.0],
    [-1.0, 0.0, 0.0, 0.0],
    [0.0, -1.0, 0.0, 1.2],
    [0.0, 0.0, 0.0, 1.0],
])

# the receiving person's right arm, world frame, m (upper arm 0.28 m, forearm 0.26 m)
ARM = {
    "right_shoulder": np.array([1.30, 0.10, 1.40]),
    "right_elbow": np.array([1.25, 0.12, 1.12]),
    "right_wrist": np.array([1.00, 0.10, 1.05]),
    "left_shoulder": np.array([1.32, -0.25, 1.40]),
    "nose": np.array([1.25, -0.07, 1.62]),
}


def project(T_world_camera: np.ndarray, p_world: np.ndarray,
            intr: CameraIntrinsics = INTR) -> tuple[float, float, float]:
    """Pixel (u, v) and depth z (m) of a world point."""
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    x, y, z = R.T @ (p_world - t)
    return intr.fx * x / z + intr.cx, intr.fy * y / z + intr.cy, z


def keypoints_for(points: dict[str, np.ndarray], T: np.ndarray = T_WORLD_CAMERA,
                  confidence: float = 0.9) -> Keypoints2D:
    joints = {}
    for name, p in points.items():
        u, v, _ = project(T, p)
        joints[name] = Joint2D(u, v, confidence)
    return Keypoints2D(width=INTR.width, height=INTR.height, **joints)


def render(points: dict[str, np.ndarray], T: np.ndarray = T_WORLD_CAMERA,
           radius_px: int = 4, background: float = BACKGROUND) -> np.ndarray:
    """Depth image (m) of flat discs at each joint's depth in front of a wall."""
    depth = np.full((INTR.height, INTR.width), background, np.float32)
    rows, cols = np.mgrid[0:INTR.height, 0:INTR.width]
    drawn = sorted(points.values(), key=lambda p: -project(T, p)[2])  # far first
    for p in drawn:
        u, v, z = project(T, p)
        disc = (cols - u) ** 2 + (rows - v) ** 2 <= radius_px ** 2
        depth[disc] = z
    return depth


def pixel(points: dict[str, np.ndarray], name: str, T: np.ndarray = T_WORLD_CAMERA
          ) -> tuple[int, int]:
    u, v, _ = project(T, points[name])
    return int(round(v)), int(round(u))


def frame_for(depth: np.ndarray, stamp: float = 0.0, T: np.ndarray = T_WORLD_CAMERA
              ) -> RGBDFrame:
    rgb = np.zeros((INTR.height, INTR.width, 3), np.uint8)
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=INTR, T_world_camera=T, stamp=stamp)


# --- Keypoints2D -------------------------------------------------------------------------------


def test_joint_and_keypoints_are_validated() -> None:
    with pytest.raises(ValueError, match="confidence"):
        Joint2D(1.0, 2.0, 1.5)
    with pytest.raises(ValueError, match="Joint2D.u"):
        Joint2D(float("nan"), 2.0, 0.5)
    with pytest.raises(ValueError, match="width"):
        Keypoints2D(width=0, height=10)
    kp = Keypoints2D(width=4, height=3, nose=Joint2D(1.0, 1.0, 0.5))
    assert kp.joint("nose") == Joint2D(1.0, 1.0, 0.5) and kp.joint("right_wrist") is None
    with pytest.raises(KeyError):
        kp.joint("left_knee")


# --- MediaPipe ---------------------------------------------------------------------------------


def _landmark(x: float, y: float, visibility: float | None = 0.9,
              presence: float | None = None) -> SimpleNamespace:
    return SimpleNamespace(x=x, y=y, z=0.0, visibility=visibility, presence=presence)


class FakeLandmarker:
    def __init__(self, poses: list[list[SimpleNamespace]]):
        self.poses, self.closed = poses, False
        self.images: list[Any] = []

    def detect(self, image: Any) -> SimpleNamespace:
        self.images.append(image)
        return SimpleNamespace(pose_landmarks=self.poses, pose_world_landmarks=[])

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def task_file(tmp_path: Path) -> Path:
    path = tmp_path / "pose_landmarker_full.task"
    path.write_bytes(b"not a real model")
    return path


def _blazepose(pixels: dict[str, tuple[float, float]], w: int, h: int,
               **extra: SimpleNamespace) -> list[SimpleNamespace]:
    landmarks = [_landmark(0.01, 0.99, 0.0) for _ in range(33)]  # the other joints: junk
    for name, (u, v) in pixels.items():
        landmarks[BLAZEPOSE_INDEX[name]] = _landmark((u + 0.5) / w, (v + 0.5) / h)
    for name, lm in extra.items():
        landmarks[BLAZEPOSE_INDEX[name]] = lm
    return landmarks


def test_mediapipe_maps_blazepose_landmarks_to_pixels(task_file: Path) -> None:
    w, h = 640, 480
    want = {"right_shoulder": (300.0, 200.0), "right_elbow": (310.0, 280.0),
            "right_wrist": (350.0, 330.5), "left_shoulder": (200.0, 205.0), "nose": (250.0, 120.0)}
    fake = FakeLandmarker([_blazepose(want, w, h)])
    detector = MediaPipePoseDetector(task_file, landmarker=fake)
    rgb = np.zeros((h, w, 3), np.uint8)
    (kp,) = detector.detect(rgb)
    assert (kp.width, kp.height) == (w, h)
    for name, (u, v) in want.items():
        joint = kp.joint(name)
        assert joint is not None
        assert (joint.u, joint.v) == pytest.approx((u, v), abs=1e-9), name
        assert joint.confidence == pytest.approx(0.9)
    assert fake.images[0] is not None and fake.images[0].shape == (h, w, 3)


def test_mediapipe_confidence_is_visibility_clipped(task_file: Path) -> None:
    pose = _blazepose({}, 10, 10,
                      right_shoulder=_landmark(0.5, 0.5, visibility=1.3),
                      right_elbow=_landmark(0.5, 0.5, visibility=-0.2),
                      right_wrist=_landmark(0.5, 0.5, visibility=None, presence=0.4),
                      nose=_landmark(0.5, 0.5, visibility=None, presence=None))
    (kp,) = MediaPipePoseDetector(task_file, landmarker=FakeLandmarker([pose])).detect(
        np.zeros((10, 10, 3), np.uint8))
    conf = {}
    for name in ("right_shoulder", "right_elbow", "right_wrist", "nose"):
        joint = kp.joint(name)
        assert joint is not None
        conf[name] = joint.confidence
    assert conf == {"right_shoulder": 1.0, "right_elbow": 0.0, "right_wrist": 0.4, "nose": 1.0}


def test_mediapipe_several_people_and_none(task_file: Path) -> None:
    poses = [_blazepose({}, 10, 10) for _ in range(3)]
    rgb = np.zeros((10, 10, 3), np.uint8)
    assert len(MediaPipePoseDetector(task_file, num_poses=2,
                                     landmarker=FakeLandmarker(poses)).detect(rgb)) == 2
    assert MediaPipePoseDetector(task_file, landmarker=FakeLandmarker([])).detect(rgb) == []


def test_mediapipe_refuses_short_poses_and_bad_images(task_file: Path) -> None:
    detector = MediaPipePoseDetector(task_file, landmarker=FakeLandmarker([[_landmark(0, 0)]]))
    with pytest.raises(PoseDetectionError, match="33"):
        detector.detect(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        detector.detect(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(ValueError, match="H, W, 3"):
        detector.detect(np.zeros((4, 4), np.uint8))


def test_mediapipe_model_file_is_checked(tmp_path: Path, task_file: Path) -> None:
    fake = FakeLandmarker([])
    with pytest.raises(DetectorUnavailableError, match="does not exist"):
        MediaPipePoseDetector(tmp_path / "nope.task", landmarker=fake)
    with pytest.raises(DetectorUnavailableError, match="not a file"):
        (tmp_path / "dir.task").mkdir()
        MediaPipePoseDetector(tmp_path / "dir.task", landmarker=fake)
    other = tmp_path / "pose.tflite"
    other.write_bytes(b"")
    with pytest.raises(DetectorUnavailableError, match=r"\.task"):
        MediaPipePoseDetector(other, landmarker=fake)
    with pytest.raises(ValueError, match="num_poses"):
        MediaPipePoseDetector(task_file, num_poses=0, landmarker=fake)
    with pytest.raises(ValueError, match="min_confidence"):
        MediaPipePoseDetector(task_file, min_confidence=1.5, landmarker=fake)


def test_mediapipe_missing_package_names_the_install(
    monkeypatch: pytest.MonkeyPatch, task_file: Path
) -> None:
    monkeypatch.setitem(sys.modules, "mediapipe", None)
    with pytest.raises(DetectorUnavailableError, match=r"pip install mediapipe==0\.10\.9"):
        load_mediapipe()
    with pytest.raises(DetectorUnavailableError, match="mediapipe"):
        MediaPipePoseDetector(task_file)


def test_mediapipe_builds_an_image_mode_landmarker(
    monkeypatch: pytest.MonkeyPatch, task_file: Path
) -> None:
    made: dict[str, Any] = {}
    fake = FakeLandmarker([])

    class Options:
        def __init__(self, **kwargs: Any):
            made["options"] = kwargs

    def create_from_options(options: Options) -> FakeLandmarker:
        return fake

    mp = ModuleType("mediapipe")
    mp.ImageFormat = SimpleNamespace(SRGB="SRGB")  # type: ignore[attr-defined]
    mp.Image = lambda image_format, data: ("image", image_format, data.shape)  # type: ignore[attr-defined]
    tasks = ModuleType("mediapipe.tasks.python")
    tasks.BaseOptions = lambda model_asset_path: ("base", model_asset_path)  # type: ignore[attr-defined]
    vision = ModuleType("mediapipe.tasks.python.vision")
    vision.PoseLandmarkerOptions = Options  # type: ignore[attr-defined]
    vision.RunningMode = SimpleNamespace(IMAGE="IMAGE")  # type: ignore[attr-defined]
    vision.PoseLandmarker = SimpleNamespace(  # type: ignore[attr-defined]
        create_from_options=create_from_options)
    for name, module in (("mediapipe", mp), ("mediapipe.tasks", ModuleType("mediapipe.tasks")),
                         ("mediapipe.tasks.python", tasks),
                         ("mediapipe.tasks.python.vision", vision)):
        monkeypatch.setitem(sys.modules, name, module)
    with MediaPipePoseDetector(task_file, num_poses=2, min_confidence=0.6) as detector:
        detector.detect(np.zeros((5, 7, 3), np.uint8))
    opts = made["options"]
    assert opts["base_options"] == ("base", str(task_file))
    assert opts["running_mode"] == "IMAGE" and opts["num_poses"] == 2
    assert opts["min_pose_detection_confidence"] == pytest.approx(0.6)
    assert fake.images == [("image", "SRGB", (5, 7, 3))]
    assert fake.closed


# --- ONNX (MoveNet) ----------------------------------------------------------------------------

# a distinct colour per marked COCO keypoint
MARKER_COLOURS = {6: (255, 0, 0), 8: (0, 255, 0), 10: (0, 0, 255), 5: (255, 255, 0),
                  0: (0, 255, 255)}


class MarkerSession:
    """A MoveNet stand-in: finds each coloured marker in the input tensor and reports its
    centre normalised to the input, score 0.9; unmarked keypoints score 0.05."""

    def __init__(self, shape: tuple[Any, ...] = (1, 192, 192, 3), kind: str = "tensor(int32)",
                 output_shape: tuple[int, ...] = (1, 1, 17, 3)):
        self.shape, self.kind, self.output_shape = shape, kind, output_shape
        self.feeds: list[np.ndarray] = []

    def get_inputs(self) -> list[SimpleNamespace]:
        return [SimpleNamespace(name="input", shape=list(self.shape), type=self.kind)]

    def run(self, names: Any, feed: dict[str, np.ndarray]) -> list[np.ndarray]:
        x = feed["input"]
        self.feeds.append(x)
        img = x[0].astype(np.int64)
        h, w = img.shape[:2]
        out = np.zeros((17, 3), np.float32)
        out[:, :2], out[:, 2] = 0.5, 0.05
        for index, colour in MARKER_COLOURS.items():
            mask = np.all(np.abs(img - np.array(colour)) <= 40, axis=2)
            if mask.any():
                rows, cols = np.nonzero(mask)
                out[index] = ((rows.mean() + 0.5) / h, (cols.mean() + 0.5) / w, 0.9)
        return [out.reshape(self.output_shape)]


@pytest.fixture
def onnx_file(tmp_path: Path) -> Path:
    path = tmp_path / "movenet_lightning.onnx"
    path.write_bytes(b"not a real model")
    return path


def _marked_image(h: int, w: int, centres: dict[int, tuple[int, int]], half: int = 10
                  ) -> np.ndarray:
    img = np.full((h, w, 3), 90, np.uint8)
    for index, (u, v) in centres.items():
        img[v - half:v + half + 1, u - half:u + half + 1] = MARKER_COLOURS[index]
    return img


@pytest.mark.parametrize(("h", "w"), [(480, 640), (640, 480), (300, 300)])
def test_onnx_maps_keypoints_back_through_the_letterbox(onnx_file: Path, h: int, w: int
                                                        ) -> None:
    centres = {6: (int(w * 0.3), int(h * 0.4)), 8: (int(w * 0.35), int(h * 0.6)),
               10: (int(w * 0.6), int(h * 0.7)), 5: (int(w * 0.7), int(h * 0.41)),
               0: (int(w * 0.5), int(h * 0.2))}
    session = MarkerSession()
    detector = OnnxPoseDetector(onnx_file, session=session)
    (kp,) = detector.detect(_marked_image(h, w, centres))
    assert (kp.width, kp.height) == (w, h)
    names = {v: k for k, v in COCO17_INDEX.items()}
    for index, (u, v) in centres.items():
        joint = kp.joint(names[index])
        assert joint is not None
        # one model pixel spans w / 192 image pixels here
        assert abs(joint.u - u) <= 0.6 * max(h, w) / 192 and abs(joint.v - v) <= 0.6 * max(
            h, w) / 192, names[index]
        assert joint.confidence == pytest.approx(0.9)
    fed = session.feeds[0]
    assert fed.shape == (1, 192, 192, 3) and fed.dtype == np.int32


def test_letterbox_geometry_and_inverse() -> None:
    canvas, box = letterbox(np.zeros((480, 640, 3), np.uint8), (192, 192))
    assert canvas.shape == (192, 192, 3)
    assert (box.scaled_width, box.scaled_height, box.pad_left, box.pad_top) == (192, 144, 0, 24)
    # the image's corners map to the content's corners
    assert box.to_image(0.0, 24 / 192, 192, 192) == pytest.approx((-0.5, -0.5))
    assert box.to_image(1.0, 168 / 192, 192, 192) == pytest.approx((639.5, 479.5))
    _, tall = letterbox(np.zeros((640, 480, 3), np.uint8), (256, 192))
    assert (tall.scaled_width, tall.scaled_height, tall.pad_left, tall.pad_top) == (
        192, 256, 0, 0)


def test_onnx_keypoint_in_the_padding_is_missing(onnx_file: Path) -> None:
    class PaddingSession(MarkerSession):
        def run(self, names: Any, feed: dict[str, np.ndarray]) -> list[np.ndarray]:
            out = np.full((1, 1, 17, 3), 0.5, np.float32)
            out[0, 0, :, 2] = 0.8
            out[0, 0, 10, 0] = 0.05  # y in the top padding band (24 px of 192)
            return [out]

    (kp,) = OnnxPoseDetector(onnx_file, session=PaddingSession()).detect(
        np.zeros((480, 640, 3), np.uint8))
    assert kp.right_wrist is None and kp.right_elbow is not None


@pytest.mark.parametrize(("kind", "dtype"), [("tensor(uint8)", np.uint8),
                                             ("tensor(float)", np.float32)])
def test_onnx_input_element_types(onnx_file: Path, kind: str, dtype: type) -> None:
    session = MarkerSession(shape=("batch", 192, 192, 3), kind=kind)
    OnnxPoseDetector(onnx_file, session=session).detect(np.full((50, 60, 3), 200, np.uint8))
    fed = session.feeds[0]
    assert fed.dtype == dtype and fed.max() == 200  # 0..255, not normalised


def test_onnx_low_scores_report_no_person(onnx_file: Path) -> None:
    detector = OnnxPoseDetector(onnx_file, session=MarkerSession())
    assert detector.detect(np.full((64, 64, 3), 90, np.uint8)) == []


def test_onnx_contract_violations(onnx_file: Path, tmp_path: Path) -> None:
    with pytest.raises(DetectorUnavailableError, match="shape"):
        OnnxPoseDetector(onnx_file, session=MarkerSession(shape=(1, 3, 192, 192)))
    with pytest.raises(DetectorUnavailableError, match="shape"):
        OnnxPoseDetector(onnx_file, input_size=(256, 256), session=MarkerSession())
    with pytest.raises(DetectorUnavailableError, match="tensor"):
        OnnxPoseDetector(onnx_file, session=MarkerSession(kind="tensor(double)"))
    detector = OnnxPoseDetector(onnx_file, session=MarkerSession(output_shape=(1, 17, 3)))
    detector.detect(np.zeros((8, 8, 3), np.uint8))  # any 51-element output is read

    class WrongOutput(MarkerSession):
        def run(self, names: Any, feed: dict[str, np.ndarray]) -> list[np.ndarray]:
            return [np.zeros((1, 6, 56), np.float32)]  # the multi-pose layout

    with pytest.raises(PoseDetectionError, match="output"):
        OnnxPoseDetector(onnx_file, session=WrongOutput()).detect(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="layout"):
        OnnxPoseDetector(onnx_file, layout="rtmpose", session=MarkerSession())
    with pytest.raises(DetectorUnavailableError, match="does not exist"):
        OnnxPoseDetector(tmp_path / "none.onnx", session=MarkerSession())
    wrong = tmp_path / "model.task"
    wrong.write_bytes(b"")
    with pytest.raises(DetectorUnavailableError, match=r"\.onnx"):
        OnnxPoseDetector(wrong, session=MarkerSession())


def test_onnx_missing_package_names_the_install(
    monkeypatch: pytest.MonkeyPatch, onnx_file: Path
) -> None:
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(DetectorUnavailableError, match="pip install 'onnxruntime"):
        load_onnxruntime()
    with pytest.raises(DetectorUnavailableError, match="onnxruntime"):
        OnnxPoseDetector(onnx_file)


def test_onnx_builds_a_cpu_session(monkeypatch: pytest.MonkeyPatch, onnx_file: Path) -> None:
    made: dict[str, Any] = {}

    def session(path: str, providers: list[str]) -> MarkerSession:
        made.update(path=path, providers=providers)
        return MarkerSession()

    ort = ModuleType("onnxruntime")
    ort.InferenceSession = session  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "onnxruntime", ort)
    OnnxPoseDetector(onnx_file)
    assert made == {"path": str(onnx_file), "providers": ["CPUExecutionProvider"]}


# --- lifting -----------------------------------------------------------------------------------


def test_lift_recovers_the_arm_from_rendered_depth() -> None:
    depth = render(ARM)
    person = lift_keypoints(keypoints_for(ARM), depth, INTR, T_WORLD_CAMERA, stamp=3.5)
    assert person is not None and person.stamp == 3.5
    for got, name in ((person.shoulder, "right_shoulder"), (person.elbow, "right_elbow"),
                      (person.wrist, "right_wrist"), (person.left_shoulder, "left_shoulder"),
                      (person.head, "nose")):
        assert got is not None
        np.testing.assert_allclose(got, ARM[name], atol=1e-4, err_msg=name)


def test_lift_finds_the_wrist_over_a_hole_against_the_background() -> None:
    depth = render(ARM, radius_px=3)
    r, c = pixel(ARM, "right_wrist")
    depth[r - 1:r + 2, c - 1:c + 2] = 0.0  # no depth right under the wrist pixel
    rng = np.random.default_rng(0)
    depth += rng.normal(0.0, 0.002, depth.shape).astype(np.float32) * (depth > 0)
    window = depth[r - 5:r + 6, c - 5:c + 6]
    assert np.median(window[window > 0]) > 2.0  # a plain window median lands on the wall
    person = lift_keypoints(keypoints_for(ARM), depth, INTR, T_WORLD_CAMERA)
    assert person is not None
    np.testing.assert_allclose(person.wrist, ARM["right_wrist"], atol=0.004)
    np.testing.assert_allclose(person.elbow, ARM["right_elbow"], atol=0.004)


def test_lift_skips_a_nearer_occluder_that_breaks_the_forearm() -> None:
    depth = render(ARM, radius_px=3)
    r, c = pixel(ARM, "right_wrist")
    depth[r - 5:r - 1, c - 5:c + 6] = 0.35  # a gripper finger in front of the hand
    depth[r + 5, c + 5] = 0.2  # a single flying pixel: too few to count
    person = lift_keypoints(keypoints_for(ARM), depth, INTR, T_WORLD_CAMERA)
    assert person is not None
    np.testing.assert_allclose(person.wrist, ARM["right_wrist"], atol=1e-4)


def test_lift_with_limbs_drawn_stays_within_a_centimetre() -> None:
    depth = render(ARM)
    rows, cols = np.mgrid[0:INTR.height, 0:INTR.width]
    for a, b in (("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist")):
        for s in np.linspace(0.0, 1.0, 60):  # the limb as a chain of discs, behind the joints
            p = (1 - s) * ARM[a] + s * ARM[b]
            u, v, z = project(T_WORLD_CAMERA, p)
            disc = ((cols - u) ** 2 + (rows - v) ** 2 <= 9) & (depth > z)
            depth[disc] = z
    person = lift_keypoints(keypoints_for(ARM), depth, INTR, T_WORLD_CAMERA)
    assert person is not None
    # the forearm points at the camera, so the elbow's window also sees nearer forearm pixels
    # that pull its median depth forward by several mm
    for got, name in ((person.shoulder, "right_shoulder"), (person.elbow, "right_elbow"),
                      (person.wrist, "right_wrist")):
        assert np.linalg.norm(got - ARM[name]) < 0.012, name


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ("missing_wrist", "right_wrist not detected"),
        ("low_confidence", "right_elbow confidence"),
        ("outside", "right_wrist .* no valid depth"),
        ("no_depth", "right_shoulder .* no valid depth"),
        ("long_forearm", "right_wrist"),
    ],
)
def test_lift_rejections(change: str, reason: str) -> None:
    points = dict(ARM)
    depth = render(points)
    kp = keypoints_for(points)
    if change == "missing_wrist":
        kp = Keypoints2D(width=kp.width, height=kp.height, right_shoulder=kp.right_shoulder,
                         right_elbow=kp.right_elbow)
    elif change == "low_confidence":
        e = kp.right_elbow
        assert e is not None
        kp = Keypoints2D(kp.width, kp.height, kp.right_shoulder, Joint2D(e.u, e.v, 0.1),
                         kp.right_wrist)
    elif change == "outside":
        kp = Keypoints2D(kp.width, kp.height, kp.right_shoulder, kp.right_elbow,
                         Joint2D(700.0, 100.0, 0.9))
    elif change == "no_depth":
        r, c = pixel(points, "right_shoulder")
        depth[r - 6:r + 7, c - 6:c + 7] = np.nan
    elif change == "long_forearm":
        r, c = pixel(points, "right_wrist")
        depth[r - 6:r + 7, c - 6:c + 7] = 0.4  # the wrist 0.8 m in front of the elbow
    assert lift_keypoints(kp, depth, INTR, T_WORLD_CAMERA) is None
    with pytest.raises(PoseLiftError, match=reason):
        lift_keypoints_or_raise(kp, depth, INTR, T_WORLD_CAMERA)


def test_lift_drops_implausible_optional_joints() -> None:
    points = dict(ARM)
    points["nose"] = ARM["right_shoulder"] + np.array([0.0, -0.05, 0.9])  # 0.9 m: not a head
    person = lift_keypoints(keypoints_for(points), render(points), INTR, T_WORLD_CAMERA)
    assert person is not None and person.head is None and person.left_shoulder is not None


def test_lift_checks_its_inputs() -> None:
    depth = render(ARM)
    kp = keypoints_for(ARM)
    with pytest.raises(ValueError, match="sizes differ"):
        lift_keypoints(kp, depth[:-1], INTR, T_WORLD_CAMERA)
    with pytest.raises(ValueError, match="T_world_camera"):
        lift_keypoints(kp, depth, INTR, np.eye(3))
    with pytest.raises(ValueError, match="window_px"):
        lift_keypoints(kp, depth, INTR, T_WORLD_CAMERA, window_px=-1)
    with pytest.raises(ValueError, match="segment_min_m"):
        LiftOptions(segment_min_m=0.5, segment_max_m=0.4)


_unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    quat=st.tuples(_unit, _unit, _unit, _unit).filter(lambda q: np.linalg.norm(q) > 0.1),
    origin=st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(0, 2)),
    shoulder=st.tuples(st.floats(-0.4, 0.4), st.floats(-0.3, 0.3), st.floats(0.8, 2.4)),
    upper=st.tuples(_unit, _unit, _unit).filter(lambda d: np.linalg.norm(d) > 0.2),
    fore=st.tuples(_unit, _unit, _unit).filter(lambda d: np.linalg.norm(d) > 0.2),
    lengths=st.tuples(st.floats(0.2, 0.4), st.floats(0.2, 0.4)),
)
def test_lift_inverts_projection_for_random_cameras_and_arms(
    quat: tuple[float, ...], origin: tuple[float, ...], shoulder: tuple[float, ...],
    upper: tuple[float, ...], fore: tuple[float, ...], lengths: tuple[float, float],
) -> None:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat).as_matrix()
    T[:3, 3] = origin
    s_c = np.array(shoulder)
    e_c = s_c + lengths[0] * np.array(upper) / np.linalg.norm(upper)
    w_c = e_c + lengths[1] * np.array(fore) / np.linalg.norm(fore)
    arm_c = {"right_shoulder": s_c, "right_elbow": e_c, "right_wrist": w_c}
    pix = {}
    for name, p in arm_c.items():
        assume(p[2] > 0.4)
        u, v = INTR.fx * p[0] / p[2] + INTR.cx, INTR.fy * p[1] / p[2] + INTR.cy
        assume(10 <= u <= INTR.width - 11 and 10 <= v <= INTR.height - 11)
        pix[name] = np.array([u, v])
    names = list(pix)
    for i in range(3):
        for j in range(i + 1, 3):  # joints apart in the image, so windows see one joint
            assume(np.linalg.norm(pix[names[i]] - pix[names[j]]) > 12)
    arm_w = {n: T[:3, :3] @ p + T[:3, 3] for n, p in arm_c.items()}
    # the wall well behind the arm (a joint within cluster_gap_m of it would merge with it)
    depth = render(arm_w, T, radius_px=3, background=5.0)
    person = lift_keypoints(keypoints_for(arm_w, T), depth, INTR, T)
    assert person is not None
    for got, name in ((person.shoulder, "right_shoulder"), (person.elbow, "right_elbow"),
                      (person.wrist, "right_wrist")):
        np.testing.assert_allclose(got, arm_w[name], atol=1e-4)


# --- One-Euro filter and tracker ---------------------------------------------------------------


def _person(shoulder: np.ndarray, stamp: float = 0.0, **optional: np.ndarray) -> HumanKeypoints:
    return HumanKeypoints(shoulder=shoulder, elbow=shoulder + [0.0, 0.0, -0.28],
                          wrist=shoulder + [-0.26, 0.0, -0.3], stamp=stamp, **optional)


def test_one_euro_filter_passes_the_first_sample_and_needs_time_to_advance() -> None:
    f = OneEuroFilter(1.0, 0.0, 1.0)
    np.testing.assert_array_equal(f(np.array([1.0, 2.0, 3.0]), 0.0), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="not after"):
        f(np.zeros(3), 0.0)
    f.reset()
    assert f.value is None


def test_tracker_reduces_noise_on_a_still_arm() -> None:
    rng = np.random.default_rng(1)
    tracker = PersonTracker()
    base = np.array([1.3, 0.1, 1.4])
    raw, smooth = [], []
    for i in range(300):
        t = i / 30.0
        noisy = base + rng.normal(0.0, 0.005, 3)
        out = tracker.update(_person(noisy, t), t)
        assert out is not None
        if i >= 30:
            raw.append(noisy)
            smooth.append(out.shoulder)
    ratio = np.var(np.array(smooth), axis=0) / np.var(np.array(raw), axis=0)
    assert np.all(ratio < 0.25), ratio
    assert np.linalg.norm(np.mean(smooth, axis=0) - base) < 0.003


def test_tracker_lag_is_bounded_on_a_moving_arm() -> None:
    tracker = PersonTracker()
    start, velocity = np.array([1.3, 0.1, 1.4]), np.array([-0.5, 0.0, 0.0])  # 0.5 m/s
    worst = 0.0
    for i in range(60):
        t = i / 30.0
        truth = start + velocity * t
        out = tracker.update(_person(truth, t), t)
        assert out is not None
        if t >= 0.5:
            worst = max(worst, float(np.linalg.norm(out.shoulder - truth)))
    assert worst < 0.04, worst


def test_tracker_holds_through_a_dropout_then_loses_and_restarts() -> None:
    tracker = PersonTracker(PersonTrackerOptions(lost_timeout=0.5))
    a = np.array([1.3, 0.1, 1.4])
    for i in range(10):
        tracker.update(_person(a, i * 0.1), i * 0.1)
    last = tracker.estimate
    assert last is not None and last.stamp == pytest.approx(0.9)
    for t in (1.0, 1.2, 1.4):  # up to 0.5 s since the last detection: held
        held = tracker.update(None, t)
        assert held is last
    assert tracker.update(None, 1.41) is None  # 0.51 s: lost
    b = np.array([1.0, -0.4, 1.3])
    fresh = tracker.update(_person(b, 1.5), 1.5)
    assert fresh is not None
    np.testing.assert_allclose(fresh.shoulder, b)  # restarted, not blended with the old arm


def test_tracker_loses_the_person_when_the_detection_resumes_late() -> None:
    tracker = PersonTracker()
    tracker.update(_person(np.array([1.3, 0.1, 1.4])), 0.0)
    b = np.array([1.3, 0.12, 1.4])
    out = tracker.update(_person(b, 2.0), 2.0)  # 2 s of silence, no None calls in between
    assert out is not None
    np.testing.assert_allclose(out.shoulder, b)


def test_tracker_rejects_a_jump_unless_it_persists() -> None:
    tracker = PersonTracker(PersonTrackerOptions(max_jump=0.25, jump_confirm_frames=3))
    a, b = np.array([1.3, 0.1, 1.4]), np.array([1.3, 0.7, 1.4])
    t = 0.0
    for _ in range(5):
        tracker.update(_person(a, t), t)
        t += 1 / 30
    est_a = tracker.estimate
    # one stray detection, then the person again: ignored
    assert tracker.update(_person(b, t), t) is est_a
    t += 1 / 30
    out = tracker.update(_person(a, t), t)
    assert out is not None and np.linalg.norm(out.shoulder - a) < 0.01
    # interrupted runs of the other detection do not add up
    for item in (b, None, b, b):
        t += 1 / 30
        out = tracker.update(None if item is None else _person(item, t), t)
        assert out is not None and np.linalg.norm(out.shoulder - a) < 0.01
    t += 1 / 30
    out = tracker.update(_person(b, t), t)  # the third in a row: a new person
    assert out is not None
    np.testing.assert_allclose(out.shoulder, b)


def test_tracker_stamps() -> None:
    tracker = PersonTracker()
    first = tracker.update(_person(np.array([1.3, 0.1, 1.4])), 1.0)
    again = tracker.update(_person(np.array([1.3, 0.2, 1.4])), 1.0)
    assert again is first  # the same frame twice changes nothing
    with pytest.raises(ValueError, match="earlier"):
        tracker.update(None, 0.5)
    with pytest.raises(ValueError, match="stamp"):
        tracker.update(None, float("nan"))


def test_tracker_optional_joints_are_held_within_the_timeout() -> None:
    tracker = PersonTracker()
    a = np.array([1.3, 0.1, 1.4])
    left = a + [0.0, -0.35, 0.0]
    out = tracker.update(_person(a, left_shoulder=left), 0.0)
    assert out is not None and out.left_shoulder is not None
    out = tracker.update(_person(a), 0.2)
    assert out is not None and out.left_shoulder is not None  # held
    out = tracker.update(_person(a), 0.8)
    assert out is not None and out.left_shoulder is None and out.head is None


@pytest.mark.parametrize(("field", "value"), [("min_cutoff", 0.0), ("beta", -1.0),
                                              ("lost_timeout", 0.0), ("max_jump", -0.1),
                                              ("jump_confirm_frames", 0)])
def test_tracker_options_are_validated(field: str, value: Any) -> None:
    with pytest.raises(ValueError, match=field):
        PersonTrackerOptions(**{field: value})


# --- people() ----------------------------------------------------------------------------------


class ScriptedDetector:
    def __init__(self, *frames: list[Keypoints2D]):
        self.frames = list(frames)

    def detect(self, rgb: np.ndarray) -> list[Keypoints2D]:
        return self.frames.pop(0) if len(self.frames) > 1 else self.frames[0]


def _shifted(points: dict[str, np.ndarray], offset: list[float]) -> dict[str, np.ndarray]:
    return {k: v + np.array(offset) for k, v in points.items()}


def test_people_puts_the_nearest_person_first() -> None:
    near, far = _shifted(ARM, [-0.2, 0.0, 0.0]), _shifted(ARM, [0.6, -0.5, 0.0])
    depth = render({**{f"f{k}": v for k, v in far.items()}, **near})
    estimator = PersonPoseEstimator(ScriptedDetector([keypoints_for(far), keypoints_for(near)]))
    people = estimator.people(frame_for(depth, stamp=2.0))
    assert len(people) == 2
    np.testing.assert_allclose(people[0].shoulder, near["right_shoulder"], atol=1e-4)
    np.testing.assert_allclose(people[1].shoulder, far["right_shoulder"], atol=1e-4)
    assert people[0].stamp == 2.0


def test_people_with_a_tracker_stays_with_the_receiving_person() -> None:
    near, other = ARM, _shifted(ARM, [0.2, -0.35, 0.0])
    closer = _shifted(other, [-0.4, 0.0, 0.0])  # the other person steps nearer later
    depth1 = render({**{f"o{k}": v for k, v in other.items()}, **near})
    depth2 = render({**{f"o{k}": v for k, v in closer.items()}, **near})
    detector = ScriptedDetector([keypoints_for(near), keypoints_for(other)],
                                [keypoints_for(closer), keypoints_for(near)])
    estimator = PersonPoseEstimator(detector, tracker=PersonTracker())
    first = estimator.people(frame_for(depth1, 0.0))
    np.testing.assert_allclose(first[0].shoulder, near["right_shoulder"], atol=1e-4)
    second = estimator.people(frame_for(depth2, 1 / 30))
    assert len(second) == 2
    np.testing.assert_allclose(second[0].shoulder, near["right_shoulder"], atol=1e-4)
    np.testing.assert_allclose(second[1].shoulder, closer["right_shoulder"], atol=1e-4)


def test_people_reports_why_nobody_was_lifted() -> None:
    depth = np.zeros((INTR.height, INTR.width), np.float32)
    estimator = PersonPoseEstimator(ScriptedDetector([keypoints_for(ARM)]),
                                    tracker=PersonTracker())
    assert estimator.people(frame_for(depth)) == []
    assert len(estimator.last_rejections) == 1
    assert "no valid depth" in estimator.last_rejections[0]
    estimator = PersonPoseEstimator(ScriptedDetector([]))
    assert estimator.people(frame_for(depth)) == [] and estimator.last_rejections == []


def test_people_holds_the_tracked_person_through_a_missed_frame() -> None:
    depth = render(ARM)
    estimator = PersonPoseEstimator(ScriptedDetector([keypoints_for(ARM)], [], []),
                                    tracker=PersonTracker())
    assert len(estimator.people(frame_for(depth, 0.0))) == 1
    held = estimator.people(frame_for(depth, 0.1))
    assert len(held) == 1 and held[0].stamp == 0.0
    assert estimator.people(frame_for(depth, 0.7)) == []
