"""A versioned prompt template and the registry of all prompts.

A :class:`PromptTemplate` names a prompt, gives it a version string and a render function
that turns typed state into chat messages. Evaluations record ``template.key``
(``"name@version"``) so that a result always says which prompt produced it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from gptally.errors import ConfigError
from gptally.llm.base import ChatMessage

__all__ = ["PromptRegistry", "PromptTemplate"]


@dataclass(frozen=True)
class PromptTemplate:
    """One prompt of the thesis (or of gptally), rendered from typed arguments.

    Attributes:
        name: short stable name, e.g. ``"gpt_factor"``.
        version: version string, e.g. ``"thesis-1"`` (the text printed in the thesis).
        source: where the text comes from, e.g. ``"Appendix 8.2, Prompt 2"``.
        render: the render function; its keyword arguments are documented on it.
    """

    name: str
    version: str
    source: str
    render: Callable[..., list[ChatMessage]]

    @property
    def key(self) -> str:
        """``"name@version"``, the identifier recorded by evaluations."""
        return f"{self.name}@{self.version}"

    def __call__(self, *args: Any, **kwargs: Any) -> list[ChatMessage]:
        """Render the prompt (same as :attr:`render`)."""
        return self.render(*args, **kwargs)


class PromptRegistry(Mapping[str, PromptTemplate]):
    """Prompt templates by name (the current version) and by ``name@version``."""

    def __init__(self) -> None:
        self._by_key: dict[str, PromptTemplate] = {}
        self._current: dict[str, PromptTemplate] = {}

    def register(self, template: PromptTemplate) -> PromptTemplate:
        """Add ``template``; it becomes the current version of its name.

        Raises:
            ConfigError: the same ``name@version`` is already registered.
        """
        if template.key in self._by_key:
            raise ConfigError(f"prompt {template.key} is already registered")
        self._by_key[template.key] = template
        self._current[template.name] = template
        return template

    def get(self, name: str, default: Any = None) -> Any:
        try:
            return self[name]
        except KeyError:
            return default

    def __getitem__(self, name: str) -> PromptTemplate:
        """Look up ``"name"`` (current version) or ``"name@version"``."""
        if "@" in name:
            return self._by_key[name]
        return self._current[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._current)

    def __len__(self) -> int:
        return len(self._current)

    def versions(self) -> dict[str, str]:
        """The current version of every prompt, by name."""
        return {name: template.version for name, template in self._current.items()}

    def keys_with_versions(self) -> list[str]:
        """Every registered ``name@version``."""
        return sorted(self._by_key)
