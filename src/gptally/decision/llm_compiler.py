"""Compile a condition with a language model in structured mode (JSON schema of ``Policy``).

The model is asked once per condition, with :func:`~gptally.decision.policy.policy_json_schema`
as the ``response_format``. Its answer is untrusted: anything that is not valid JSON of a
valid :class:`~gptally.decision.policy.Policy` -- and any backend failure -- is *no policy*
(``understood=False``, source ``"llm"``), and the PolicyDecider then decides with the
no-condition context rules. A valid policy is checked statically like an offline one.
"""

from __future__ import annotations

import json

from pydantic import ValidationError

from gptally.decision.analysis import Finding, check_policy
from gptally.decision.compiler import CompileResult
from gptally.decision.policy import Policy, policy_json_schema
from gptally.llm.base import LLM, ChatMessage, StructuredOutput

__all__ = ["COMPILE_PROMPT_VERSION", "compile_condition_with_llm", "compile_messages"]

#: Version of the compile prompt below (gptally's own; the thesis has none).
COMPILE_PROMPT_VERSION = "gptally-policy-compile/1"

_SYSTEM = """You translate a user's instructions for a collaborative robot arm into rules.
The arm stops when it is too close to its human collaborator. It then chooses one of three
decisions: "wait" (stay still), "withdraw" (move to a safe intermediate point and try again),
"change_objective" (go for another block). The state when it stops is: the action
("picking" or "placing"), the distance between the end effector and the current objective
[m], the number of blocks left on the table besides the current one, and the time stopped [s].

Return JSON following the schema:
- rules: each rule has "decision", "when" (a condition) and optionally "unless" (a condition).
  A condition holds when every non-null field holds: action; distance in
  [distance_min_m, distance_max_m); blocks left in [blocks_left_min, blocks_left_max];
  time stopped in [time_min_s, time_max_s). Null fields test nothing.
- default: the decision where no rule applies ("Otherwise ..."), or null if not said.
- forbidden: decisions the user forbids ("Never ..."), each with a condition (empty = always).
- priority: the user's preference order if they state one, else null.
Copy the user's words for each rule into "clause". Do not invent rules the user did not say.
"""


def compile_messages(text: str) -> list[ChatMessage]:
    """The chat messages sent to compile ``text``."""
    return [ChatMessage("system", _SYSTEM), ChatMessage("user", text)]


def _extract_json(text: str) -> str:
    stripped = text.strip()
    if stripped.startswith("```"):
        stripped = stripped.strip("`")
        if stripped.startswith("json"):
            stripped = stripped[4:]
    return stripped.strip()


def compile_condition_with_llm(text: str, llm: LLM) -> CompileResult:
    """Compile ``text`` with ``llm`` in structured mode; never raises for a string.

    Returns:
        The validated policy (``source_text`` set to ``text``) with its static findings, or
        an empty policy with ``understood=False`` and a ``not_understood`` finding saying
        why (backend failure, invalid JSON, schema violation).
    """
    if not text.strip():
        return CompileResult(Policy(source_text=text), (), True, "none")
    structured = StructuredOutput("policy", policy_json_schema(), strict=True)
    try:
        response = llm.complete(compile_messages(text), structured=structured)
        payload = json.loads(_extract_json(response.text))
        if not isinstance(payload, dict):
            raise ValueError("the answer is not a JSON object")
        payload["source_text"] = text
        policy = Policy.model_validate(payload)
    except (ValidationError, ValueError, TypeError, RecursionError) as error:
        reason = f"the model's policy was invalid: {str(error).splitlines()[0][:200]}"
        return _failed(text, reason)
    except Exception as error:  # backend failure
        return _failed(text, f"the model could not be asked: {type(error).__name__}")
    return CompileResult(policy, check_policy(policy), True, "llm")


def _failed(text: str, reason: str) -> CompileResult:
    finding = Finding(
        "not_understood",
        f"I could not turn your condition into rules ({reason}). I will decide as without a "
        "condition until you rephrase it.",
        (text[:200],),
    )
    return CompileResult(Policy(source_text=text), (finding,), False, "llm")
