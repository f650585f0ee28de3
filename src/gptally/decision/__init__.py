"""g: what the stopped arm does next -- wait, withdraw or change objective (Section 3.5).

Two deciders behind one interface (:class:`Decider`):

* :class:`LLMDecider`, the thesis's method: Prompt 3 at every stop, answer ``[1|2|3]``.
* :class:`PolicyDecider`: the user's condition compiled once into a typed :class:`Policy`
  (offline by :func:`compile_condition`, or by an LLM in structured mode), checked for
  contradictions, forbidden demands and gaps (:func:`check_policy`), then evaluated exactly
  at every stop in microseconds.

With no condition, Prompt 3's context rules decide (:func:`decide_by_context`). After a
WAIT the decision is made again every 2 s while the arm stays stopped (:class:`DecisionCycle`).
The 24 states of Section 4.4, a reference evaluator of the canonical condition grammar and
:func:`evaluate_decider` measure any decider's balanced accuracy (Table 5.5).

Example:
    >>> from gptally.decision import PolicyDecider, decision_states
    >>> state = decision_states()[4]  # picking, 0.2-0.4 m, layout 1
    >>> ctx = state.context.with_condition("Always wait when picking. Otherwise withdraw.")
    >>> PolicyDecider().decide(ctx).decision
    <Decision.WAIT: 1>
"""

from gptally.decision.analysis import Finding, FindingKind, check_policy
from gptally.decision.compiler import CompileResult, compile_condition
from gptally.decision.context import Block, DecisionContext, Vec3, blocks_from_positions
from gptally.decision.context_rules import (
    MAX_WAIT_S,
    WAIT_DISTANCE_M,
    context_rule_decision,
    decide_by_context,
)
from gptally.decision.cycle import REDECIDE_AFTER_S, CycleEvent, DecisionCycle, should_redecide
from gptally.decision.decider import (
    NO_ANSWER_FALLBACK,
    ContextRulesDecider,
    Decider,
    DecisionOutcome,
)
from gptally.decision.decision import CAUTION_ORDER, Decision, TaskAction
from gptally.decision.engine import CompiledPolicy, PolicyVerdict
from gptally.decision.evaluate import (
    BUILTIN_SUITES,
    ConditionReport,
    EvaluationReport,
    Suite,
    SuiteEntry,
    SuiteReport,
    evaluate_decider,
    load_suite,
)
from gptally.decision.llm_compiler import compile_condition_with_llm
from gptally.decision.llm_decider import LLMDecider, parse_decision, render_prompt3
from gptally.decision.metrics import accuracy, balanced_accuracy
from gptally.decision.policy import Condition, Policy, Prohibition, Rule, policy_json_schema
from gptally.decision.policy_decider import PolicyDecider
from gptally.decision.reference import (
    ReferenceCondition,
    ReferenceError,
    parse_reference,
    reference_labels,
)
from gptally.decision.states import DecisionState, decision_states

__all__ = [
    "BUILTIN_SUITES",
    "CAUTION_ORDER",
    "MAX_WAIT_S",
    "NO_ANSWER_FALLBACK",
    "REDECIDE_AFTER_S",
    "WAIT_DISTANCE_M",
    "Block",
    "CompileResult",
    "CompiledPolicy",
    "Condition",
    "ConditionReport",
    "ContextRulesDecider",
    "CycleEvent",
    "Decider",
    "Decision",
    "DecisionContext",
    "DecisionCycle",
    "DecisionOutcome",
    "DecisionState",
    "EvaluationReport",
    "Finding",
    "FindingKind",
    "LLMDecider",
    "Policy",
    "PolicyDecider",
    "PolicyVerdict",
    "Prohibition",
    "ReferenceCondition",
    "ReferenceError",
    "Rule",
    "Suite",
    "SuiteEntry",
    "SuiteReport",
    "TaskAction",
    "Vec3",
    "accuracy",
    "balanced_accuracy",
    "blocks_from_positions",
    "check_policy",
    "compile_condition",
    "compile_condition_with_llm",
    "context_rule_decision",
    "decide_by_context",
    "decision_states",
    "evaluate_decider",
    "load_suite",
    "parse_decision",
    "parse_reference",
    "policy_json_schema",
    "reference_labels",
    "render_prompt3",
    "should_redecide",
]
