"""Tracking the user's keypoints over time: gating, holding, staleness and velocities.

The thesis keeps the previous localisation when BlazePose places the user too far from
"predetermined coordinates set at the beginning of the experiments" (Sect. 3.3.3). The
:class:`HumanTracker` applies that plausibility gate per keypoint and adds the other checks
a control loop needs before it trusts a person's position:

* **Missing / NaN / infinite** keypoint -> the last good value is kept, marked.
* **Outside the expected region** (farther than ``region_radius`` from the configured
  centre, or from the keypoint's own expected position) -> last good value kept, marked.
* **Teleport**: a keypoint that moved farther than ``max_speed * dt + jump_margin`` since
  its last good value (``dt`` the time since that value) -> last good value kept, marked.
  Because the allowance grows with ``dt``, a keypoint that really moved is re-acquired as
  soon as the jump becomes physically possible.
* **Stale**: a keypoint whose last good value is older than ``max_age`` makes the whole
  state stale, both when a frame arrives and when the control loop asks later
  (:meth:`HumanTracker.state` with the current time).
* **Velocities** (the Safety Index's ``v_h``): finite difference between successive good
  values of a keypoint, smoothed with an exponential filter
  ``v <- alpha * v_raw + (1 - alpha) * v``. A held keypoint keeps its last velocity
  estimate (it is not assumed to have stopped). Velocities are None until every keypoint has
  two good values.

The result of every step is an immutable :class:`HumanState`. A state is *trustworthy*
only when an avatar exists and nothing is stale; otherwise the control loop must stop.
Threading: one producer calls :meth:`HumanTracker.update`; any number of readers may call
:meth:`HumanTracker.state` concurrently (the state is replaced by one reference assignment).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gptally._checks import finite_scalar
from gptally.errors import InvalidInputError, ParameterError
from gptally.perception.avatar import AvatarDimensions, HumanAvatar
from gptally.perception.keypoints import KEYPOINTS

__all__ = [
    "HumanState",
    "HumanStatus",
    "HumanTracker",
    "KeypointStatus",
    "TrackerConfig",
]

FloatArray = NDArray[np.float64]
_N: Final = len(KEYPOINTS)


class KeypointStatus(str, enum.Enum):
    """What happened to one keypoint in the latest frame."""

    OK = "ok"
    """Measured and accepted in this frame."""
    MISSING = "missing"
    """Absent from the frame (or None); the last good value is held."""
    NOT_FINITE = "not_finite"
    """NaN or infinite coordinates; the last good value is held."""
    OUT_OF_REGION = "out_of_region"
    """Failed the plausibility gate (too far from the expected region); value held."""
    JUMP = "jump"
    """Moved faster than physically plausible since its last good value; value held."""
    NEVER_SEEN = "never_seen"
    """No good value has been received yet; there is nothing to hold."""


class HumanStatus(str, enum.Enum):
    """Overall trust in the tracked human."""

    TRACKED = "tracked"
    """Every keypoint was measured and accepted in the latest frame, which is fresh."""
    DEGRADED = "degraded"
    """Some keypoints are held, none of them older than ``max_age``."""
    STALE = "stale"
    """Some keypoint's last good value is older than ``max_age``: do not trust."""
    NO_HUMAN = "no_human"
    """No complete avatar yet (a keypoint was never seen): do not trust."""


