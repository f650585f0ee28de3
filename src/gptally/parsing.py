"""Strict parsers for the answers the thesis prompts ask for.

The prompts ask for ``[x]`` (one choice: a route, a decision, a box index, or GPT_f) and
``[x: X, y: Y, z: Z]`` (a point in metres). Real models decorate their answers: LaTeX
(``$[2]$``, ``\\[ [1.5] \\]``, ``\\boxed{2}``, ``\\text{m}``), Markdown bold, units, an
explanation after the answer, ``x=`` instead of ``x:``. These are accepted. Everything
that does not name *one* answer is rejected with :class:`gptally.errors.ParseError`,
which callers treat as *no answer*:

* no answer in the expected format,
* several different answers (repeating the same answer is fine),
* a choice that is not allowed, a value out of range, NaN or infinity,
* absurd magnitudes (a coordinate beyond ``max_abs_m``, 10 m by default).

The parsers never raise anything but :class:`ParseError` for any ``str`` input (a
non-string is an :class:`~gptally.errors.InvalidInputError`), which is checked by
hypothesis fuzzing in ``tests/test_parsing.py``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection
from dataclasses import dataclass
from typing import overload

from gptally.errors import InvalidInputError, ParseError

__all__ = ["MAX_ANSWER_CHARS", "Interval", "ParsedPoint", "parse_choice", "parse_point"]

#: Longer answers are rejected outright (the prompts ask for a few characters).
MAX_ANSWER_CHARS = 20_000


@dataclass(frozen=True)
class Interval:
    """A closed range of allowed real values for :func:`parse_choice`.

    Attributes:
        low: smallest allowed value.
        high: largest allowed value.
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise InvalidInputError("Interval", (self.low, self.high), "need finite low <= high")

    def __contains__(self, value: object) -> bool:
        return isinstance(value, (int, float)) and self.low <= value <= self.high


@dataclass(frozen=True)
class ParsedPoint:
    """A point parsed from a model's answer, in metres.

    Attributes:
        x: x coordinate [m]. y: y coordinate [m]. z: z coordinate [m].
    """

    x: float
    y: float
    z: float

    def as_tuple(self) -> tuple[float, float, float]:
        """``(x, y, z)`` [m]."""
        return (self.x, self.y, self.z)


# --------------------------------------------------------------------------- normalisation
_NUM = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_LATEX_WRAPPERS = re.compile(
    r"\\(?:text|mathrm|mathbf|textbf|mathit|textit|operatorname)\s*\{([^{}]*)\}"
)
_BOXED = re.compile(r"\\(?:boxed|fbox)\s*\{([^{}]*)\}")
_LATEX_SPACES = re.compile(r"\\(?:,|;|:|!|quad|qquad|\s)")
_LATEX_DROP = re.compile(r"\\(?:left|right|big|Big|bigl|bigr|displaystyle)\b")
_UNICODE = str.maketrans(
    {
        "\u2212": "-",  # minus sign
        "\u2013": "-",  # en dash
        "\u00a0": " ",
        "\uff3b": "[",
        "\uff3d": "]",
        "\u201c": '"',
        "\u201d": '"',
    }
)


def _normalise(text: str) -> str:
    """Remove the decorations models add around an answer (LaTeX, Markdown)."""
    text = text.translate(_UNICODE)
    for _ in range(3):  # nested \text{\textbf{...}}
        text = _LATEX_WRAPPERS.sub(r"\1", text)
    text = _BOXED.sub(r"[\1]", text)
    text = text.replace("\\[", "[").replace("\\]", "]")
    text = text.replace("\\(", " ").replace("\\)", " ")
    text = _LATEX_DROP.sub("", text)
    text = _LATEX_SPACES.sub(" ", text)
    text = text.replace("\\times", "x")
    for mark in ("$", "**", "__", "`", "*"):
        text = text.replace(mark, " ")
    return text


def _check_text(text: object) -> str:
    if not isinstance(text, str):
        raise InvalidInputError("text", text, "expected the model's answer as a string")
    if len(text) > MAX_ANSWER_CHARS:
        raise ParseError(text, f"answer longer than {MAX_ANSWER_CHARS} characters")
    return text


def _to_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise ValueError(token)
    return value


# --------------------------------------------------------------------------- [x]
_GROUP = re.compile(r"\[([^\[\]]{0,80})\]")
# an optional short label ("x:", "answer =", "Safety Index:") then one number
_CHOICE_BODY = re.compile(rf"^\s*(?:[A-Za-z_][A-Za-z _]{{0,30}}?\s*[:=]\s*)?({_NUM})\s*\.?\s*$")
_BARE = re.compile(rf"^\s*(?:answer\s*[:=]?\s*)?({_NUM})\s*[.!]?\s*$", re.IGNORECASE)
_NON_FINITE = re.compile(r"\b(?:nan|inf|infinity)\b", re.IGNORECASE)


@overload
def parse_choice(text: str, allowed: Interval) -> float: ...


@overload
def parse_choice(text: str, allowed: Collection[int]) -> int: ...


