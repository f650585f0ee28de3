"""The one interface every decider implements, and the record it returns.

A decider maps a :class:`~gptally.decision.context.DecisionContext` to a
:class:`DecisionOutcome`: a :class:`~gptally.decision.decision.Decision` or *no answer*
(``decision is None``), with where it came from, the raw model text, latency and tokens.
Deciders never raise for a valid context: a model that is down, slow or talking nonsense is
*no answer*, and the caller's documented fallback for no answer is
:data:`NO_ANSWER_FALLBACK` (WAIT: the arm is already stopped, and waiting moves nothing).
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass

from gptally.decision.context import DecisionContext
from gptally.decision.context_rules import decide_by_context
from gptally.decision.decision import Decision

__all__ = ["NO_ANSWER_FALLBACK", "ContextRulesDecider", "Decider", "DecisionOutcome"]

#: What the caller does when a decider gives no answer.
NO_ANSWER_FALLBACK = Decision.WAIT


@dataclass(frozen=True, slots=True)
class DecisionOutcome:
    """One decision (or no answer) and how it was reached.

    Attributes:
        decision: the decision, or None for *no answer* (use :meth:`or_fallback`).
        source: the decider kind: ``"llm"``, ``"policy"`` or ``"context"``.
        basis: how it was reached -- for policies ``"rule"``, ``"default"``,
            ``"resolution"``, ``"fallback"`` (uncovered state, context rules),
            ``"no-condition"``, ``"not-understood"``, ``"no-policy"``; for the LLM
            ``"answer"`` or ``"no-answer"``.
        raw: the model's raw answer text ("" when no model was asked).
        latency_s: time spent deciding [s] (model call included).
        prompt_tokens: prompt tokens, when a model reported them.
        completion_tokens: completion tokens, when a model reported them.
        contradictory: the policy's rules disagree in this state (resolved cautiously).
        forbidden_conflict: a rule demanded a forbidden decision here (prohibition won).
        uncovered: no rule covered this state.
        reason: why there is no answer (or other remarks), "" otherwise.
    """

    decision: Decision | None
    source: str
    basis: str = ""
    raw: str = ""
    latency_s: float = 0.0
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    contradictory: bool = False
    forbidden_conflict: bool = False
    uncovered: bool = False
    reason: str = ""

    @property
    def answered(self) -> bool:
        """True when the decider gave a decision."""
        return self.decision is not None

    @property
    def total_tokens(self) -> int | None:
        """Prompt plus completion tokens, or None when unknown."""
        if self.prompt_tokens is None or self.completion_tokens is None:
            return None
        return self.prompt_tokens + self.completion_tokens

    def or_fallback(self, fallback: Decision = NO_ANSWER_FALLBACK) -> Decision:
        """The decision, or ``fallback`` (WAIT by default) when there is no answer."""
        return self.decision if self.decision is not None else fallback


class Decider(abc.ABC):
    """Chooses h1/h2/h3 when the arm is stopped (g of Eq. 3.1)."""

    #: short name used in reports (``"llm"``, ``"policy"``, ``"context"``)
    kind: str = "decider"

    def prepare(self, condition: str) -> None:  # noqa: B027 - optional hook
        """Get ready for a new user condition (e.g. compile it once). Default: nothing."""

    @abc.abstractmethod
    def decide(self, context: DecisionContext) -> DecisionOutcome:
        """Decide in ``context``; never raises for a valid context."""

    async def adecide(self, context: DecisionContext) -> DecisionOutcome:
        """:meth:`decide` for asyncio callers (deciders that wait on a model override it)."""
        return self.decide(context)


class ContextRulesDecider(Decider):
    """Prompt 3's no-condition context rules, ignoring any condition text (a baseline)."""

    kind = "context"

    def decide(self, context: DecisionContext) -> DecisionOutcome:
        """Apply :func:`~gptally.decision.context_rules.decide_by_context`."""
        start = time.perf_counter()
        decision = decide_by_context(context)
        return DecisionOutcome(
            decision, "context", "no-condition", latency_s=time.perf_counter() - start
        )
