"""The state g decides from (Eq. 3.5) and the features derived from it.

``F_choice = g(L_in, P_Oi, P_init, P_robot, P_human, A_flag, t_elapsed)``: the user's
condition text, the remaining blocks, the current objective, the end effector, the closest
human body part, picking/placing, and the time since the arm stopped. Positions are in the
robot base frame [m]; the user faces the robot along +x (user's right = +y).

"Blocks left" counts the blocks on the table *other than* the current objective, which is
how Prompt 3 counts them ("There is currently 1 block left on the table ready to be picked
up" while the robot goes for another one) and how the Appendix 8.3 conditions use 0, 1, 3.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from gptally._checks import finite_scalar
from gptally.decision.decision import TaskAction
from gptally.errors import InvalidInputError

__all__ = ["Block", "DecisionContext", "Vec3", "blocks_from_positions"]

Vec3 = tuple[float, float, float]


def _vec3(name: str, value: Iterable[float]) -> Vec3:
    try:
        items = tuple(float(v) for v in value)
    except (TypeError, ValueError) as error:
        raise InvalidInputError(name, value, "expected three real numbers [m]") from error
    if len(items) != 3:
        raise InvalidInputError(name, value, f"expected three coordinates, got {len(items)}")
    if not all(math.isfinite(v) for v in items):
        raise InvalidInputError(name, value, "contains NaN or infinite values")
    return (items[0], items[1], items[2])


@dataclass(frozen=True)
class Block:
    """A block still on the table (one of P_Oi).

    Attributes:
        name: the label used in prompts (``"box1"``, ...).
        position: centre of the block in the base frame [m].
    """

    name: str
    position: Vec3

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec3(f"block {self.name!r}", self.position))


@dataclass(frozen=True)
class DecisionContext:
    """Everything g sees when the arm is stopped (Eq. 3.5), with derived features.

    Attributes:
        action: picking or placing (A_flag).
        objective: position of the current objective P_init [m] (the block to pick, or the
            place where the carried block goes).
        end_effector: end-effector position P_robot [m].
        closest_human: closest human body part P_human [m].
        blocks: blocks left on the table besides the current objective (P_Oi).
        time_stopped_s: time since the arm stopped, t_elapsed [s], >= 0.
        condition: the user's condition text L_in ("" for none).
        distance_to_objective_m: derived, ||P_robot - P_init|| [m].
        block_distances_m: derived, ||P_robot - P_Oi|| per block [m] (Prompt 3's ``dist``).
        distance_to_human_m: derived, ||P_robot - P_human|| [m].

    Raises:
        InvalidInputError: a non-finite position, a negative time, a wrong ``action``.
    """

    action: TaskAction
    objective: Vec3
    end_effector: Vec3
    closest_human: Vec3
    blocks: tuple[Block, ...] = ()
    time_stopped_s: float = 0.0
    condition: str = ""
    distance_to_objective_m: float = field(init=False)
    block_distances_m: tuple[float, ...] = field(init=False)
    distance_to_human_m: float = field(init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.action, TaskAction):
            raise InvalidInputError("action", self.action, "expected a TaskAction")
        setattr_ = object.__setattr__
        setattr_(self, "objective", _vec3("objective", self.objective))
        setattr_(self, "end_effector", _vec3("end_effector", self.end_effector))
        setattr_(self, "closest_human", _vec3("closest_human", self.closest_human))
        blocks = tuple(self.blocks)
        if not all(isinstance(b, Block) for b in blocks):
            raise InvalidInputError("blocks", self.blocks, "expected Block records")
        setattr_(self, "blocks", blocks)
        t = finite_scalar("time_stopped_s", self.time_stopped_s)
        if t < 0.0:
            raise InvalidInputError("time_stopped_s", t, "must be >= 0 [s]")
        setattr_(self, "time_stopped_s", t)
        if not isinstance(self.condition, str):
            raise InvalidInputError("condition", self.condition, "expected text")
        ee = self.end_effector
        setattr_(self, "distance_to_objective_m", math.dist(ee, self.objective))
        setattr_(self, "block_distances_m", tuple(math.dist(ee, b.position) for b in blocks))
        setattr_(self, "distance_to_human_m", math.dist(ee, self.closest_human))

    @property
    def picking(self) -> bool:
        """True while picking a block, False while placing it."""
        return self.action is TaskAction.PICKING

    @property
    def blocks_left(self) -> int:
        """Number of blocks on the table besides the current objective."""
        return len(self.blocks)

    @property
    def closer_block_exists(self) -> bool:
        """Whether another block is closer to the end effector than the objective is."""
        d = self.distance_to_objective_m
        return any(b < d for b in self.block_distances_m)

    @property
    def closest_block(self) -> Block | None:
        """The remaining block closest to the end effector, or None if none is left."""
        if not self.blocks:
            return None
        i = min(range(len(self.blocks)), key=self.block_distances_m.__getitem__)
        return self.blocks[i]

    def with_condition(self, condition: str) -> DecisionContext:
        """The same state with another user condition."""
        return DecisionContext(
            action=self.action,
            objective=self.objective,
            end_effector=self.end_effector,
            closest_human=self.closest_human,
            blocks=self.blocks,
            time_stopped_s=self.time_stopped_s,
            condition=condition,
        )

    def with_time_stopped(self, time_stopped_s: float) -> DecisionContext:
        """The same state after another stop duration [s]."""
        return DecisionContext(
            action=self.action,
            objective=self.objective,
            end_effector=self.end_effector,
            closest_human=self.closest_human,
            blocks=self.blocks,
            time_stopped_s=time_stopped_s,
            condition=self.condition,
        )


def blocks_from_positions(positions: Sequence[Iterable[float]]) -> tuple[Block, ...]:
    """Name blocks ``box1``, ``box2``, ... as Prompt 3 does."""
    return tuple(Block(f"box{i + 1}", _vec3(f"box{i + 1}", p)) for i, p in enumerate(positions))
