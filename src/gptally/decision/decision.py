"""The three decisions of the decision-making module g (Section 3.5, Eq. 3.5).

When the Danger Score exceeds 0.8 the arm stops, and g chooses one of three functions
``h_i`` (Fig. 3.5). :class:`Decision` keeps the thesis's indices, which are also the
numbers Prompt 3 asks the model to answer with (``[1]``, ``[2]``, ``[3]``).
"""

from __future__ import annotations

import enum
from typing import Literal

from gptally.errors import InvalidInputError

__all__ = ["CAUTION_ORDER", "Decision", "DecisionName", "TaskAction"]

#: the decisions' names in policies and JSON
DecisionName = Literal["wait", "withdraw", "change_objective"]


class Decision(enum.IntEnum):
    """What the stopped arm does next (F_choice of Eq. 3.1).

    Attributes:
        WAIT: h1, stay where it is until the Safety Index rises (Section 3.6).
        WITHDRAW: h2, move to an intermediate safe position, then try again (Section 3.6.1).
        CHANGE_OBJECTIVE: h3, abandon the current block for another one (Section 3.6.2).
    """

    WAIT = 1
    WITHDRAW = 2
    CHANGE_OBJECTIVE = 3

    @property
    def label(self) -> DecisionName:
        """The lower-case name used in policies and JSON (``wait``, ``change_objective``, ...)."""
        return _LABELS[self]

    @property
    def words(self) -> str:
        """The decision in plain words, for messages to the user."""
        return _WORDS[self]

    @classmethod
    def from_label(cls, label: str) -> Decision:
        """Parse ``"wait"``, ``"withdraw"``, ``"change_objective"`` (or ``"1"``..``"3"``).

        Raises:
            InvalidInputError: any other text.
        """
        key = label.strip().lower().replace(" ", "_").replace("-", "_")
        for decision in cls:
            if key in (decision.label, str(decision.value)):
                return decision
        raise InvalidInputError("decision", label, "expected wait, withdraw or change_objective")


_LABELS: dict[Decision, DecisionName] = {
    Decision.WAIT: "wait",
    Decision.WITHDRAW: "withdraw",
    Decision.CHANGE_OBJECTIVE: "change_objective",
}
_WORDS = {
    Decision.WAIT: "wait",
    Decision.WITHDRAW: "withdraw",
    Decision.CHANGE_OBJECTIVE: "change objective",
}

#: The documented resolution order when rules disagree: the more cautious action first.
#: Waiting keeps the arm still; withdrawing moves it away from the person along a checked
#: path; changing objective starts a new approach. A user's own priority overrides it.
CAUTION_ORDER: tuple[Decision, ...] = (Decision.WAIT, Decision.WITHDRAW, Decision.CHANGE_OBJECTIVE)


class TaskAction(enum.Enum):
    """What the arm was doing when it stopped (A_flag of Eq. 3.5)."""

    PICKING = "picking"
    PLACING = "placing"
