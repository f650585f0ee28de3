"""Language-model backends behind one protocol (:class:`LLM`)."""

from gptally.llm.base import LLM, ChatMessage, LLMResponse, StructuredOutput

__all__ = ["LLM", "ChatMessage", "LLMResponse", "StructuredOutput"]