def parse_choice(text: str, allowed: Interval | Collection[int]) -> float | int:
    """Parse a ``[x]`` answer holding one choice.

    Args:
        text: the model's raw answer.
        allowed: the allowed integers (e.g. ``range(1, 6)`` for Prompt 1, ``{1, 2, 3}`` for
            Prompt 3), which returns an ``int``; or an :class:`Interval` of real values
            (e.g. ``Interval(0, 2)`` for GPT_f), which returns a ``float``.

    Returns:
        The one choice the answer names.

    Raises:
        ParseError: no answer, several different answers, a value not allowed, NaN or
            infinite values.
        InvalidInputError: ``text`` is not a string.
    """
    raw = _check_text(text)
    normal = _normalise(raw)
    groups = [g.group(1) for g in _GROUP.finditer(normal)]
    if any(_NON_FINITE.search(group) for group in groups):
        # "[nan]" alone is no number; beside another answer it is a second, different one
        raise ParseError(raw, "the answer is not a finite number")
    tokens = [m.group(1) for group in groups if (m := _CHOICE_BODY.match(group))]
    if not tokens:
        bare = _BARE.match(normal)
        if bare is None:
            raise ParseError(raw, "no [x] answer found")
        tokens = [bare.group(1)]
    try:
        values = {_to_float(token) for token in tokens}
    except (ValueError, OverflowError):
        raise ParseError(raw, "the answer is not a finite number") from None
    if len(values) != 1:
        shown = ", ".join(sorted(f"{v:g}" for v in values))
        raise ParseError(raw, f"several different answers ({shown})")
    value = values.pop()
    if isinstance(allowed, Interval):
        if value not in allowed:
            raise ParseError(raw, f"{value:g} outside [{allowed.low:g}, {allowed.high:g}]")
        return value
    if not value.is_integer():
        raise ParseError(raw, f"{value:g} is not a whole number")
    choice = int(value)
    if choice not in allowed:
        raise ParseError(raw, f"{choice} is not an allowed choice")
    return choice


# --------------------------------------------------------------------------- [x: X, y: Y, z: Z]
_UNIT = r"(?:\s*(?P<u{c}>mm|cm|m|meters?|metres?)\b)?"
_LABELLED = re.compile(
    r"\bx\s*[:=]\s*(?P<x>" + _NUM + ")" + _UNIT.format(c="x") + r"\s*[,;]?\s*"
    r"\by\s*[:=]\s*(?P<y>" + _NUM + ")" + _UNIT.format(c="y") + r"\s*[,;]?\s*"
    r"\bz\s*[:=]\s*(?P<z>" + _NUM + ")" + _UNIT.format(c="z"),
    re.IGNORECASE,
)
_UNLABELLED = re.compile(
    r"[\[(]\s*(?P<x>" + _NUM + ")" + _UNIT.format(c="x") + r"\s*,\s*"
    r"(?P<y>" + _NUM + ")" + _UNIT.format(c="y") + r"\s*,\s*"
    r"(?P<z>" + _NUM + ")" + _UNIT.format(c="z") + r"\s*[\])]",
    re.IGNORECASE,
)
_LABEL_NON_FINITE = re.compile(r"\b[xyz]\s*[:=]\s*[-+]?(?:nan|inf|infinity)\b", re.IGNORECASE)
_SCALE = {"mm": 1e-3, "cm": 1e-2}


def _coordinate(match: re.Match[str], axis: str) -> float:
    value = _to_float(match.group(axis))
    unit = (match.group(f"u{axis}") or "m").lower()
    return value * _SCALE.get(unit, 1.0)


def parse_point(text: str, *, max_abs_m: float = 10.0) -> ParsedPoint:
    """Parse a ``[x: X, y: Y, z: Z]`` answer (Prompts 4 and 5), in metres.

    Accepts ``x:`` or ``x=``, the units ``m``/``meters``/``cm``/``mm`` (converted), LaTeX
    and Markdown decorations, missing brackets, explanations around the answer, and an
    unlabelled ``[X, Y, Z]`` when no labelled point is present.

    Args:
        text: the model's raw answer.
        max_abs_m: largest accepted absolute coordinate [m]; beyond it the answer is
            absurd for a table-top arm and rejected.

    Returns:
        The one point the answer names.

    Raises:
        ParseError: no point, several different points, NaN/infinite or absurd values.
        InvalidInputError: ``text`` is not a string.
    """
    raw = _check_text(text)
    normal = _normalise(raw)
    if _LABEL_NON_FINITE.search(normal):
        raise ParseError(raw, "a coordinate is not a finite number")
    matches = list(_LABELLED.finditer(normal)) or list(_UNLABELLED.finditer(normal))
    if not matches:
        raise ParseError(raw, "no [x: X, y: Y, z: Z] answer found")
    try:
        points = {tuple(_coordinate(m, axis) for axis in "xyz") for m in matches}
    except (ValueError, OverflowError):
        raise ParseError(raw, "a coordinate is not a finite number") from None
    if len(points) != 1:
        raise ParseError(raw, f"several different points ({len(points)})")
    x, y, z = points.pop()
    if max(abs(x), abs(y), abs(z)) > max_abs_m:
        raise ParseError(raw, f"a coordinate exceeds {max_abs_m:g} m")
    return ParsedPoint(x, y, z)
