"""Argument checks shared by the numeric modules (internal).

Each check raises :class:`gptally.errors.InvalidInputError` naming the argument and
its value. They are cheap enough for the control loop's scalar path.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gptally.errors import InvalidInputError

__all__ = ["finite_scalar", "finite_vectors"]


def finite_vectors(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Return ``value`` as a float array of shape ``(..., 3)``, all finite.

    Raises:
        InvalidInputError: wrong last dimension, or any NaN / infinite entry.
    """
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != 3:
        raise InvalidInputError(name, value, f"expected shape (..., 3), got {array.shape}")
    if not np.isfinite(array).all():
        raise InvalidInputError(name, value, "contains NaN or infinite values")
    return array


def finite_scalar(name: str, value: float) -> float:
    """Return ``value`` as a finite float.

    Raises:
        InvalidInputError: not a real number, NaN or infinite.
    """
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise InvalidInputError(name, value, "expected a real number") from error
    if not math.isfinite(number):
        raise InvalidInputError(name, value, "must be finite")
    return number
