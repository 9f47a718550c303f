"""The real-camera object mask: detector box -> SAM or the tabletop cluster, with fakes for the
learned models (their adapters are tested in test_open_vocab.py)."""

from dataclasses import replace

import numpy as np
import pytest

from perception.exceptions import ObjectNotFoundError
from perception.open_vocab import Detection
from perception.real_detection import detect_object_real
from perception.tabletop import NoValidDepthError, TabletopOptions
from perception.types import CameraIntrinsics, RGBDFrame

K = CameraIntrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)
MUG = (60, 80, 110, 140)  # (col0, row0, col1, row1) of each object's top, px
BOTTLE = (200, 90, 240, 150)
OPTIONS = TabletopOptions()


def _rect(bbox: tuple[int, int, int, int]) -> np.ndarray:
    m = np.zeros((K.height, K.width), bool)
    m[bbox[1]:bbox[3], bbox[0]:bbox[2]] = True
    return m


def _frame(objects: tuple[tuple[int, int, int, int], ...] = (MUG, BOTTLE)) -> RGBDFrame:
    """A camera 0.5 m above a table looking straight down; 8 cm tall boxes; some invalid pixels."""
    rng = np.random.default_rng(0)
    depth = np.full((K.height, K.width), 0.5) + rng.normal(0, 0.001, (K.height, K.width))
    for bbox in objects:
        depth[_rect(bbox)] = 0.42
    depth[rng.random(depth.shape) < 0.02] = 0.0
    depth[100:104, 70:75] = np.nan  # a hole in the mug's top
    return RGBDFrame(rgb=np.zeros((K.height, K.width, 3), np.uint8),
                     depth=depth.astype(np.float32), intrinsics=K, T_world_camera=np.eye(4),
                     stamp=0.0)


def _valid(frame: RGBDFrame) -> np.ndarray:
    return np.isfinite(frame.depth) & (frame.depth > 0)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


class FakeDetector:
    def __init__(self, detections: list[Detection]) -> None:
        self.detections = detections
        self.queries: list[list[str]] = []

    def detect(self, rgb: np.ndarray, queries: list[str]) -> list[Detection]:
        self.queries.append(list(queries))
        return self.detections


class FakeSegmenter:
    """Returns a fixed mask and records the box prompts."""

    def __init__(self, mask: np.ndarray) -> None:
        self.mask = mask
        self.boxes: list[tuple[int, int, int, int]] = []

    def segment(self, rgb: np.ndarray, bbox: tuple[int, int, int, int]) -> np.ndarray:
        self.boxes.append(tuple(bbox))
        return self.mask


def test_best_box_selects_the_tabletop_cluster() -> None:
    frame = _frame()
    loose = (MUG[0] - 4, MUG[1] - 4, MUG[2] + 4, MUG[3] + 4)
    # the detector's list is not assumed sorted: the highest score wins
    det = FakeDetector([Detection(BOTTLE, 0.3, "mug"), Detection(loose, 0.8, "mug")])
    mask = detect_object_real(frame, "mug", det, None, OPTIONS)
    assert det.queries == [["mug"]]
    assert mask.shape == frame.depth.shape and mask.dtype == np.bool_
    assert _iou(mask, _rect(MUG) & _valid(frame)) > 0.95
    assert not (mask & ~_valid(frame)).any()


def test_segmenter_mask_is_kept_inside_the_box_and_on_valid_depth() -> None:
    frame = _frame()
    seg = FakeSegmenter(np.ones((K.height, K.width), bool))  # spills over the whole image
    det = FakeDetector([Detection(MUG, 0.9, "mug")])
    mask = detect_object_real(frame, "mug", det, seg, OPTIONS)
    assert seg.boxes == [MUG]
    assert np.array_equal(mask, _rect(MUG) & _valid(frame))


def test_nothing_detected_is_object_not_found() -> None:
    with pytest.raises(ObjectNotFoundError, match="sees no 'mug'"):
        detect_object_real(_frame(), "mug", FakeDetector([]), None, OPTIONS)


def test_a_box_over_the_bare_table_is_object_not_found() -> None:
    det = FakeDetector([Detection((150, 10, 190, 40), 0.9, "mug")])
    with pytest.raises(ObjectNotFoundError, match="inside the box"):
        detect_object_real(_frame(), "mug", det, None, OPTIONS)


def test_without_a_detector_a_lone_object_is_taken() -> None:
    frame = _frame(objects=(BOTTLE,))
    mask = detect_object_real(frame, "bottle", None, None, OPTIONS)
    assert _iou(mask, _rect(BOTTLE) & _valid(frame)) > 0.95
    # with a segmenter, the lone cluster's box prompts it
    seg = FakeSegmenter(_rect(BOTTLE))
    detect_object_real(frame, "bottle", None, seg, OPTIONS)
    c0, r0, c1, r1 = seg.boxes[0]
    assert abs(c0 - BOTTLE[0]) <= 2 and abs(r1 - BOTTLE[3]) <= 2


def test_without_a_detector_several_objects_are_ambiguous() -> None:
    with pytest.raises(ObjectNotFoundError, match="exactly one object.*found 2"):
        detect_object_real(_frame(), "mug", None, None, OPTIONS)
    with pytest.raises(ObjectNotFoundError, match="found 0"):
        detect_object_real(_frame(objects=()), "mug", None, None, OPTIONS)


def test_a_mask_without_valid_depth_is_object_not_found() -> None:
    frame = _frame()
    holes = np.zeros((K.height, K.width), bool)
    holes[100:104, 70:75] = True  # only the NaN hole in the mug's top
    det = FakeDetector([Detection(MUG, 0.9, "mug")])
    with pytest.raises(ObjectNotFoundError, match="no pixel with valid depth"):
        detect_object_real(frame, "mug", det, FakeSegmenter(holes), OPTIONS)


def test_tabletop_failures_propagate_typed() -> None:
    frame = replace(_frame(), depth=np.zeros((K.height, K.width), np.float32))
    with pytest.raises(NoValidDepthError):
        detect_object_real(frame, "mug", None, None, OPTIONS)
    # the learned path does not need the table
    det = FakeDetector([Detection(MUG, 0.9, "mug")])
    seg = FakeSegmenter(_rect(MUG))
    with pytest.raises(ObjectNotFoundError, match="valid depth"):
        detect_object_real(frame, "mug", det, seg, OPTIONS)


def test_mismatched_segmenter_mask_is_rejected() -> None:
    det = FakeDetector([Detection(MUG, 0.9, "mug")])
    with pytest.raises(ValueError, match="segmenter returned"):
        detect_object_real(_frame(), "mug", det, FakeSegmenter(np.ones((10, 10), bool)), OPTIONS)
