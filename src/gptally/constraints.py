"""Constraint satisfaction (Section 3.7, Eq. 3.12-3.15): no model output reaches the arm unchecked.

Every language-derived target passes through this module before it becomes a
:data:`Command`, the only thing that leaves gptally towards the arm:

* :class:`Stay` -- hold the current position (wait); speed scale 0;
* :class:`GoToObject` -- go to a real remaining object;
* :class:`GoToPoint` -- go to an intermediate point that lies in W and respects phi_lim;
* :class:`GoToParking` -- go to the parking position (the default one, or one moved by
  language that itself lies in W and respects phi_lim).

The rules, each reported as a :class:`Fallback` record when it fires:

* Eq. 3.12 -- an object choice that is not a real remaining object: stay where the arm is.
* Eq. 3.13 -- an intermediate point outside the workspace W: the parking position.
* Eq. 3.14 -- a point in W but with phi_new <= phi_lim (Eq. 3.9): the parking position.
* Eq. 3.15 -- the speed scale is m(SI) (:func:`gptally.safety_index.speed_scale`); a
  larger requested scale is lowered to it, and an SI that is not finite means stop.
* No answer -- the model failed or its text could not be parsed: stay (object choice) or
  the parking position (withdrawal point).

The module is pure: it imports no LLM, robot or I/O code, and its checks never raise on
bad values (NaN, wrong length, strings); they fall back instead. The workspace W itself is
defined once, in :mod:`gptally.workspace`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from enum import Enum
from typing import Any, ClassVar, cast

import numpy as np

from gptally.errors import ParameterError
from gptally.workspace import (
    DEFAULT_PARKING,
    DEFAULT_PHI_LIM,
    UR5E_WORKSPACE,
    Point,
    Workspace,
    WorkspaceViolation,
    withdrawal_angle,
)

__all__ = [
    "Checked",
    "Command",
    "Constraints",
    "Fallback",
    "GoToObject",
    "GoToParking",
    "GoToPoint",
    "Rule",
    "Stay",
    "safe_point",
]


class Rule(str, Enum):
    """The rule that fired when a fallback was used."""

    NO_ANSWER = "no_answer"
    """The model failed or its answer could not be parsed (nothing to check)."""
    OBJECT_NOT_REMAINING = "eq_3_12_object"
    """Eq. 3.12: the chosen object is not a real remaining object -> stay."""
    OUTSIDE_WORKSPACE = "eq_3_13_workspace"
    """Eq. 3.13: the point is not in W -> parking position."""
    ANGLE_LIMIT = "eq_3_14_angle"
    """Eq. 3.14: phi_new <= phi_lim (or undefined) -> parking position."""
    SPEED_LIMIT = "eq_3_15_speed"
    """Eq. 3.15: the requested speed scale exceeded m(SI) and was lowered to it."""
    INVALID_STATE = "invalid_state"
    """The state itself (SI, positions) was not finite -> stop / stay."""


@dataclass(frozen=True)
class Fallback:
    """One fired rule, for logs and evaluation.

    Attributes:
        rule: which rule fired.
        rejected: the rejected value (model text, object index, point, speed scale).
        used: the value used instead (position, point or speed scale).
        detail: a short human-readable explanation.
    """

    rule: Rule
    rejected: object
    used: object
    detail: str = ""


@dataclass(frozen=True)
class Stay:
    """Hold the current position (h1, and the Eq. 3.12 fallback).

    Attributes:
        position: the end-effector position held, P_in = P_robot [m] (as reported).
        speed_scale: always 0.
    """

    position: Point | None = None
    speed_scale: float = 0.0

    kind: ClassVar[str] = "stay"


@dataclass(frozen=True)
class GoToObject:
    """Go to a real remaining object (Eq. 3.12, accepted).

    Attributes:
        index: 0-based index into the object list the caller gave (Prompt 6 shows it as
            ``box{index + 1}``).
        position: that object's position [m].
        speed_scale: m(SI) of Eq. 3.15, in [0, 1].
    """

    index: int
    position: Point
    speed_scale: float

    kind: ClassVar[str] = "go_to_object"

    @property
    def box_number(self) -> int:
        """The 1-based box number used in Prompt 6."""
        return self.index + 1


@dataclass(frozen=True)
class GoToPoint:
    """Go to an intermediate point in W that respects phi_lim (Eq. 3.13-3.14, accepted).

    Attributes:
        point: the target [m].
        speed_scale: m(SI) of Eq. 3.15, in [0, 1].
    """

    point: Point
    speed_scale: float

    kind: ClassVar[str] = "go_to_point"


@dataclass(frozen=True)
class GoToParking:
    """Go to (be attracted by) the parking position.

    Attributes:
        point: the parking position [m].
        speed_scale: m(SI) of Eq. 3.15, in [0, 1].
        moved: ``True`` when language moved the parking position (Eq. 3.7) and the moved
            point passed Eq. 3.13-3.14; ``False`` for the predefined P_parking.
    """

    point: Point
    speed_scale: float
    moved: bool = False

    kind: ClassVar[str] = "go_to_parking"


Command = Stay | GoToObject | GoToPoint | GoToParking
"""What leaves gptally towards the arm."""


@dataclass(frozen=True)
class Checked:
    """A command with the fallbacks that produced it.

    Attributes:
        command: the checked command.
        fallbacks: every rule that fired, in order (empty when the proposal was accepted).
        raw: the model's raw answer, when the proposal came from a model.
        prompt: the prompt template's ``name@version``, when a model was asked.
        latency_s: the model's latency [s], when a model answered.
    """

    command: Command
    fallbacks: tuple[Fallback, ...] = ()
    raw: str | None = None
    prompt: str | None = None
    latency_s: float | None = None

    @property
    def accepted(self) -> bool:
        """Whether the proposal passed the position rules (a speed limit may still apply)."""
        return not any(f.rule is not Rule.SPEED_LIMIT for f in self.fallbacks)

    @property
    def rules(self) -> tuple[Rule, ...]:
        """The rules that fired."""
        return tuple(f.rule for f in self.fallbacks)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready record for event logs and evaluations (non-finite numbers as text).

        ``{"command": {"kind": ..., ...}, "fallbacks": [{"rule", "rejected", "used",
        "detail"}], "accepted", "raw", "prompt", "latency_s"}``.
        """
        command = {"kind": self.command.kind, **_jsonable(asdict(self.command))}
        return {
            "command": command,
            "accepted": self.accepted,
            "fallbacks": [
                {
                    "rule": f.rule.value,
                    "rejected": _jsonable(f.rejected),
                    "used": _jsonable(f.used),
                    "detail": f.detail,
                }
                for f in self.fallbacks
            ],
            "raw": self.raw,
            "prompt": self.prompt,
            "latency_s": self.latency_s,
        }


