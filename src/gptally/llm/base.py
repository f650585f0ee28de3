"""The contract every language-model backend implements.

A backend has one request method, :meth:`LLM.complete` (and its ``async`` twin
:meth:`LLM.acomplete`): chat messages in, a small :class:`LLMResponse` record out.
Anything a model returns is untrusted text; parsing and validation happen elsewhere
(``gptally.parsing``, ``gptally.intents``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

__all__ = ["LLM", "ChatMessage", "LLMResponse", "StructuredOutput"]

Role = Literal["system", "user", "assistant"]


@dataclass(frozen=True)
class ChatMessage:
    """One chat message.

    Attributes:
        role: ``"system"``, ``"user"`` or ``"assistant"``.
        content: the message text.
    """

    role: Role
    content: str


@dataclass(frozen=True)
class StructuredOutput:
    """Request a JSON answer that follows a JSON schema (OpenAI ``response_format``).

    Attributes:
        name: schema name sent to the server.
        schema: the JSON schema of the expected answer.
        strict: ask the server to enforce the schema exactly.
    """

    name: str
    schema: Mapping[str, Any]
    strict: bool = True


@dataclass(frozen=True)
class LLMResponse:
    """What a backend returns for one request.

    Attributes:
        text: the raw answer text (untrusted).
        model: the model name the server reported (or the configured one).
        prompt_tokens: tokens in the prompt, when the server reports them.
        completion_tokens: tokens in the answer, when the server reports them.
        latency_s: wall time of the request, retries included [s].
        raw: the decoded response body, for logging and debugging.
    """

    text: str
    model: str
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    latency_s: float = 0.0
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def total_tokens(self) -> int | None:
        """Prompt plus completion tokens, or ``None`` when either is unknown."""
        if self.prompt_tokens is None or self.completion_tokens is None:
            return None
        return self.prompt_tokens + self.completion_tokens


@runtime_checkable
class LLM(Protocol):
    """A chat language model.

    Implementations raise only :class:`gptally.errors.LLMError` subclasses.
    """

    @property
    def name(self) -> str:
        """A short human-readable name, e.g. ``"openai:gpt-4o"``."""
        ...

    def complete(
        self,
        messages: Sequence[ChatMessage],
        *,
        structured: StructuredOutput | None = None,
    ) -> LLMResponse:
        """Answer one chat request (blocking)."""
        ...

    async def acomplete(
        self,
        messages: Sequence[ChatMessage],
        *,
        structured: StructuredOutput | None = None,
    ) -> LLMResponse:
        """Answer one chat request (asyncio)."""
        ...
