"""The simulated detector: the requested object's pixels from the camera's instance
segmentation (pybullet renders one), standing in for a learned detector."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from perception.exceptions import ObjectNotFoundError
from perception.types import RGBDFrame


def detect_by_segmentation(frame: RGBDFrame, name: str) -> NDArray[np.bool_]:
    """Pixels of the instance whose class is ``name``, (H, W) bool.

    Raises
    ------
    ObjectNotFoundError
        The frame has no segmentation, or no instance of that class.
    """
    if frame.segmentation is None or frame.instance_names is None:
        raise ObjectNotFoundError("this camera gives no instance segmentation to detect with")
    ids = [i for i, n in frame.instance_names.items() if n == name]
    if not ids:
        raise ObjectNotFoundError(f"the detector sees no {name!r}")
    return np.isin(frame.segmentation, ids)
