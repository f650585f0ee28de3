"""How the thesis writes numbers, lengths and positions inside its prompts.

The appendix prompts (Appendix 8.1-8.4) print positions as ``[x: 0.3m, y: 0.0m, z: 0.4m]``,
distances as ``0.07m`` and durations as ``2.0s``. Every prompt in this package formats its
typed arguments through the helpers below, so that all prompts agree on one format.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from gptally.errors import InvalidInputError

__all__ = ["format_distance", "format_duration", "format_number", "format_point"]


def format_number(value: float, digits: int = 2) -> str:
    """Format a number as the thesis does: at most ``digits`` decimals, at least one.

    ``0.3 -> "0.3"``, ``0.0 -> "0.0"``, ``-0.45 -> "-0.45"``, ``0.0707 -> "0.07"`` (the
    thesis prints centimetre precision, e.g. Prompt 3's ``dist = (0.07m)``).
    Negative zero is printed as ``0.0``.

    Raises:
        InvalidInputError: ``value`` is not a finite real number.
    """
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise InvalidInputError("value", value, "expected a real number") from error
    if not math.isfinite(number):
        raise InvalidInputError("value", value, "must be finite")
    text = f"{number:.{digits}f}".rstrip("0")
    if text.endswith("."):
        text += "0"
    if text in ("-0.0", "-0"):
        text = "0.0"
    return text


def format_distance(value: float) -> str:
    """A length in metres, e.g. ``"0.07m"``."""
    return f"{format_number(value)}m"


def format_duration(value: float) -> str:
    """A duration in seconds with one decimal, e.g. ``"2.0s"``."""
    return f"{format_number(round(float(value), 1), digits=1)}s"


def format_point(point: Sequence[float]) -> str:
    """A position in the robot base frame [m], e.g. ``"[x: 0.3m, y: 0.0m, z: 0.4m]"``.

    Args:
        point: three coordinates (x, y, z) [m].

    Raises:
        InvalidInputError: not three finite numbers.
    """
    if isinstance(point, (str, bytes)) or len(point) != 3:
        raise InvalidInputError("point", point, "expected three coordinates (x, y, z)")
    x, y, z = (format_distance(v) for v in point)
    return f"[x: {x}, y: {y}, z: {z}]"
