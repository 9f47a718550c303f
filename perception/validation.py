"""Input checks shared by the options objects and the solvers; each error names the field."""

from __future__ import annotations

import math
import numbers

import numpy as np

from perception.types import FloatArray


def _finite_real(value: object) -> bool:
    return (not isinstance(value, bool) and isinstance(value, numbers.Real)
            and math.isfinite(value))


def check_finite(name: str, value: object) -> float:
    """``value`` as a float; raise ValueError unless it is a finite real (not a bool)."""
    if not _finite_real(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def check_int(owner: str, name: str, value: object, minimum: int) -> None:
    """Raise ValueError unless ``value`` is an integer (not a bool) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{owner}.{name} must be an integer >= {minimum}, got {value!r}")


def check_float(owner: str, name: str, value: object, low: float, high: float = math.inf,
                low_open: bool = False) -> None:
    """Raise ValueError unless ``value`` is a finite real (not a bool) in [low, high]
    (``(low, high]`` with ``low_open``)."""
    v = check_finite(f"{owner}.{name}", value)
    if v < low or v > high or (low_open and v == low):
        bound = f"({low}, {high}]" if low_open else f"[{low}, {high}]"
        raise ValueError(f"{owner}.{name} must be in {bound}, got {value!r}")


def as_pose(value: object, name: str) -> FloatArray:
    """``value`` as a float (4, 4) rigid transform; raise ValueError naming ``name`` if it is
    not one (shape, NaN or inf, last row, rotation orthonormal with det +1)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a (4, 4) array of numbers: {exc}") from exc
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f"{name}'s last row must be [0, 0, 0, 1], got {arr[3].tolist()}")
    rot = arr[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0.0:
        raise ValueError(f"{name}'s upper-left 3x3 block is not a rotation "
                         "(orthonormal with det +1)")
    return arr


def as_points(value: object, name: str) -> FloatArray:
    """``value`` as a finite float (N, 3) array (N may be 0); ValueError naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, 3) array of numbers: {exc}") from exc
    if arr.size == 0 and arr.shape in ((0,), (0, 3)):
        return np.zeros((0, 3))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def as_vector(value: object, name: str, size: int) -> FloatArray:
    """``value`` as a finite float array of shape (size,); ValueError naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be {size} numbers: {exc}") from exc
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr
