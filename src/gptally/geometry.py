"""Geometric primitives shared by the arm model and the human avatar.

Both the arm's links and the avatar's body parts are described as capsules (a segment
swept by a sphere); a sphere is a capsule whose two end points coincide. Arrays are laid
out as ``(n, 3)`` end points and ``(n,)`` radii, in the robot base frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Capsules"]


@dataclass(frozen=True)
class Capsules:
    """A set of ``n`` capsules.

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