def _jsonable(value: Any) -> Any:
    """``value`` with tuples as lists, enums as values, NaN/inf and unknown types as text."""
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, Enum):
        return _jsonable(value.value)
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    return repr(value)[:300]


_SPEED_SCALE: list[Callable[[float], float]] = []


def _default_speed_scale(si: float) -> float:
    """m(SI) of Eq. 3.15 from :mod:`gptally.safety_index` (imported once, on first use)."""
    if not _SPEED_SCALE:
        from gptally.safety_index import speed_scale

        _SPEED_SCALE.append(speed_scale)
    return float(_SPEED_SCALE[0](si))


def safe_point(value: object) -> Point | None:
    """``value`` as a finite ``(x, y, z)``, or ``None`` (never raises)."""
    if type(value) is tuple and len(value) == 3:  # fast path: already three floats
        x, y, z = value
        if type(x) is float and type(y) is float and type(z) is float:
            if math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
                return value
            return None
    if value is None or isinstance(value, (str, bytes)):
        return None
    try:
        x, y, z = cast("Sequence[float]", value)
        point = (float(x), float(y), float(z))
    except (TypeError, ValueError, OverflowError):
        return None
    if math.isfinite(point[0]) and math.isfinite(point[1]) and math.isfinite(point[2]):
        return point
    return None


