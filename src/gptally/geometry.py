"""Geometric primitives shared by the arm model and the human avatar.

Both the arm's links and the avatar's body parts are described as capsules (a segment
swept by a sphere); a sphere is a capsule whose two end points coincide. Arrays are laid
out as ``(n, 3)`` end points and ``(n,)`` radii, in the robot base frame, metres.

The distance routines are closed form and vectorised:

* :func:`closest_points_segments` -- closest points between pairs of segments, broadcast
  over leading dimensions. It follows the classic clamped-parameter construction (Ericson,
  *Real-Time Collision Detection*, Sect. 5.1.9) and adds one extra pass of exact
  coordinate minimisation, which keeps it exact for parallel and degenerate (zero-length)
  segments without a special case per configuration.
* :func:`capsule_distances` -- every pair between two capsule sets at once (e.g. ``n`` arm
  links against ``m`` avatar parts): surface distance, witness points on both surfaces and
  the unit normal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gptally._checks import finite_vectors
from gptally.errors import InvalidInputError

__all__ = [
    "CapsuleDistances",
    "Capsules",
    "SegmentClosestPoints",
    "capsule_distances",
    "closest_points_segments",
    "segment_parameters",
]

FloatArray = NDArray[np.float64]

#: Squared length [m^2] under which a segment is treated as a point (1 nm).
_POINT_LENGTH2 = 1e-18
#: Relative threshold on ``a e - b^2`` under which two segments count as parallel.
_PARALLEL = 1e-12
#: Axis distance [m] under which the normal is taken from the fallback direction.
_NORMAL_EPS = 1e-12


@dataclass(frozen=True)
class Capsules:
    """A set of ``n`` capsules.

    Construction does no validation (the arm model builds one every control cycle); use
    :meth:`checked` for data from outside.

    Attributes:
        a: first end point of each axis segment, shape ``(n, 3)`` [m].
        b: second end point of each axis segment, shape ``(n, 3)`` [m]; ``a == b`` is a sphere.
        radius: radius of each capsule, shape ``(n,)`` [m].
        names: one name per capsule (e.g. ``"forearm"``, ``"left_hand"``).
    """

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    radius: NDArray[np.float64]
    names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def checked(
        cls, a: ArrayLike, b: ArrayLike, radius: ArrayLike, names: tuple[str, ...] | list[str]
    ) -> Capsules:
        """Build a validated capsule set.

        Args:
            a: first end points, shape ``(n, 3)`` [m].
            b: second end points, shape ``(n, 3)`` [m].
            radius: radii, shape ``(n,)``, each >= 0 [m].
            names: ``n`` names.

        Raises:
            InvalidInputError: wrong shapes, non-finite values, negative radius, or a
                number of names that does not match.
        """
        a_arr = finite_vectors("a", a).reshape(-1, 3)
        b_arr = finite_vectors("b", b).reshape(-1, 3)
        r_arr = np.asarray(radius, dtype=np.float64).reshape(-1)
        names_t = tuple(names)
        n = len(names_t)
        if a_arr.shape != (n, 3) or b_arr.shape != (n, 3) or r_arr.shape != (n,):
            raise InvalidInputError(
                "capsules",
                (a_arr.shape, b_arr.shape, r_arr.shape, n),
                "a, b must be (n, 3) and radius (n,) with n == len(names)",
            )
        if not np.isfinite(r_arr).all() or (r_arr < 0.0).any():
            raise InvalidInputError("radius", r_arr, "radii must be finite and >= 0")
        return cls(
            np.ascontiguousarray(a_arr), np.ascontiguousarray(b_arr),
            np.ascontiguousarray(r_arr), names_t,
        )

    @classmethod
    def spheres(
        cls, centres: ArrayLike, radius: ArrayLike, names: tuple[str, ...] | list[str]
    ) -> Capsules:
        """Build a validated set of spheres (capsules with ``a == b``)."""
        c = finite_vectors("centres", centres).reshape(-1, 3)
        return cls.checked(c, c.copy(), radius, names)

    def concatenate(self, other: Capsules) -> Capsules:
        """Return the union of two sets (this one first)."""
        return Capsules(
            np.concatenate([self.a, other.a]),
            np.concatenate([self.b, other.b]),
            np.concatenate([self.radius, other.radius]),
            self.names + other.names,
        )

    def index(self, name: str) -> int:
        """Index of the capsule called ``name``.

        Raises:
            InvalidInputError: no capsule has that name.
        """
        try:
            return self.names.index(name)
        except ValueError as error:
            raise InvalidInputError("name", name, f"not one of {self.names}") from error


class SegmentClosestPoints(NamedTuple):
    """Closest points between pairs of segments (broadcast shape ``S``).

    Attributes:
        s: parameter of the closest point on the first segment, in [0, 1], shape ``S``.
        t: parameter of the closest point on the second segment, in [0, 1], shape ``S``.
        point_first: ``p0 + s (p1 - p0)``, shape ``S + (3,)`` [m].
        point_second: ``q0 + t (q1 - q0)``, shape ``S + (3,)`` [m].
        distance: distance between the two points, shape ``S`` [m].
    """

    s: FloatArray
    t: FloatArray
    point_first: FloatArray
    point_second: FloatArray
    distance: FloatArray


def segment_parameters(
    a: FloatArray, e: FloatArray, b: FloatArray, c: FloatArray, f: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Clamped parameters of the closest points from the segments' dot products.

    With ``d1 = p1 - p0``, ``d2 = q1 - q0`` and ``r = p0 - q0``, the squared distance
    ``|r + s d1 - t d2|^2`` is minimised over ``(s, t)`` in ``[0, 1]^2``. The inputs are
    ``a = d1.d1``, ``e = d2.d2``, ``b = d1.d2``, ``c = d1.r``, ``f = d2.r`` (any broadcast
    compatible shapes). The interior stationary point (or ``s = 0`` when the segments are
    parallel) is clamped, then one exact minimisation over ``t``, over ``s`` and over ``t``
    again is applied. Each pass can only decrease the distance, and the first two already
    reproduce Ericson's exact construction, so the result is the global minimum; the last
    pass makes ``t`` optimal for the final ``s`` (both are optimal for each other).
    Degenerate segments (length below 1 nm) get parameter 0.

    Returns:
        ``(s, t)``, each of the broadcast shape, in [0, 1].
    """
    inv_a = np.divide(1.0, a, out=np.zeros_like(a), where=a > _POINT_LENGTH2)
    inv_e = np.divide(1.0, e, out=np.zeros_like(e), where=e > _POINT_LENGTH2)
    ae = a * e
    denom = ae - b * b
    ok = denom > _PARALLEL * ae
    s = np.divide(b * f - c * e, denom, out=np.zeros_like(denom), where=ok)
    np.clip(s, 0.0, 1.0, out=s)
    t = np.clip((b * s + f) * inv_e, 0.0, 1.0)
    s = np.clip((b * t - c) * inv_a, 0.0, 1.0)
    t = np.clip((b * s + f) * inv_e, 0.0, 1.0)
    return s, t


