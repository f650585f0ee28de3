"""The human avatar of Section 3.3.3: spheres and capsules built from nine keypoints.

The thesis represents the user with "two spheres for each hand and one sphere for the head",
smaller cylinders for forearms and upper arms and "a larger cylinder [for] the user's body",
whose centre is "the intersection of lines connecting the shoulders and hips" (Sect. 3.3.3,
Fig. 3.2). Here every part is a capsule (a sphere is a capsule of zero length), so that one
closed-form routine (:func:`gptally.geometry.capsule_distances`) measures the arm against
all of them.

Choices made where the thesis gives no numbers or leaves room (all radii in
:class:`AvatarDimensions`, every one documented there):

* **Body centre.** Read literally, the shoulder line (left to right shoulder) and the hip
  line are nearly parallel for an upright person, so "where they meet" is undefined. The
  lines that do cross are the torso's diagonals, left shoulder to right hip and right
  shoulder to left hip; their crossing is the centre of the torso quadrilateral, which is
  what the thesis's construction finds. Keypoints are noisy 3D points, so the diagonals are
  skew: the centre is the midpoint of their closest points. The closest points are taken
  on the diagonal *segments* (not infinite lines), which is identical whenever the
  diagonals cross inside the torso and stays inside the torso when the keypoints are
  degenerate (e.g. seen edge-on), where infinite lines could meet arbitrarily far away.
* **Body cylinder -> capsule.** The cylinder's axis runs from the hip midpoint towards the
  shoulder midpoint (it follows the torso when the user leans; +z if those coincide). Its
  half-height is the largest distance of the four torso keypoints from the centre along
  the axis, and its radius the largest distance of those keypoints from the axis plus a
  margin, never below a minimum torso radius. It is represented by the capsule with the same
  axis segment and radius, which contains the cylinder (the caps add ``radius`` at each
  end), so distances to the body are never over-estimated.
* **Hands.** A sphere centred a little beyond the wrist along the forearm direction (the
  palm), with a radius that also covers the wrist and the fingertips.
* **Head.** A sphere centred at the nose (keypoint 0), large enough to cover the face and
  most of the skull behind it.

Velocities: when keypoint velocities are given, each part stores the velocity of both ends
of its axis, and the velocity of a point on it is their linear interpolation
(:meth:`HumanAvatar.point_velocity`). Hands move with their wrist, the head with the nose,
the body with the mean of the four torso keypoints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gptally.errors import InvalidInputError, ParameterError
from gptally.geometry import Capsules, PreparedCapsules, closest_points_segments
from gptally.perception.keypoints import KEYPOINTS, KeypointFrame

__all__ = ["PARTS", "AvatarDimensions", "HumanAvatar", "torso_centre"]

FloatArray = NDArray[np.float64]

#: Body parts of the avatar, in the order of :meth:`HumanAvatar.capsules`.
PARTS: Final[tuple[str, ...]] = (
    "head",
    "left_hand",
    "right_hand",
    "left_forearm",
    "right_forearm",
    "left_upper_arm",
    "right_upper_arm",
    "body",
)

# Keypoints at the two ends of each limb part's axis (the body is built separately).
_ENDS: Final[dict[str, tuple[str, str]]] = {
    "head": ("nose", "nose"),
    "left_hand": ("left_wrist", "left_wrist"),
    "right_hand": ("right_wrist", "right_wrist"),
    "left_forearm": ("left_elbow", "left_wrist"),
    "right_forearm": ("right_elbow", "right_wrist"),
    "left_upper_arm": ("left_shoulder", "left_elbow"),
    "right_upper_arm": ("right_shoulder", "right_elbow"),
}
_TORSO: Final = ("left_shoulder", "right_shoulder", "left_hip", "right_hip")
_ROW: Final = {name: row for row, name in enumerate(KEYPOINTS)}
# rows of the (9, 3) keypoint array at each part's axis ends (the body's are overwritten)
_A_ROWS: Final = np.array([_ROW[_ENDS[p][0]] for p in PARTS[:-1]] + [0])
_B_ROWS: Final = np.array([_ROW[_ENDS[p][1]] for p in PARTS[:-1]] + [0])
_WRISTS: Final = np.array([_ROW["left_wrist"], _ROW["right_wrist"]])
_ELBOWS: Final = np.array([_ROW["left_elbow"], _ROW["right_elbow"]])
_TORSO_ROWS: Final = np.array([_ROW[name] for name in _TORSO])
# the same as plain ints (the float construction of from_array)
_A_LIST: Final = tuple(int(i) for i in _A_ROWS)
_B_LIST: Final = tuple(int(i) for i in _B_ROWS)
_HANDS: Final = (
    (1, _ROW["left_wrist"], _ROW["left_elbow"]),
    (2, _ROW["right_wrist"], _ROW["right_elbow"]),
)
_TORSO_LIST: Final = tuple(_ROW[name] for name in _TORSO)


@dataclass(frozen=True)
class AvatarDimensions:
    """Radii and offsets of the avatar's parts [m].

    The thesis gives no sizes. The defaults are rounded-up adult proportions, chosen to be
    conservative: a part that is too large only makes the arm slow down a little earlier.

    Attributes:
        head_radius: sphere at the nose [m]. 0.15: the nose lies about 0.2 m in front of
            the back of the head and 0.12-0.13 m below its top, so 0.15 covers the face,
            the top and the front two thirds of the skull. The back of the head faces away
            from the robot (the user faces it); enlarge this if your user may turn away.
        hand_radius: sphere around the palm [m]. 0.10: with ``hand_offset`` 0.07 it reaches
            0.17 m beyond the wrist (the length of an adult hand is about 0.18-0.19 m, with
            the fingers curled less) and back over the wrist itself.
        hand_offset: distance from the wrist to the hand sphere's centre, along the forearm
            direction (elbow -> wrist) [m]. 0.07 puts it near the palm's centre.
        forearm_radius: capsule elbow -> wrist [m]. 0.05 (forearm about 0.08-0.10 m thick
            near the elbow, plus clothing).
        upper_arm_radius: capsule shoulder -> elbow [m]. 0.06 (upper arm about 0.10-0.12 m
            thick, plus clothing).
        body_margin: added to the largest distance of the torso keypoints from the body
            axis [m]. 0.05: the shoulder and hip keypoints are joint centres, the body's
            surface lies a few centimetres outside them.
        body_min_radius: smallest body radius [m]. 0.15: half the depth of an adult chest
            (about 0.25-0.3 m), so the body keeps its thickness when seen edge-on.
    """

    head_radius: float = 0.15
    hand_radius: float = 0.10
    hand_offset: float = 0.07
    forearm_radius: float = 0.05
    upper_arm_radius: float = 0.06
    body_margin: float = 0.05
    body_min_radius: float = 0.15

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ParameterError(item.name, value, "must be a finite length >= 0 [m]")


def torso_centre(
    left_shoulder: ArrayLike, right_shoulder: ArrayLike, left_hip: ArrayLike, right_hip: ArrayLike
) -> FloatArray:
    """Centre of the torso: where the diagonals shoulder -> opposite hip (nearly) cross.

    Midpoint of the closest points of the segments left shoulder -> right hip and right
    shoulder -> left hip (see the module docstring for why the diagonals).

    Returns:
        The centre, shape ``(3,)`` [m].
    """
    pair = closest_points_segments(left_shoulder, right_hip, right_shoulder, left_hip)
    return np.asarray(0.5 * (pair.point_first + pair.point_second), dtype=np.float64)


_DEFAULT_DIMENSIONS: Final = AvatarDimensions()


@dataclass(frozen=True, eq=False)
class HumanAvatar:
    """The avatar of one keypoint frame, in the robot base frame.

    Build it with :meth:`from_keypoints`. The parts, in order, are :data:`PARTS`.

    Attributes:
        shapes: one capsule per part (spheres have ``a == b``).
        keypoints: the nine keypoints it was built from, name -> ``(3,)`` [m].
        body_centre: centre of the body cylinder (torso diagonals' crossing) [m].
        body_half_height: half-height of the body cylinder [m].
        body_radius: radius of the body cylinder (and of the capsule containing it) [m].
        velocity_a: velocity of each part's first axis end, ``(m, 3)`` [m/s], or None.
        velocity_b: velocity of each part's second axis end, ``(m, 3)`` [m/s], or None.
        prepared: the shapes with the distance routine's constants precomputed.
    """

    shapes: Capsules
    keypoints: Mapping[str, FloatArray]
    body_centre: FloatArray
    body_half_height: float
    body_radius: float
    velocity_a: FloatArray | None = None
    velocity_b: FloatArray | None = None
    _prepared: PreparedCapsules | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def prepared(self) -> PreparedCapsules:
        """The shapes with the distance routine's constants precomputed.

        Computed on first use (the coal path of the control loop never needs it); two
        threads racing here compute the same value.
        """
        cached = self._prepared
        if cached is None:
            cached = PreparedCapsules.from_capsules(self.shapes)
            object.__setattr__(self, "_prepared", cached)
        return cached

    @classmethod
    def from_keypoints(
        cls,
        points: KeypointFrame,
        *,
        velocities: KeypointFrame | None = None,
        dimensions: AvatarDimensions | None = None,
    ) -> HumanAvatar:
        """Build the avatar from the nine keypoints (Sect. 3.3.3).

        Args:
            points: keypoint name -> base-frame point ``(x, y, z)`` [m]; all nine of
                :data:`~gptally.perception.keypoints.KEYPOINTS` are required.
            velocities: optional keypoint name -> velocity [m/s], all nine names.
            dimensions: radii and offsets; the documented defaults when None.

        Raises:
            InvalidInputError: a keypoint (or velocity) is missing, not a 3-vector, NaN or
                infinite, or so large that the avatar would not be finite. Use
                :class:`~gptally.perception.tracker.HumanTracker` for raw detections: it
                holds the last good value instead.
        """
        kp = _frame("points", points)
        vel = None if velocities is None else _frame("velocities", velocities)
        avatar = cls.from_array(kp, vel, dimensions=dimensions)
        shapes = avatar.shapes
        # finite keypoints of absurd magnitude (say 1e308 m) overflow in the construction
        if not (
            np.isfinite(shapes.a).all()
            and np.isfinite(shapes.b).all()
            and np.isfinite(shapes.radius).all()
        ):
            raise InvalidInputError("points", kp, "magnitudes too large: the avatar is not finite")
        return avatar

    @classmethod
    def from_array(
        cls,
        points: FloatArray,
        velocities: FloatArray | None = None,
        *,
        dimensions: AvatarDimensions | None = None,
    ) -> HumanAvatar:
        """Build the avatar from a ``(9, 3)`` array of keypoints in :data:`KEYPOINTS` order.

        The fast constructor used by the tracker at the camera rate: the values are
        trusted (finite, right shape); use :meth:`from_keypoints` for outside data.

        Args:
            points: keypoints, ``(9, 3)`` [m] (copied).
            velocities: keypoint velocities, ``(9, 3)`` [m/s] (copied), or None.
            dimensions: radii and offsets; the documented defaults when None.
        """
        kp = np.array(points, dtype=np.float64)
        vrows = None if velocities is None else np.asarray(velocities, np.float64).tolist()
        return cls._from_rows(kp.tolist(), vrows, dims=dimensions, array=kp)

    @classmethod
    def _from_rows(
        cls,
        rows: list[list[float]],
        vrows: list[list[float]] | None,
        *,
        dims: AvatarDimensions | None = None,
        array: FloatArray | None = None,
    ) -> HumanAvatar:
        """:meth:`from_array` from nine rows of floats (the tracker's state; trusted).

        ``array``, when given, is a fresh ``(9, 3)`` copy of ``rows`` the avatar may keep.
        """
        dims = dims or _DEFAULT_DIMENSIONS
        kp = np.array(rows, dtype=np.float64) if array is None else array
        kp.setflags(write=False)
        # Written in plain floats: nine keypoints, where numpy's per-call overhead would
        # dominate (the construction is the same as with arrays).
        a_rows = [rows[i] for i in _A_LIST]
        b_rows = [rows[i] for i in _B_LIST]
        # Hands: palm centre beyond the wrist, along elbow -> wrist.
        offset = dims.hand_offset
        for part, wrist, elbow in _HANDS:
            (wx, wy, wz), (ex, ey, ez) = rows[wrist], rows[elbow]
            ux, uy, uz = wx - ex, wy - ey, wz - ez
            length = math.sqrt(ux * ux + uy * uy + uz * uz)
            k = offset / length if length > 1e-3 else 0.0
            palm = [wx + k * ux, wy + k * uy, wz + k * uz]
            a_rows[part] = b_rows[part] = palm

        ls, rs, lh, rh = torso = [rows[i] for i in _TORSO_LIST]
        cx, cy, cz = _torso_centre(ls, rs, lh, rh)
        # 2 (shoulders - hips)
        nx = (ls[0] + rs[0]) - (lh[0] + rh[0])
        ny = (ls[1] + rs[1]) - (lh[1] + rh[1])
        nz = (ls[2] + rs[2]) - (lh[2] + rh[2])
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if norm > 2e-6:
            nx, ny, nz = nx / norm, ny / norm, nz / norm
        else:
            nx, ny, nz = 0.0, 0.0, 1.0
        half_height = 0.0
        radial2 = 0.0
        for px, py, pz in torso:
            rx, ry, rz = px - cx, py - cy, pz - cz
            h = rx * nx + ry * ny + rz * nz
            qx, qy, qz = rx - h * nx, ry - h * ny, rz - h * nz
            half_height = max(half_height, abs(h))
            radial2 = max(radial2, qx * qx + qy * qy + qz * qz)
        body_radius = max(dims.body_min_radius, math.sqrt(radial2) + dims.body_margin)
        a_rows[7] = [cx - half_height * nx, cy - half_height * ny, cz - half_height * nz]
        b_rows[7] = [cx + half_height * nx, cy + half_height * ny, cz + half_height * nz]
        radius = np.array(
            [
                dims.head_radius,
                dims.hand_radius,
                dims.hand_radius,
                dims.forearm_radius,
                dims.forearm_radius,
                dims.upper_arm_radius,
                dims.upper_arm_radius,
                body_radius,
            ]
        )
        shapes = Capsules(np.array(a_rows), np.array(b_rows), radius, PARTS)

        velocity_a = velocity_b = None
        if vrows is not None:
            t0, t1, t2, t3 = (vrows[i] for i in _TORSO_LIST)
            torso_v = [(t0[c] + t1[c] + t2[c] + t3[c]) / 4.0 for c in range(3)]
            va_rows = [vrows[i] for i in _A_LIST]
            vb_rows = [vrows[i] for i in _B_LIST]
            va_rows[7] = vb_rows[7] = torso_v
            velocity_a = np.array(va_rows)
            velocity_b = np.array(vb_rows)
        return cls(
            shapes=shapes,
            keypoints={name: kp[row] for row, name in enumerate(KEYPOINTS)},
            body_centre=np.array((cx, cy, cz)),
            body_half_height=half_height,
            body_radius=body_radius,
            velocity_a=velocity_a,
            velocity_b=velocity_b,
        )

    def capsules(self) -> Capsules:
        """The avatar's parts as capsules, named as in :data:`PARTS`."""
        return self.shapes

    @property
    def has_velocities(self) -> bool:
        """Whether part velocities are known."""
        return self.velocity_a is not None

    def part_index(self, name: str) -> int:
        """Index of a part in :data:`PARTS`.

        Raises:
            InvalidInputError: unknown part name.
        """
        return self.shapes.index(name)

    def point_velocity(self, part: int, t: float) -> FloatArray | None:
        """Velocity of the point at axis parameter ``t`` of part ``part`` [m/s].

        Linear interpolation between the velocities of the axis ends (exact for a segment
        whose ends move independently, which is how the keypoints are tracked). Returns
        None when the avatar carries no velocities.
        """
        if self.velocity_a is None or self.velocity_b is None:
            return None
        velocity: FloatArray = (1.0 - t) * self.velocity_a[part] + t * self.velocity_b[part]
        return velocity


def _frame(argument: str, points: KeypointFrame) -> FloatArray:
    """Validate a keypoint mapping and stack it as ``(9, 3)`` in :data:`KEYPOINTS` order."""
    out = np.empty((len(KEYPOINTS), 3))
    for row, name in enumerate(KEYPOINTS):
        if name not in points:
            raise InvalidInputError(argument, sorted(points), f"missing keypoint {name!r}")
        try:
            value = np.asarray(points[name], dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise InvalidInputError(
                f"{argument}[{name!r}]", points[name], "expected (x, y, z)"
            ) from error
        if value.shape != (3,):
            raise InvalidInputError(f"{argument}[{name!r}]", value, "expected (x, y, z)")
        out[row] = value
    if not np.isfinite(out).all():
        row = int(np.argwhere(~np.isfinite(out).all(axis=1))[0, 0])
        name = KEYPOINTS[row]
        raise InvalidInputError(f"{argument}[{name!r}]", out[row], "NaN or infinite")
    return out


def _torso_centre(
    ls: list[float], rs: list[float], lh: list[float], rh: list[float]
) -> tuple[float, float, float]:
    """:func:`torso_centre` in plain floats (the same clamped closest-point construction)."""
    d1 = [rh[k] - ls[k] for k in range(3)]  # left shoulder -> right hip
    d2 = [lh[k] - rs[k] for k in range(3)]  # right shoulder -> left hip
    r = [ls[k] - rs[k] for k in range(3)]
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    c = d1[0] * r[0] + d1[1] * r[1] + d1[2] * r[2]
    f = d2[0] * r[0] + d2[1] * r[1] + d2[2] * r[2]
    inv_a = 1.0 / max(a, 1e-18)
    inv_e = 1.0 / max(e, 1e-18)
    s = min(max((b * f - c * e) / max(a * e - b * b, 1e-300), 0.0), 1.0)
    t = min(max((b * s + f) * inv_e, 0.0), 1.0)
    s = min(max((b * t - c) * inv_a, 0.0), 1.0)
    return (
        0.5 * (ls[0] + s * d1[0] + rs[0] + t * d2[0]),
        0.5 * (ls[1] + s * d1[1] + rs[1] + t * d2[1]),
        0.5 * (ls[2] + s * d1[2] + rs[2] + t * d2[2]),
    )
