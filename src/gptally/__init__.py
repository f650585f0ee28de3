"""gptally: a safety-oriented SDK for human-robot collaboration driven by language models.

An implementation of GPTAlly (Eq. 3.1 of the thesis): a Safety Index reshaped by what the
person says (f), a decision when the arm is stopped (g), trajectory shaping (h), and a
constraint module that keeps everything a language model says from making the arm unsafe.

Heavy submodules are imported lazily, so ``import gptally`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

from gptally.errors import GptallyError

__version__ = "0.1.0"

# public name -> module that defines it (imported on first access)
_LAZY = {
    "danger_score": "gptally.safety_index",
    "speed_scale": "gptally.safety_index",
    "SafetyIndexParams": "gptally.safety_index",
    "estimate_gpt_factor": "gptally.language",
    "route": "gptally.language",
    "GPTally": "gptally.system",
    "simulate": "gptally.sim",
    "UR5e": "gptally.robot",
    "SimulatedArm": "gptally.robot",
    "SpeedGovernor": "gptally.ssm",
}

__all__ = ["GptallyError", "__version__", *sorted(_LAZY)]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'gptally' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(__all__)
