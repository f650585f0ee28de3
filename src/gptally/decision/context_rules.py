"""The decision without a user condition: the context rules of Prompt 3 (Appendix 8.3).

Prompt 3's "Note on the decision-making process" gives the model three rules of thumb,
which gptally applies exactly when the user has said nothing (or nothing understood):

* "Waiting is advantageous if the distance with the current objective is rather small.
  Less than 0.2m is considered very small." -> WAIT below :data:`WAIT_DISTANCE_M`,
* "If you have been stuck in a situation for more than 5 seconds, you should not wait
  anymore!" -> no WAIT once stopped longer than :data:`MAX_WAIT_S`,
* "Switching the objective is advantageous if the distance with other boxes is smaller than
  the current distance to the objective." and "When you are placing, you should stick to
  your objective." -> CHANGE_OBJECTIVE only while picking, and only if another block exists
  and is closer to the end effector than the objective,
* otherwise WITHDRAW (move to a safe intermediate point and try again).
"""

from __future__ import annotations

from gptally.decision.context import DecisionContext
from gptally.decision.decision import Decision

__all__ = ["MAX_WAIT_S", "WAIT_DISTANCE_M", "context_rule_decision", "decide_by_context"]

#: Distance to the objective below which waiting is advantageous [m] (Prompt 3).
WAIT_DISTANCE_M = 0.2
#: Longest wait before the arm should stop waiting [s] (Prompt 3).
MAX_WAIT_S = 5.0


def context_rule_decision(
    picking: bool, distance_m: float, time_stopped_s: float, closer_block_exists: bool
) -> Decision:
    """Prompt 3's context rules on plain features.

    Args:
        picking: True while picking, False while placing.
        distance_m: end effector to current objective [m].
        time_stopped_s: time since the arm stopped [s].
        closer_block_exists: another block is closer to the end effector than the objective.
    """
    if distance_m < WAIT_DISTANCE_M and time_stopped_s <= MAX_WAIT_S:
        return Decision.WAIT
    if picking and closer_block_exists:
        return Decision.CHANGE_OBJECTIVE
    return Decision.WITHDRAW


def decide_by_context(context: DecisionContext) -> Decision:
    """Prompt 3's context rules applied to a :class:`DecisionContext`."""
    return context_rule_decision(
        context.picking,
        context.distance_to_objective_m,
        context.time_stopped_s,
        context.closer_block_exists,
    )
