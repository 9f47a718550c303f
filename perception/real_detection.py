"""The requested object's mask from a real camera frame (no simulated instance segmentation).

Sources, in order of preference:

- box: the open-vocabulary detector's best box for the object's name. With no detector the
  depth-only tabletop segmentation must find exactly one object, and its box stands in (a lone
  object on the table is taken to be the requested one; with several there is no telling which).
- mask: SAM prompted with the box, kept inside the box, when a segmenter is given; otherwise the
  tabletop object that best fills the box.

The mask is finally restricted to pixels with valid depth, as the perceive step needs 3-D points.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from perception.exceptions import ObjectNotFoundError
from perception.open_vocab import Detection
from perception.pointcloud import mask_bbox
from perception.tabletop import TabletopOptions, mask_under_box, segment_tabletop
from perception.types import RGBDFrame


class Detector(Protocol):
    """What ``detect_object_real`` needs of a detector (``open_vocab.OpenVocabDetector``)."""

    def detect(self, rgb: NDArray[np.uint8], queries: list[str]) -> list[Detection]: ...


class Segmenter(Protocol):
    """What ``detect_object_real`` needs of a segmenter (``open_vocab.BoxPromptedSegmenter``)."""

    def segment(
        self, rgb: NDArray[np.uint8], bbox: tuple[int, int, int, int]
    ) -> NDArray[np.bool_]: ...


def _box_mask(shape: tuple[int, int], bbox: tuple[int, int, int, int]) -> NDArray[np.bool_]:
    c0, r0, c1, r1 = bbox
    box = np.zeros(shape, dtype=bool)
    box[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = True
    return box


def detect_object_real(
    frame: RGBDFrame,
    object_name: str,
    detector: Detector | None,
    segmenter: Segmenter | None,
    tabletop: TabletopOptions,
) -> NDArray[np.bool_]:
    """The (H, W) bool mask of ``object_name`` in a real RGB-D frame.

    Parameters
    ----------
    frame : rgb (H, W, 3) uint8, depth (H, W) m and intrinsics; no segmentation needed.
    object_name : the requested object, e.g. ``"mug"`` (the detector's query).
    detector : gives the object's box; None to rely on there being one object on the table.
    segmenter : turns the box into a mask; None to use the depth-only tabletop segmentation.
    tabletop : settings of the tabletop segmentation (used without a detector or a segmenter).

    Returns
    -------
    The object's pixels that have valid depth; never empty.

    Raises
    ------
    ObjectNotFoundError
        When the detector finds no box for the name; with no detector, when the table holds no
        object or more than one; when no tabletop object lies in the box; or when the mask has
        no pixel with valid depth.
    perception.tabletop.TabletopError
        When the tabletop segmentation is needed and finds no valid depth or no table.
    """
    h, w = frame.depth.shape
    if frame.rgb.shape[:2] != (h, w):
        raise ValueError(f"rgb {frame.rgb.shape[:2]} and depth {(h, w)} differ in size")
    masks: list[NDArray[np.bool_]] | None = None
    if detector is not None:
        detections = detector.detect(frame.rgb, [object_name])
        if not detections:
            raise ObjectNotFoundError(f"the open-vocabulary detector sees no {object_name!r}")
        bbox = max(detections, key=lambda d: d.score).bbox
    else:
        masks = segment_tabletop(frame, tabletop)
        if len(masks) != 1:
            raise ObjectNotFoundError(
                f"without a detector the table must hold exactly one object to take as the"
                f" {object_name!r}; the depth segmentation found {len(masks)}"
            )
        bbox = mask_bbox(masks[0])
    if segmenter is not None:
        seg = np.asarray(segmenter.segment(frame.rgb, bbox), dtype=bool)
        if seg.shape != (h, w):
            raise ValueError(f"the segmenter returned a {seg.shape} mask for a {(h, w)} frame")
        # SAM can bleed past a box prompt into the surface around the object
        mask = seg & _box_mask((h, w), bbox)
    elif masks is not None:
        mask = masks[0]
    else:
        mask = mask_under_box(segment_tabletop(frame, tabletop), bbox)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(frame.depth) & (frame.depth > 0)
    mask = mask & valid
    if not mask.any():
        raise ObjectNotFoundError(
            f"the mask of {object_name!r} in the box {bbox} has no pixel with valid depth"
        )
    return mask