def closest_points_segments(
    p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike
) -> SegmentClosestPoints:
    """Closest points between segments ``[p0, p1]`` and ``[q0, q1]``.

    All four arguments have shape ``(..., 3)`` and broadcast against each other, so one call
    handles a batch of pairs (or all pairs of two sets, with ``p[:, None]`` and ``q[None]``).
    Parallel, collinear, overlapping and zero-length segments are handled.

    Args:
        p0: first segment's start, ``(..., 3)`` [m].
        p1: first segment's end, ``(..., 3)`` [m].
        q0: second segment's start, ``(..., 3)`` [m].
        q1: second segment's end, ``(..., 3)`` [m].

    Returns:
        The parameters, the points and their distance.

    Raises:
        InvalidInputError: a shape is not ``(..., 3)`` or a value is NaN / infinite.
    """
    P0 = finite_vectors("p0", p0)
    P1 = finite_vectors("p1", p1)
    Q0 = finite_vectors("q0", q0)
    Q1 = finite_vectors("q1", q1)
    d1 = P1 - P0
    d2 = Q1 - Q0
    r = P0 - Q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    b = np.einsum("...i,...i->...", d1, d2)
    c = np.einsum("...i,...i->...", d1, r)
    f = np.einsum("...i,...i->...", d2, r)
    a, e, b, c, f = np.broadcast_arrays(a, e, b, c, f)
    s, t = segment_parameters(
        np.asarray(a, dtype=np.float64), np.asarray(e, dtype=np.float64),
        np.asarray(b, dtype=np.float64), np.asarray(c, dtype=np.float64),
        np.asarray(f, dtype=np.float64),
    )
    first = P0 + s[..., None] * d1
    second = Q0 + t[..., None] * d2
    diff = second - first
    distance = np.sqrt(np.einsum("...i,...i->...", diff, diff))
    return SegmentClosestPoints(s, t, first, second, distance)