@dataclass(frozen=True)
class Constraints:
    """The constraint-satisfaction module of Section 3.7.

    Attributes:
        workspace: the safe workspace W (Eq. 3.13); see :mod:`gptally.workspace`.
        parking: the predefined parking position P_parking [m]; must satisfy W's fixed rules
            (reach, height, base keep-out). The user keep-out moves with the person, so a
            user standing at the parking position is allowed (see :attr:`parking_is_clear`):
            the parking position stays the last resort and the Safety Index governs speed.
        phi_lim: the angle limit of Eq. 3.9 / 3.14 [rad], in [0, pi); default pi/2 (Prompt 5).
        object_tolerance: an object proposed by position matches a remaining object when
            it lies within this distance of it [m].
        speed_scale_fn: m of Eq. 3.15; default :func:`gptally.safety_index.speed_scale`.
            Its result is clamped to [0, 1], and a non-finite result means stop.
    """

    workspace: Workspace = UR5E_WORKSPACE
    parking: Point = DEFAULT_PARKING
    phi_lim: float = DEFAULT_PHI_LIM
    object_tolerance: float = 0.01
    speed_scale_fn: Callable[[float], float] = field(default=_default_speed_scale)

    def __post_init__(self) -> None:
        parking = safe_point(self.parking)
        if parking is None:
            raise ParameterError("parking", self.parking, "expected three finite numbers")
        object.__setattr__(self, "parking", parking)
        broken = tuple(
            v
            for v in self.workspace.violations(parking)
            if v is not WorkspaceViolation.USER_KEEPOUT
        )
        if broken:
            raise ParameterError(
                "parking", parking, f"the parking position is outside W ({_names(broken)})"
            )
        if not (isinstance(self.phi_lim, (int, float)) and 0.0 <= self.phi_lim < math.pi):
            raise ParameterError("phi_lim", self.phi_lim, "must be in [0, pi) rad")
        tol = self.object_tolerance
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0.0):
            raise ParameterError("object_tolerance", tol, "must be finite and >= 0")

    def with_user(self, user_position: Sequence[float]) -> Constraints:
        """A copy whose workspace's user keep-out is centred on ``user_position`` [m]."""
        return replace(self, workspace=self.workspace.with_user(user_position))

    @property
    def parking_is_clear(self) -> bool:
        """Whether the parking position is currently in W (outside the user keep-out too)."""
        return self.workspace.contains(self.parking)

    # -- Eq. 3.15 ---------------------------------------------------------------------

    def speed(self, si: float, requested: float | None = None) -> tuple[float, Fallback | None]:
        """Eq. 3.15: the speed scale V_in = m(SI), or min(requested, m(SI)), in [0, 1].

        Args:
            si: the current Safety Index, in [0, 1].
            requested: a speed scale asked for by someone else (e.g. a language result);
                ``None`` means "as fast as SI allows", which is not a fallback.

        Returns:
            The scale, and a :class:`Fallback` when a request was lowered to m(SI)
            (``Rule.SPEED_LIMIT``) or the state was invalid (``Rule.INVALID_STATE``, scale
            0), else ``None``. Never raises on values.
        """
        allowed = self.allowed_speed(si)
        if allowed is None:
            return 0.0, Fallback(Rule.INVALID_STATE, si, 0.0, "SI is not a finite number: stop")
        if requested is None:
            return allowed, None
        try:
            want = float(requested)
        except (TypeError, ValueError):
            want = math.nan
        if not math.isfinite(want):
            return 0.0, Fallback(Rule.INVALID_STATE, requested, 0.0, "requested speed not finite")
        want = max(want, 0.0)
        if want > allowed:
            return allowed, Fallback(Rule.SPEED_LIMIT, want, allowed, "lowered to m(SI)")
        return want, None

    def allowed_speed(self, si: object) -> float | None:
        """m(SI) clamped to [0, 1]; ``None`` when SI or m(SI) is not a finite number."""
        if isinstance(si, (bool, str, bytes)):
            return None
        try:
            value = float(si)  # type: ignore[arg-type]
        except (TypeError, ValueError, OverflowError):
            return None
        if not math.isfinite(value):
            return None
        try:
            scale = float(self.speed_scale_fn(value))
        except (ArithmeticError, ValueError, TypeError):
            return None
        if not math.isfinite(scale):
            return None
        return min(max(scale, 0.0), 1.0)

    # -- Eq. 3.12 ---------------------------------------------------------------------

    def object_choice(
        self,
        choice: int | Sequence[float] | None,
        objects: Sequence[Sequence[float]],
        robot_position: Sequence[float] | None,
        si: float,
        *,
        raw: str | None = None,
        no_answer_reason: str = "",
    ) -> Checked:
        """Eq. 3.12: go to the chosen object if it is a real remaining one, else stay.

        Args:
            choice: a 0-based index into ``objects``, a proposed object position [m]
                (matched within ``object_tolerance``), or ``None`` for no answer.
            objects: the positions of the remaining objects P_Oi [m]; non-finite entries
                are not real objects.
            robot_position: the current end-effector position P_robot [m] (held on stay).
            si: the current Safety Index.
            raw: the model's raw text, kept in the record.
            no_answer_reason: why ``choice`` is ``None`` (parse error, model error).
        """
        here = safe_point(robot_position)
        if choice is None:
            fb = Fallback(Rule.NO_ANSWER, raw, here, no_answer_reason or "no object chosen")
            return Checked(Stay(here), (fb,), raw)
        index = self._match_object(choice, objects)
        if index is None:
            fb = Fallback(
                Rule.OBJECT_NOT_REMAINING, choice, here, "not one of the remaining objects: stay"
            )
            return Checked(Stay(here), (fb,), raw)
        target = safe_point(objects[index])
        assert target is not None  # _match_object only returns finite objects
        scale, speed_fb = self.speed(si)
        if speed_fb is not None and speed_fb.rule is Rule.INVALID_STATE:
            return Checked(Stay(here), (speed_fb,), raw)
        fallbacks = () if speed_fb is None else (speed_fb,)
        return Checked(GoToObject(index, target, scale), fallbacks, raw)

    def _match_object(
        self, choice: int | Sequence[float], objects: Sequence[Sequence[float]]
    ) -> int | None:
        if isinstance(choice, bool):
            return None
        if isinstance(choice, (int, np.integer)):
            index = int(choice)
            if 0 <= index < len(objects) and safe_point(objects[index]) is not None:
                return index
            return None
        proposed = safe_point(choice)
        if proposed is None:
            return None
        best, best_d = None, math.inf
        for i, obj in enumerate(objects):
            p = safe_point(obj)
            if p is None:
                continue
            d = math.dist(p, proposed)
            if d < best_d:
                best, best_d = i, d
        return best if best_d <= self.object_tolerance else None

    # -- Eq. 3.13 / 3.14 --------------------------------------------------------------

    def point_violation(
        self,
        point: Point,
        robot_position: Sequence[float] | None,
        obstacle_position: Sequence[float] | None,
    ) -> Fallback | None:
        """The first of Eq. 3.13 / 3.14 that ``point`` breaks (``None`` if it passes).

        ``used`` in the returned record is this module's parking position.
        """
        broken = self.workspace.violations(point)
        if broken:
            return Fallback(
                Rule.OUTSIDE_WORKSPACE, point, self.parking, f"outside W: {_names(broken)}"
            )
        robot = safe_point(robot_position)
        obstacle = safe_point(obstacle_position)
        if robot is None or obstacle is None:
            return Fallback(
                Rule.ANGLE_LIMIT, point, self.parking, "robot or obstacle position unknown"
            )
        phi = withdrawal_angle(point, robot, obstacle)
        if not phi > self.phi_lim:  # NaN (zero-length d_new or d_obs) fails too
            return Fallback(
                Rule.ANGLE_LIMIT,
                point,
                self.parking,
                f"phi_new={phi:.3f} rad not above phi_lim={self.phi_lim:.3f} rad",
            )
        return None

    def intermediate_point(
        self,
        point: Sequence[float] | None,
        robot_position: Sequence[float] | None,
        obstacle_position: Sequence[float] | None,
        si: float,
        *,
        raw: str | None = None,
        no_answer_reason: str = "",
    ) -> Checked:
        """Eq. 3.13-3.14: go to ``point`` if it is in W and phi_new > phi_lim, else park.

        Args:
            point: the proposed intermediate (withdrawal) point P_obj [m], or ``None`` for
                no answer.
            robot_position: the end-effector position P_robot [m].
            obstacle_position: the closest human point P_human [m] (d_obs of Eq. 3.9).
            si: the current Safety Index.
            raw: the model's raw text, kept in the record.
            no_answer_reason: why ``point`` is ``None``.
        """
        return self._point_or_parking(
            point, robot_position, obstacle_position, si, raw, no_answer_reason, moved=False
        )

    def parking_target(
        self,
        point: Sequence[float] | None,
        robot_position: Sequence[float] | None,
        obstacle_position: Sequence[float] | None,
        si: float,
        *,
        raw: str | None = None,
        no_answer_reason: str = "",
    ) -> Checked:
        """A parking position moved by language (Eq. 3.7-3.8), checked like a point.

        The moved parking position is an intermediate pose the arm is attracted to, so it
        must pass Eq. 3.13 and 3.14; otherwise the predefined P_parking is used.
        Accepted: ``GoToParking(point, moved=True)``; fallback: ``GoToParking(parking)``.
        """
        return self._point_or_parking(
            point, robot_position, obstacle_position, si, raw, no_answer_reason, moved=True
        )

    def _point_or_parking(
        self,
        point: Sequence[float] | None,
        robot_position: Sequence[float] | None,
        obstacle_position: Sequence[float] | None,
        si: float,
        raw: str | None,
        no_answer_reason: str,
        *,
        moved: bool,
    ) -> Checked:
        scale, speed_fb = self.speed(si)
        if speed_fb is not None and speed_fb.rule is Rule.INVALID_STATE:
            return Checked(Stay(safe_point(robot_position)), (speed_fb,), raw)
        speed_fbs = () if speed_fb is None else (speed_fb,)
        if point is None:
            fb = Fallback(Rule.NO_ANSWER, raw, self.parking, no_answer_reason or "no point")
            return Checked(GoToParking(self.parking, scale), (fb, *speed_fbs), raw)
        proposed = safe_point(point)
        if proposed is None:
            fb = Fallback(Rule.OUTSIDE_WORKSPACE, point, self.parking, "not three finite numbers")
            return Checked(GoToParking(self.parking, scale), (fb, *speed_fbs), raw)
        violation = self.point_violation(proposed, robot_position, obstacle_position)
        if violation is not None:
            return Checked(GoToParking(self.parking, scale), (violation, *speed_fbs), raw)
        command: Command = (
            GoToParking(proposed, scale, moved=True) if moved else GoToPoint(proposed, scale)
        )
        return Checked(command, speed_fbs, raw)

    def is_admissible(
        self,
        command: Command,
        objects: Sequence[Sequence[float]],
        robot_position: Sequence[float] | None,
        obstacle_position: Sequence[float] | None,
        si: float,
    ) -> bool:
        """The guarantee as a predicate (used by the tests and usable as a last assertion).

        True iff ``command`` is a stay, a real remaining object, a point in W with
        phi_new > phi_lim, or the parking position (predefined, or moved and in W with
        phi_new > phi_lim) -- and its speed scale does not exceed m(SI).
        """
        allowed = self.allowed_speed(si)
        if isinstance(command, Stay):
            return command.speed_scale == 0.0
        if allowed is None or not (0.0 <= command.speed_scale <= allowed):
            return False
        if isinstance(command, GoToObject):
            if not (0 <= command.index < len(objects)):
                return False
            return safe_point(objects[command.index]) == command.position
        if isinstance(command, GoToParking) and command.point == self.parking:
            return True
        point = command.point
        return self.point_violation(point, robot_position, obstacle_position) is None


def _names(violations: Sequence[Enum]) -> str:
    return ", ".join(str(v.value) for v in violations)
