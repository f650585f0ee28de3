"""02 -- Estimate GPT_f from what the user says, offline (Prompt 2's task, Eq. 3.4).

With ``llm=None`` the deterministic offline interpreter answers: no model, no network.
``route`` says which module an utterance is for (Prompt 1's five topics), and the
detailed form explains where the value came from.
Run: ``python examples/02_gpt_factor_offline.py``.
"""

from __future__ import annotations

from gptally import estimate_gpt_factor, route
from gptally.language import estimate_gpt_factor_detailed

utterances = [
    "I feel very confident, give me everything you have",
    "I feel normal around robots",
    "I am very afraid of robots, I don't want it to move",
    "Take a block close to me",
]
for text in utterances:
    print(f"{text!r}: route={route(text)}, GPT_f={estimate_gpt_factor(text):.2f}")

detail = estimate_gpt_factor_detailed("I am easily anxious")
print(f"\nGPT_f {detail.gpt_factor:.2f} from {detail.source}: {detail.reason}")