class CapsuleDistances(NamedTuple):
    """Distances between every capsule of a first set (``n``) and of a second set (``m``).

    Attributes:
        distance: surface-to-surface distance, clipped at 0 when they overlap, ``(n, m)`` [m].
        signed_distance: the same without clipping (negative = penetration depth along
            the normal), ``(n, m)`` [m].
        point_first: witness point on the first capsule's surface, ``(n, m, 3)`` [m]
            (axis point + radius * normal).
        point_second: witness point on the second capsule's surface, ``(n, m, 3)`` [m]
            (axis point - radius * normal). When the capsules overlap, the two witnesses
            are the deepest points of each surface along the normal.
        normal: unit vector from the first capsule's axis point towards the second's,
            ``(n, m, 3)``. When the axes touch (distance < 1e-12 m) the direction between
            the capsules' centres is used, and +z if those coincide too.
        s: parameter along the first capsule's axis (0 at ``a``, 1 at ``b``), ``(n, m)``.
        t: parameter along the second capsule's axis, ``(n, m)``.
    """

    distance: FloatArray
    signed_distance: FloatArray
    point_first: FloatArray
    point_second: FloatArray
    normal: FloatArray
    s: FloatArray
    t: FloatArray


def capsule_distances(first: Capsules, second: Capsules) -> CapsuleDistances:
    """Distances, witness points and normals for all pairs of two capsule sets.

    The inputs are trusted (no validation: this is the control loop's hot path); build
    external data with :meth:`Capsules.checked`. Dot products are formed with matrix
    products, so the cost is a fixed number of small numpy operations independent of
    ``n`` and ``m`` for the sizes of an arm and an avatar.

    Args:
        first: ``n`` capsules (e.g. the arm's links).
        second: ``m`` capsules (e.g. the avatar's parts).

    Returns:
        The :class:`CapsuleDistances` of all ``n x m`` pairs.
    """
    A0, R1 = first.a, first.radius
    B0, R2 = second.a, second.radius
    d1 = first.b - A0
    d2 = second.b - B0
    a = np.einsum("ij,ij->i", d1, d1)[:, None]
    e = np.einsum("ij,ij->i", d2, d2)[None, :]
    b = d1 @ d2.T
    # c = d1 . (A0 - B0), f = d2 . (A0 - B0), without the (n, m, 3) difference.
    c = np.einsum("ij,ij->i", d1, A0)[:, None] - d1 @ B0.T
    f = A0 @ d2.T - np.einsum("ij,ij->i", d2, B0)[None, :]
    s, t = segment_parameters(a, e, b, c, f)
    p = A0[:, None, :] + s[:, :, None] * d1[:, None, :]
    q = B0[None, :, :] + t[:, :, None] * d2[None, :, :]
    diff = q - p
    axis = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    small = axis < _NORMAL_EPS
    if small.any():
        centre = 0.5 * (second.a + second.b)[None, :, :] - 0.5 * (first.a + first.b)[:, None, :]
        fallback = np.where(
            (np.linalg.norm(centre, axis=-1) < _NORMAL_EPS)[..., None],
            np.array([0.0, 0.0, 1.0]),
            centre,
        )
        diff = np.where(small[..., None], fallback, diff)
        norm = np.linalg.norm(diff, axis=-1)
        normal = diff / norm[..., None]
    else:
        normal = diff / axis[..., None]
    signed = axis - R1[:, None] - R2[None, :]
    return CapsuleDistances(
        distance=np.maximum(signed, 0.0),
        signed_distance=signed,
        point_first=p + R1[:, None, None] * normal,
        point_second=q - R2[None, :, None] * normal,
        normal=normal,
        s=s,
        t=t,
    )
