"""The shared input checks: what passes, and that each error names the field."""

import math

import numpy as np
import pytest

from perception.validation import as_pose, check_finite, check_float, check_int


def test_scalar_checks() -> None:
    check_int("Opts", "n", 3, 1)
    check_float("Opts", "x", 0.5, 0.0, 1.0)
    assert check_finite("h", 2) == 2.0
    for bad in (True, 0, 2.5, "3"):
        with pytest.raises(ValueError, match=r"Opts\.n"):
            check_int("Opts", "n", bad, 1)
    for bad in (math.nan, math.inf, True, "1", 1.5, -0.1):
        with pytest.raises(ValueError, match=r"Opts\.x"):
            check_float("Opts", "x", bad, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"\(0.0, 1.0\]"):
        check_float("Opts", "x", 0.0, 0.0, 1.0, low_open=True)
    with pytest.raises(ValueError, match="support"):
        check_finite("support", math.nan)


def test_pose_check() -> None:
    assert np.array_equal(as_pose(np.eye(4).tolist(), "T"), np.eye(4))
    flip = np.diag([1.0, 1.0, -1.0, 1.0])
    for bad, message in ((np.eye(3), "shape"), (np.full((4, 4), np.nan), "NaN"),
                         (np.eye(4) * 2, "last row"), (flip, "not a rotation"),
                         ("pose", "array of numbers")):
        with pytest.raises(ValueError, match=message):
            as_pose(bad, "T_world_camera")