@dataclass(frozen=True)
class TrackerConfig:
    """Gating and filtering parameters of :class:`HumanTracker`.

    Attributes:
        region_centre: centre of the expected user region in the base frame [m]. Default
            ``(0.7, 0, 0.1)``: the user's usual place across the table from the robot.
        region_radius: a keypoint farther than this from its expected position fails the
            plausibility gate [m]. Default 1.0 m: the whole upper body of a seated or
            standing user at the table, including arms reaching towards the robot.
        expected_positions: optional per-keypoint expected positions [m] (the thesis's
            "predetermined coordinates"); keypoints not listed use ``region_centre``.
        max_speed: fastest plausible keypoint speed [m/s] for the teleport gate. Default
            3.0 m/s, above fast hand motions (ISO/TS 15066 uses 1.6-2.0 m/s for walking
            and hand approach speeds).
        jump_margin: allowance added to ``max_speed * dt`` for depth noise [m]. Default 0.05.
        max_age: a keypoint value older than this is stale [s]. Default 0.2 s, six frames
            of a 30 Hz camera.
        velocity_smoothing: weight ``alpha`` of the newest finite difference in the
            exponential filter, in (0, 1]; 1 disables the filter. Default 0.5.
        dimensions: avatar radii (see :class:`AvatarDimensions`).
    """

    region_centre: tuple[float, float, float] = (0.7, 0.0, 0.1)
    region_radius: float = 1.0
    expected_positions: Mapping[str, tuple[float, float, float]] | None = None
    max_speed: float = 3.0
    jump_margin: float = 0.05
    max_age: float = 0.2
    velocity_smoothing: float = 0.5
    dimensions: AvatarDimensions = field(default_factory=AvatarDimensions)

    def __post_init__(self) -> None:
        centre = np.asarray(self.region_centre, dtype=np.float64)
        if centre.shape != (3,) or not np.isfinite(centre).all():
            raise ParameterError("region_centre", self.region_centre, "expected finite (x, y, z)")
        for name in ("region_radius", "max_speed", "max_age"):
            value = getattr(self, name)
            if not _positive(value):
                raise ParameterError(name, value, "must be finite and > 0")
        if not (_positive(self.jump_margin) or self.jump_margin == 0):
            raise ParameterError("jump_margin", self.jump_margin, "must be finite and >= 0")
        if not (_positive(self.velocity_smoothing) and self.velocity_smoothing <= 1):
            raise ParameterError(
                "velocity_smoothing", self.velocity_smoothing, "must lie in (0, 1]"
            )
        if self.expected_positions is not None:
            unknown = set(self.expected_positions) - set(KEYPOINTS)
            if unknown:
                raise ParameterError("expected_positions", sorted(unknown), "unknown keypoints")
            for name, value in self.expected_positions.items():
                arr = np.asarray(value, dtype=np.float64)
                if arr.shape != (3,) or not np.isfinite(arr).all():
                    raise ParameterError(f"expected_positions[{name!r}]", value, "not finite xyz")

    def expected_array(self) -> FloatArray:
        """Expected position of every keypoint, ``(9, 3)`` in :data:`KEYPOINTS` order [m]."""
        out = np.tile(np.asarray(self.region_centre, dtype=np.float64), (_N, 1))
        if self.expected_positions is not None:
            for row, name in enumerate(KEYPOINTS):
                if name in self.expected_positions:
                    out[row] = self.expected_positions[name]
        return out


