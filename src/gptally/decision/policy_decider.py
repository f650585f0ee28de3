"""PolicyDecider: the condition compiled once, evaluated exactly at every stop.

This is the thesis's proposed future work ("dividing conditions into subproblems",
Chapter 7): language is read once, by the offline compiler or an LLM in structured mode;
each stop is then a deterministic evaluation of a :class:`~gptally.decision.policy.Policy`
in microseconds (``benchmarks/decision.py``). States the policy does not cover, conditions
that were not understood and the empty condition are decided by Prompt 3's context rules
(:mod:`gptally.decision.context_rules`); contradictions and forbidden demands are resolved
as documented in :mod:`gptally.decision.engine` and reported by the static checks.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from gptally.decision.compiler import CompileResult, compile_condition
from gptally.decision.context import DecisionContext
from gptally.decision.context_rules import decide_by_context
from gptally.decision.decider import Decider, DecisionOutcome
from gptally.decision.engine import CompiledPolicy
from gptally.llm.base import LLM

__all__ = ["PolicyDecider"]

_MAX_CACHE = 64


class PolicyDecider(Decider):
    """Compile the user's condition once (cached per text), then evaluate it at every stop.

    Thread-safe: the cache is updated under a lock (the compilation itself, a model call
    with ``llm``, runs outside it, so several conditions can compile at once).

    Args:
        llm: compile with this model in structured mode; None (default) = offline compiler.
        compiler: a custom ``text -> CompileResult`` compiler (overrides ``llm``).
    """

    kind = "policy"

    def __init__(
        self,
        llm: LLM | None = None,
        *,
        compiler: Callable[[str], CompileResult] | None = None,
    ) -> None:
        if compiler is None:
            if llm is None:
                compiler = compile_condition
            else:
                from gptally.decision.llm_compiler import compile_condition_with_llm

                model = llm

                def compiler(text: str) -> CompileResult:
                    return compile_condition_with_llm(text, model)

        self._compiler = compiler
        self._cache: dict[str, tuple[CompileResult, CompiledPolicy]] = {}
        self.compile_latency_s: dict[str, float] = {}
        self._lock = threading.Lock()

    def compile(self, condition: str) -> CompileResult:
        """Compile (or fetch from the cache) the policy for ``condition``."""
        return self._entry(condition)[0]

    def prepare(self, condition: str) -> None:
        """Compile ``condition`` now, so that the first stop does not pay for it."""
        self._entry(condition)

    def _entry(self, condition: str) -> tuple[CompileResult, CompiledPolicy]:
        entry = self._cache.get(condition)
        if entry is None:
            start = time.perf_counter()
            result = self._compiler(condition)
            latency = time.perf_counter() - start
            entry = (result, CompiledPolicy(result.policy))
            with self._lock:
                self.compile_latency_s[condition] = latency
                if condition not in self._cache and len(self._cache) >= _MAX_CACHE:
                    self._cache.pop(next(iter(self._cache)))
                self._cache[condition] = entry
        return entry

    def decide(self, context: DecisionContext) -> DecisionOutcome:
        """Evaluate the compiled policy in ``context`` (never raises for a valid context)."""
        start = time.perf_counter()
        entry = self._cache.get(context.condition)
        if entry is None:
            entry = self._entry(context.condition)
            start = time.perf_counter()
        result, compiled = entry
        if not result.policy.rules and result.policy.default is None:
            basis = (
                "no-condition"
                if result.source == "none"
                else ("not-understood" if not result.understood else "no-rules")
            )
            decision = decide_by_context(context)
            forbidden = compiled.forbidden_in(
                context.picking,
                context.distance_to_objective_m,
                context.blocks_left,
                context.time_stopped_s,
            )
            if decision in forbidden:
                verdict = compiled.evaluate(
                    context.picking,
                    context.distance_to_objective_m,
                    context.blocks_left,
                    context.time_stopped_s,
                    lambda: decision,
                )
                decision = verdict.decision or decision
            return DecisionOutcome(
                decision,
                self.kind,
                basis,
                latency_s=time.perf_counter() - start,
                uncovered=basis != "no-condition",
            )
        verdict = compiled.evaluate(
            context.picking,
            context.distance_to_objective_m,
            context.blocks_left,
            context.time_stopped_s,
            lambda: decide_by_context(context),
        )
        return DecisionOutcome(
            verdict.decision,
            self.kind,
            verdict.source,
            latency_s=time.perf_counter() - start,
            contradictory=verdict.contradictory,
            forbidden_conflict=verdict.forbidden_conflict,
            uncovered=verdict.uncovered,
        )
