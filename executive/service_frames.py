"""The camera frame as the operator page shows it: the RGB image with the person's and the
robot's regions tinted in, encoded as JPEG."""

from __future__ import annotations

from typing import Any

import numpy as np

#: Region colours in the camera image (RGB), as in the Rerun recording.
HUMAN_COLOR = (255, 140, 0)
ROBOT_COLOR = (30, 144, 255)
MASK_ALPHA = 0.45
JPEG_QUALITY = 85


def _overlay(rgb: np.ndarray, regions: Any) -> np.ndarray:
    """The frame with the person's region and the robot's region tinted."""
    img = np.asarray(rgb, dtype=np.uint8)[..., :3].astype(np.float32)
    if regions is not None:
        for mask, colour in ((getattr(regions, "mask_human", None), HUMAN_COLOR),
                             (getattr(regions, "mask_robot", None), ROBOT_COLOR)):
            if mask is None:
                continue
            m = np.asarray(mask, dtype=bool)
            if m.shape != img.shape[:2]:
                continue
            img[m] = (1.0 - MASK_ALPHA) * img[m] + MASK_ALPHA * np.asarray(colour, np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def encode_frame(rgb: np.ndarray, regions: Any = None) -> bytes:
    """JPEG bytes of an RGB frame with the region masks blended in."""
    import cv2

    bgr = cv2.cvtColor(_overlay(rgb, regions), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [int(cv2.IMWRITE_JPEG_QUALITY), JPEG_QUALITY])
    if not ok:
        raise RuntimeError("could not encode the camera frame as JPEG")
    return bytes(buf.tobytes())


__all__ = ["HUMAN_COLOR", "JPEG_QUALITY", "MASK_ALPHA", "ROBOT_COLOR", "encode_frame"]