@dataclass(frozen=True)
class HumanState:
    """An immutable snapshot of the tracked human.

    Attributes:
        timestamp: time of the latest frame [s] (the tracker's clock).
        status: overall trust (see :class:`HumanStatus`), evaluated at ``evaluated_at``.
        avatar: the avatar from the latest accepted or held keypoints, or None.
        keypoint_status: per keypoint, what happened in the latest frame.
        last_good: per keypoint, time of its last accepted value [s] (NaN if never).
        evaluated_at: time at which ``status`` was evaluated [s].
        max_age: the staleness limit used [s].
    """

    timestamp: float
    status: HumanStatus
    avatar: HumanAvatar | None
    keypoint_status: Mapping[str, KeypointStatus]
    last_good: Mapping[str, float]
    evaluated_at: float
    max_age: float

    @property
    def trustworthy(self) -> bool:
        """True when the control loop may use the avatar (tracked or degraded)."""
        return self.avatar is not None and self.status in (
            HumanStatus.TRACKED,
            HumanStatus.DEGRADED,
        )

    @property
    def held(self) -> tuple[str, ...]:
        """Keypoints whose value is held from an earlier frame."""
        return tuple(
            name
            for name, status in self.keypoint_status.items()
            if status not in (KeypointStatus.OK, KeypointStatus.NEVER_SEEN)
        )

    def age(self, now: float | None = None) -> float:
        """Age of the oldest keypoint value at ``now`` (default: ``evaluated_at``) [s].

        Infinite when a keypoint was never seen.
        """
        t = self.evaluated_at if now is None else now
        values = list(self.last_good.values())
        if not values or any(math.isnan(v) for v in values):
            return math.inf
        return t - min(values)

    def at(self, now: float) -> HumanState:
        """This snapshot with its status re-evaluated at time ``now`` [s].

        A state that was trustworthy becomes STALE once its oldest keypoint value is older
        than ``max_age``; a non-finite ``now`` also yields STALE (never a trusted state).
        """
        if self.avatar is None:
            return self
        if not math.isfinite(now) or self.age(now) > self.max_age:
            return replace(self, status=HumanStatus.STALE, evaluated_at=now)
        return replace(self, evaluated_at=now)


