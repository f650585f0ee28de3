"""Which model an evaluation asks, when the ``--llm`` SPEC itself may be wrong.

An evaluation must not stop half-way because of its model: a replay transcript that lacks
an answer, a server that fails mid-run, or a SPEC that names no backend at all are all
*no answer* for the requests concerned, and the run goes on (the CLI exits non-zero only
with ``--strict``). :func:`resolve_llm` therefore never raises for a bad SPEC: it returns
an :class:`UnavailableLLM` that fails every request with the reason, and the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from gptally.errors import GptallyError, LLMError
from gptally.llm.base import LLM, ChatMessage, LLMResponse, StructuredOutput

__all__ = ["ResolvedLLM", "UnavailableLLM", "UnavailableLLMError", "llm_label", "resolve_llm"]


class UnavailableLLMError(LLMError):
    """The ``--llm`` SPEC could not be turned into a backend."""


class UnavailableLLM:
    """A backend that fails every request (implements :class:`~gptally.llm.LLM`).

    Args:
        spec: the SPEC that could not be resolved.
        reason: why (the resolution error).
    """

    def __init__(self, spec: str, reason: str) -> None:
        self.spec = spec
        self.reason = reason

    @property
    def name(self) -> str:
        """``"unavailable:SPEC"``."""
        return f"unavailable:{self.spec}"

    def complete(
        self, messages: Sequence[ChatMessage], *, structured: StructuredOutput | None = None
    ) -> LLMResponse:
        """Raise :class:`UnavailableLLMError`."""
        raise UnavailableLLMError(f"--llm {self.spec!r} is unavailable: {self.reason}")

    async def acomplete(
        self, messages: Sequence[ChatMessage], *, structured: StructuredOutput | None = None
    ) -> LLMResponse:
        """Raise :class:`UnavailableLLMError`."""
        return self.complete(messages, structured=structured)


@dataclass(frozen=True)
class ResolvedLLM:
    """The backend of a SPEC.

    Attributes:
        spec: the SPEC as given (``"offline"``, ``"replay:thesis"``, ...).
        llm: the backend; None for the offline interpreter.
        error: why the SPEC could not be resolved ("" when it could); ``llm`` is then an
            :class:`UnavailableLLM`.
    """

    spec: str
    llm: LLM | None
    error: str = ""

    @property
    def ok(self) -> bool:
        """True when the SPEC named a usable backend (or offline)."""
        return not self.error


def resolve_llm(
    spec: str | None, *, base_url: str | None = None, timeout_s: float | None = None
) -> ResolvedLLM:
    """The backend a ``--llm`` SPEC names, or an :class:`UnavailableLLM` (never raises).

    Args:
        spec: ``offline`` (or None), ``openai:MODEL``, ``replay:FILE``, ``local:PATH``, or a
            kind registered with :func:`gptally.llm.register_llm_spec`.
        base_url: server URL for ``openai:``.
        timeout_s: per-attempt timeout for ``openai:`` [s].
    """
    from gptally.llm.spec import OFFLINE, llm_from_spec

    text = OFFLINE if spec is None else str(spec)
    try:
        return ResolvedLLM(text, llm_from_spec(text, base_url=base_url, timeout_s=timeout_s))
    except GptallyError as error:
        reason = str(error)
        return ResolvedLLM(text, UnavailableLLM(text, reason), reason)


def llm_label(llm: LLM | None) -> str:
    """A short name for reports: ``"offline"`` or the backend's name."""
    if llm is None:
        return "offline"
    try:
        return str(llm.name)
    except Exception:  # a backend's name property must not break a report
        return type(llm).__name__
