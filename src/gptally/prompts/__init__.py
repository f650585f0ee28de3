"""The thesis's prompts as versioned templates rendered from typed state.

Prompts 1-6 of the appendix (router, GPT_f, decision, modified withdrawal, full-LLM
withdrawal, objective choice), version ``thesis-1``, and gptally's prompts for the
structured mode of the spatial intents (``withdraw_intent``, ``object_intent``, version
``gptally-1``), all in the registry :data:`PROMPTS`:

>>> from gptally.prompts import PROMPTS
>>> PROMPTS["gpt_factor"].key
'gpt_factor@thesis-1'
"""

from gptally.prompts.base import PromptRegistry, PromptTemplate
from gptally.prompts.format import format_distance, format_duration, format_number, format_point
from gptally.prompts.intents import (
    OBJECT_INTENT,
    WITHDRAW_INTENT,
    render_object_intent,
    render_withdraw_intent,
)
from gptally.prompts.thesis import (
    BASE_POSITION,
    DECISION,
    FULL_WITHDRAWAL,
    GPT_FACTOR,
    MODIFIED_WITHDRAWAL,
    OBJECTIVE,
    PROMPTS,
    ROUTER,
    STACK_POSITION,
    THESIS_VERSION,
    USER_POSITION,
    render_decision,
    render_full_withdrawal,
    render_gpt_factor,
    render_modified_withdrawal,
    render_objective,
    render_router,
)

__all__ = [
    "BASE_POSITION",
    "DECISION",
    "FULL_WITHDRAWAL",
    "GPT_FACTOR",
    "MODIFIED_WITHDRAWAL",
    "OBJECTIVE",
    "OBJECT_INTENT",
    "PROMPTS",
    "ROUTER",
    "STACK_POSITION",
    "THESIS_VERSION",
    "USER_POSITION",
    "WITHDRAW_INTENT",
    "PromptRegistry",
    "PromptTemplate",
    "format_distance",
    "format_duration",
    "format_number",
    "format_point",
    "render_decision",
    "render_full_withdrawal",
    "render_gpt_factor",
    "render_modified_withdrawal",
    "render_object_intent",
    "render_objective",
    "render_router",
    "render_withdraw_intent",
]