class HumanTracker:
    """Keeps the user's avatar from successive keypoint frames (Sect. 3.3.3).

    Args:
        config: gating and filtering parameters (defaults documented in
            :class:`TrackerConfig`).

    Example:
        >>> tracker = HumanTracker()
        >>> state = tracker.update(frame, timestamp=0.033)  # doctest: +SKIP
        >>> if not tracker.state(now).trustworthy: stop()  # doctest: +SKIP
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._expected: list[list[float]] = self.config.expected_array().tolist()
        self._clear()

    def _clear(self) -> None:
        # per keypoint, in KEYPOINTS order, as plain floats (nine rows: numpy's per-call
        # overhead would dominate)
        nan = math.nan
        self._position: list[list[float]] = [[nan, nan, nan] for _ in range(_N)]
        self._velocity: list[list[float]] = [[0.0, 0.0, 0.0] for _ in range(_N)]
        self._velocity_known: list[bool] = [False] * _N
        self._last_good: list[float] = [nan] * _N
        self._last_time = -math.inf
        never = dict.fromkeys(KEYPOINTS, KeypointStatus.NEVER_SEEN)
        self._state = HumanState(
            timestamp=math.nan,
            status=HumanStatus.NO_HUMAN,
            avatar=None,
            keypoint_status=never,
            last_good=dict.fromkeys(KEYPOINTS, math.nan),
            evaluated_at=math.nan,
            max_age=self.config.max_age,
        )

    def state(self, now: float | None = None) -> HumanState:
        """The latest snapshot, with staleness evaluated at ``now`` [s] when given."""
        current = self._state
        return current if now is None else current.at(now)

    def reset(self) -> None:
        """Forget everything (e.g. when a different user sits down)."""
        self._clear()

    def update(self, frame: Mapping[str, ArrayLike | None], timestamp: float) -> HumanState:
        """Feed one keypoint frame and return the new snapshot.

        Args:
            frame: keypoint name -> base-frame point [m]; absent names or None values are
                missing keypoints, NaN / infinite coordinates are flagged, not raised.
            timestamp: acquisition time of the frame [s], strictly increasing.

        Raises:
            InvalidInputError: non-finite or non-increasing timestamp, unknown keypoint
                name, or a value that is not a 3-vector (a programming error, unlike bad
                measurements, which are flagged).
        """
        t = finite_scalar("timestamp", timestamp)
        if t <= self._last_time:
            raise InvalidInputError(
                "timestamp", t, f"must be later than the previous frame ({self._last_time})"
            )
        unknown = set(frame) - set(KEYPOINTS)
        if unknown:
            raise InvalidInputError("frame", sorted(unknown), f"unknown keypoints; use {KEYPOINTS}")
        cfg = self.config
        radius2 = cfg.region_radius**2
        max_speed, margin = cfg.max_speed, cfg.jump_margin
        alpha = cfg.velocity_smoothing
        beta = 1.0 - alpha
        positions, velocities = self._position, self._velocity
        known, last_good = self._velocity_known, self._last_good
        statuses: dict[str, KeypointStatus] = {}
        all_accepted = True
        # the frame is read in full first (a malformed value raises before any change)
        values = [_point(name, frame.get(name)) for name in KEYPOINTS]
        for row, name in enumerate(KEYPOINTS):
            value = values[row]
            seen = not math.isnan(last_good[row])
            if value is None:
                statuses[name] = KeypointStatus.MISSING if seen else KeypointStatus.NEVER_SEEN
                all_accepted = False
                continue
            x, y, z = value
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                statuses[name] = KeypointStatus.NOT_FINITE if seen else KeypointStatus.NEVER_SEEN
                all_accepted = False
                continue
            ex, ey, ez = self._expected[row]
            ox, oy, oz = x - ex, y - ey, z - ez
            if not ox * ox + oy * oy + oz * oz <= radius2:
                statuses[name] = KeypointStatus.OUT_OF_REGION if seen else KeypointStatus.NEVER_SEEN
                all_accepted = False
                continue
            if seen:
                px, py, pz = positions[row]
                sx, sy, sz = x - px, y - py, z - pz
                dt = t - last_good[row]
                allowed = max_speed * dt + margin
                if sx * sx + sy * sy + sz * sz > allowed * allowed:
                    statuses[name] = KeypointStatus.JUMP
                    all_accepted = False
                    continue
                # velocity: finite difference, exponentially smoothed once known
                rx, ry, rz = sx / dt, sy / dt, sz / dt
                if known[row]:
                    vx, vy, vz = velocities[row]
                    velocities[row] = [
                        alpha * rx + beta * vx,
                        alpha * ry + beta * vy,
                        alpha * rz + beta * vz,
                    ]
                else:
                    velocities[row] = [rx, ry, rz]
                    known[row] = True
            positions[row] = [x, y, z]
            last_good[row] = t
            statuses[name] = KeypointStatus.OK
        self._last_time = t

        avatar = None
        oldest = min(last_good)  # NaN-free only when every keypoint was seen
        if not any(math.isnan(v) for v in last_good):
            avatar = HumanAvatar._from_rows(
                positions, velocities if all(known) else None, dims=cfg.dimensions
            )
        if avatar is None:
            status = HumanStatus.NO_HUMAN
        elif t - oldest > cfg.max_age:
            status = HumanStatus.STALE
        elif all_accepted:
            status = HumanStatus.TRACKED
        else:
            status = HumanStatus.DEGRADED
        state = HumanState(
            timestamp=t,
            status=status,
            avatar=avatar,
            keypoint_status=statuses,
            last_good=dict(zip(KEYPOINTS, last_good, strict=True)),
            evaluated_at=t,
            max_age=cfg.max_age,
        )
        self._state = state
        return state


def _point(name: str, raw: ArrayLike | None) -> tuple[float, float, float] | None:
    """One keypoint of a frame as floats (None when absent); NaN/inf are kept (flagged).

    Raises:
        InvalidInputError: a value that is not a point ``(x, y, z)``.
    """
    if raw is None:
        return None
    items: object = raw
    if (
        type(items) is tuple
        and len(items) == 3
        and type(items[0]) is float
        and type(items[1]) is float
        and type(items[2]) is float
    ):
        return (items[0], items[1], items[2])  # a frame of float tuples (the common case)
    try:
        value = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InvalidInputError(name, raw, "expected a point (x, y, z)") from error
    if value.shape != (3,):
        raise InvalidInputError(name, raw, "expected a point (x, y, z)")
    x, y, z = value.tolist()
    return (x, y, z)


def _positive(value: object) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0
