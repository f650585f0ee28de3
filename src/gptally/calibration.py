"""Calibration experiments for the Safety Index defaults (see ``docs/safety_index.md``).

The thesis reports behaviour, not constants: in Layout 1 (Section 5.1.2) the end effector
closing on a still hand stops near 0.40 m for GPT_f = 1.0, near 0.45 m for 1.5, and comes as
close as about 0.24 m for 0.5. :func:`approach_stop_distance` replays that situation with the
speed scale of Eq. 3.15 in the loop, so that the defaults can be checked against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gptally.safety_index import SafetyIndexParams, safety_index, speed_scale

__all__ = ["ApproachResult", "approach_stop_distance"]


@dataclass(frozen=True)
class ApproachResult:
    """Outcome of a straight approach toward a still hand.

    Attributes:
        stop_distance: closest distance reached [m].
        time_s: simulated time until the arm came to rest (or the time limit) [s].
        came_to_rest: True when the speed scale fell below ``rest_scale``.
    """

    stop_distance: float
    time_s: float
    came_to_rest: bool


def approach_stop_distance(
    gpt_factor: float,
    *,
    speed: float = 0.1,
    start_distance: float = 0.8,
    params: SafetyIndexParams | None = None,
    period: float = 0.002,
    duration: float = 30.0,
    rest_scale: float = 1e-3,
) -> ApproachResult:
    """Drive a point straight at a still hand at ``speed x speed_scale(SI)`` and see where it stops.

    Args:
        gpt_factor: GPT_f in [0, 2].
        speed: nominal end-effector speed before scaling [m/s].
        start_distance: initial distance to the hand [m].
        params: Safety Index constants.
        period: control period [s] (500 Hz by default).
        duration: time limit [s].
        rest_scale: speed scale under which the arm counts as stopped [-].

    Returns:
        The closest distance reached and when.
    """
    hand = np.array([0.7, 0.0, 0.1])
    direction = np.array([-1.0, 0.0, 0.0])
    distance = start_distance
    t = 0.0
    while t < duration:
        robot = hand + direction * distance
        velocity = -direction * speed
        # SI of the commanded (unscaled) velocity v_r*, as in Alg. 2, then Eq. 3.15.
        si = safety_index(hand, robot, 0, velocity, gpt_factor=gpt_factor, params=params)
        scale = speed_scale(si, params=params)
        if scale < rest_scale:
            return ApproachResult(distance, t, True)
        distance -= speed * scale * period
        t += period
        if distance <= 0.0:
            return ApproachResult(0.0, t, False)
    return ApproachResult(distance, t, False)
