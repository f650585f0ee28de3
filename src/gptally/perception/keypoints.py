"""The nine BlazePose keypoints the thesis builds its avatar from (Section 3.3.3).

BlazePose (MediaPipe Pose Landmarker) predicts 33 landmarks; the thesis keeps nine of
them: the head, both shoulders, elbows, wrists and hips. Names and indices are
MediaPipe's own (the Pose Landmarker's landmark list: 0 nose, 11 left shoulder,
12 right shoulder, 13 left elbow, 14 right elbow, 15 left wrist, 16 right wrist,
23 left hip, 24 right hip; https://ai.google.dev/edge/mediapipe/solutions/vision/pose_landmarker).
"Left" and "right" are the person's own sides, so with the user facing the robot the user's
left is -y in the robot base frame.

A *keypoint frame* is a mapping from these names to base-frame points ``(x, y, z)`` [m].
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gptally.errors import InvalidInputError

__all__ = [
    "KEYPOINTS",
    "KEYPOINT_INDEX",
    "MEDIAPIPE_LANDMARK_COUNT",
    "KeypointFrame",
    "from_landmarks",
    "keypoint_array",
]

#: Number of landmarks in a full MediaPipe Pose (BlazePose) result.
MEDIAPIPE_LANDMARK_COUNT: Final = 33

#: The nine keypoints used by the avatar, name -> MediaPipe landmark index.
KEYPOINT_INDEX: Final[Mapping[str, int]] = {
    "nose": 0,
    "left_shoulder": 11,
    "right_shoulder": 12,
    "left_elbow": 13,
    "right_elbow": 14,
    "left_wrist": 15,
    "right_wrist": 16,
    "left_hip": 23,
    "right_hip": 24,
}

#: The nine keypoint names, in MediaPipe index order (the row order of :func:`keypoint_array`).
KEYPOINTS: Final[tuple[str, ...]] = tuple(KEYPOINT_INDEX)

#: A frame of keypoints: name -> base-frame point ``(x, y, z)`` [m].
KeypointFrame = Mapping[str, ArrayLike]


def from_landmarks(landmarks: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """Pick the nine keypoints out of a full 33-landmark MediaPipe result.

    Args:
        landmarks: shape ``(33, 3)`` (or ``(33, k)`` with ``k >= 3``; extra columns such
            as visibility are dropped), already in the robot base frame [m].

    Returns:
        A keypoint frame (name -> ``(3,)`` array). NaN rows are kept as NaN: the tracker
        flags them as missing.

    Raises:
        InvalidInputError: the array does not have 33 rows of at least 3 columns.
    """
    array = np.asarray(landmarks, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] != MEDIAPIPE_LANDMARK_COUNT or array.shape[1] < 3:
        raise InvalidInputError(
            "landmarks", array.shape, f"expected shape ({MEDIAPIPE_LANDMARK_COUNT}, >=3)"
        )
    return {name: array[index, :3].copy() for name, index in KEYPOINT_INDEX.items()}


def keypoint_array(points: KeypointFrame) -> NDArray[np.float64]:
    """Stack a keypoint frame into a ``(9, 3)`` array in :data:`KEYPOINTS` order.

    Missing names become NaN rows; values are not checked for finiteness here.

    Raises:
        InvalidInputError: an unknown name, or a value that is not a 3-vector.
    """
    unknown = set(points) - set(KEYPOINTS)
    if unknown:
        raise InvalidInputError("points", sorted(unknown), f"unknown keypoints; use {KEYPOINTS}")
    out = np.full((len(KEYPOINTS), 3), np.nan)
    for row, name in enumerate(KEYPOINTS):
        if name in points:
            try:
                value = np.asarray(points[name], dtype=np.float64)
            except (TypeError, ValueError) as error:
                raise InvalidInputError(name, points[name], "expected a point (x, y, z)") from error
            if value.shape != (3,):
                raise InvalidInputError(name, value, "expected a point (x, y, z)")
            out[row] = value
    return out
