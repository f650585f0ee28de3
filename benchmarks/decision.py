"""Decision speed: PolicyDecider.decide vs the context rules vs an LLMDecider round trip.

Prints the median and 90th percentile of ``decide`` over the 24 states of Section 4.4 for
conditions of the three built-in suites (the issue's target: PolicyDecider median < 20 us),
the one-off compile time per condition, and, for scale, GPT-4's reported 0.82-0.87 s per
decision (Table 5.5). Run: ``python benchmarks/decision.py``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

from gptally.decision import (
    BUILTIN_SUITES,
    ContextRulesDecider,
    DecisionContext,
    LLMDecider,
    PolicyDecider,
    compile_condition,
    decision_states,
    load_suite,
)
from gptally.llm.testing import ScriptedLLM

REPEATS = 200


def _times(
    decide: Callable[[DecisionContext], object], contexts: list[DecisionContext]
) -> list[float]:
    samples: list[float] = []
    for _ in range(REPEATS):
        for ctx in contexts:
            start = time.perf_counter()
            decide(ctx)
            samples.append(time.perf_counter() - start)
    return samples


def _row(name: str, samples: list[float]) -> None:
    samples = sorted(samples)
    median = statistics.median(samples)
    p90 = samples[int(0.9 * (len(samples) - 1))]
    print(f"{name:<44} median {median * 1e6:8.2f} us   p90 {p90 * 1e6:8.2f} us   n={len(samples)}")


def main() -> None:
    states = decision_states()
    conditions = [e.condition for name in BUILTIN_SUITES for e in load_suite(name).entries]
    contexts = [s.context.with_condition(c) for c in conditions[::7] for s in states]
    policy = PolicyDecider()
    for c in conditions:
        policy.prepare(c)
    print(f"{len(conditions)} conditions, {len(contexts)} contexts x {REPEATS} repeats")
    _row("PolicyDecider.decide (offline policy)", _times(policy.decide, contexts))
    _row(
        "ContextRulesDecider.decide (no condition)", _times(ContextRulesDecider().decide, contexts)
    )
    llm = LLMDecider(ScriptedLLM(["[1]"], repeat_last=True))
    _row("LLMDecider.decide, zero-latency model", _times(llm.decide, contexts[:24]))
    compile_times: list[float] = []
    for c in conditions:
        start = time.perf_counter()
        compile_condition(c)
        compile_times.append(time.perf_counter() - start)
    _row("compile_condition (once per condition)", compile_times)
    print("GPT-4 Prompt 3 (Table 5.5):                   0.82-0.87 s per decision")


if __name__ == "__main__":
    main()
