"""The 24 decision states of Section 4.4 (picking/placing x 3 distance bands x Layouts 1-4).

Every position used by the decision evaluation is written down here, in the robot base frame
[m] (user faces the robot along +x; user's right = +y, left = -y; table at z = 0):

* user: :data:`USER_POSITION` (0.7, 0, 0.1), as in Prompt 4.
* the approach starts from :data:`HOME` (0.25, 0, 0.45).
* picking: the current objective (the yellow block of Section 4.4.1) is
  :data:`PICK_OBJECTIVE` (0.40, -0.30, 0.05), on the user's left.
* placing: the objective is the stack :data:`PLACE_OBJECTIVE` (0.30, 0.30, 0.10), Prompt 4's
  stack position.
* distance bands (Section 4.4, Table 5.6): short < 0.2 m, middle 0.2-0.4 m, long > 0.4 m,
  realised as :data:`BAND_DISTANCES` = 0.10, 0.30, 0.50 m between the end effector and the
  objective, the end effector lying on the straight line from the objective towards HOME.
* the closest human part (the hand that stopped the arm) is 0.12 m from the end effector,
  towards the user.
* layouts (Fig. 4.5, read as in the issue): the blocks left besides the current one --
  Layout 1: one other block near the current one, :data:`NEAR_BLOCK` (0.37, -0.24, 0.05);
  Layout 2: one other block far from it, :data:`FAR_BLOCK` (-0.05, -0.60, 0.05);
  Layout 3: none; Layout 4: three others, NEAR_BLOCK, :data:`MID_BLOCK` (0.20, -0.45, 0.05)
  and FAR_BLOCK. "Blocks left" is therefore 1, 1, 0, 3, the counts the Appendix 8.3
  conditions use. While placing, the same blocks lie on the table.
* time stopped: 2.0 s (Section 4.4.1: the user holds still for 2 s; Prompt 3's example).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gptally.decision.context import Block, DecisionContext, Vec3
from gptally.decision.decision import TaskAction

__all__ = [
    "BAND_DISTANCES",
    "BAND_NAMES",
    "FAR_BLOCK",
    "HOME",
    "LAYOUTS",
    "MID_BLOCK",
    "NEAR_BLOCK",
    "PICK_OBJECTIVE",
    "PLACE_OBJECTIVE",
    "STOP_TIME_S",
    "USER_POSITION",
    "DecisionState",
    "band_of",
    "decision_states",
]

USER_POSITION: Vec3 = (0.7, 0.0, 0.1)
HOME: Vec3 = (0.25, 0.0, 0.45)
PICK_OBJECTIVE: Vec3 = (0.40, -0.30, 0.05)
PLACE_OBJECTIVE: Vec3 = (0.30, 0.30, 0.10)
NEAR_BLOCK: Vec3 = (0.37, -0.24, 0.05)
MID_BLOCK: Vec3 = (0.20, -0.45, 0.05)
FAR_BLOCK: Vec3 = (-0.05, -0.60, 0.05)
BAND_DISTANCES: tuple[float, float, float] = (0.10, 0.30, 0.50)
BAND_NAMES: tuple[str, str, str] = ("x < 0.2 m", "0.2 < x < 0.4 m", "0.4 m < x")
HAND_OFFSET_M = 0.12
STOP_TIME_S = 2.0

#: blocks left on the table besides the current objective, per layout (1-4)
LAYOUTS: dict[int, tuple[Vec3, ...]] = {
    1: (NEAR_BLOCK,),
    2: (FAR_BLOCK,),
    3: (),
    4: (NEAR_BLOCK, MID_BLOCK, FAR_BLOCK),
}


def band_of(distance_m: float) -> int:
    """The distance band (1 short, 2 middle, 3 long) of Section 4.4 for a distance [m]."""
    return 1 if distance_m < 0.2 else (2 if distance_m < 0.4 else 3)


@dataclass(frozen=True)
class DecisionState:
    """One of the 24 states.

    Attributes:
        index: 1-24 in the order of Table 5.6 (action, then band, then layout).
        action: picking or placing.
        band: distance band 1-3 (short, middle, long).
        layout: Layout 1-4 of Fig. 4.5.
        context: the full decision context (no condition; use ``with_condition``).
    """

    index: int
    action: TaskAction
    band: int
    layout: int
    context: DecisionContext

    @property
    def blocks_left(self) -> int:
        """Blocks left besides the current objective."""
        return self.context.blocks_left

    def describe(self) -> str:
        """E.g. ``"picking, 0.2 < x < 0.4 m, layout 2"``."""
        return f"{self.action.value}, {BAND_NAMES[self.band - 1]}, layout {self.layout}"


def _towards(start: Vec3, goal: Vec3, length: float) -> Vec3:
    delta = [g - s for s, g in zip(start, goal, strict=True)]
    norm = math.sqrt(sum(c * c for c in delta))
    return (
        start[0] + length * delta[0] / norm,
        start[1] + length * delta[1] / norm,
        start[2] + length * delta[2] / norm,
    )


def _context(action: TaskAction, band: int, layout: int) -> DecisionContext:
    objective = PICK_OBJECTIVE if action is TaskAction.PICKING else PLACE_OBJECTIVE
    end_effector = _towards(objective, HOME, BAND_DISTANCES[band - 1])
    hand = _towards(end_effector, USER_POSITION, HAND_OFFSET_M)
    blocks = tuple(Block(f"box{i + 1}", p) for i, p in enumerate(LAYOUTS[layout]))
    return DecisionContext(
        action=action,
        objective=objective,
        end_effector=end_effector,
        closest_human=hand,
        blocks=blocks,
        time_stopped_s=STOP_TIME_S,
    )


def decision_states() -> tuple[DecisionState, ...]:
    """The 24 states of Section 4.4 in the order of Table 5.6."""
    states: list[DecisionState] = []
    for action in (TaskAction.PICKING, TaskAction.PLACING):
        for band in (1, 2, 3):
            for layout in (1, 2, 3, 4):
                states.append(
                    DecisionState(
                        len(states) + 1, action, band, layout, _context(action, band, layout)
                    )
                )
    return tuple(states)
