"""Word tokens for the offline interpreter (internal).

Lower-cases, expands English contractions ("don't" -> "do not", "I'm" -> "i am"), splits
into word and number tokens, and marks clause boundaries (punctuation and contrastive
conjunctions) with :data:`BOUNDARY` so that negation and intensifiers do not reach across
clauses.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

__all__ = ["BOUNDARY", "MAX_CHARS", "PhraseTable", "normalise", "tokenize"]

#: Token that separates clauses.
BOUNDARY = "|"
#: Only the first characters of an utterance are read (a 5 s transcript is far shorter).
MAX_CHARS = 2_000

_APOSTROPHES = str.maketrans({"\u2019": "'", "\u2018": "'", "`": "'", "\u00b4": "'"})
_CONTRACTIONS = (
    (re.compile(r"\bcan'?t\b"), "can not"),
    (re.compile(r"\bwon'?t\b"), "will not"),
    (re.compile(r"\bain'?t\b"), "am not"),
    (
        re.compile(
            r"\b(do|does|did|is|are|was|were|have|has|had|could|would|should|must|need)n'?t\b"
        ),
        r"\1 not",
    ),
    (re.compile(r"n't\b"), " not"),
    (re.compile(r"'m\b"), " am"),
    (re.compile(r"'re\b"), " are"),
    (re.compile(r"'ll\b"), " will"),
    (re.compile(r"'ve\b"), " have"),
    (re.compile(r"'d\b"), " would"),
    (re.compile(r"'s\b"), " s"),
    (re.compile(r"\bim\b"), "i am"),
)
_TOKEN = re.compile(r"[^\W\d_]+|\d+(?:\.\d+)?|[.,;:!?()]")
_BOUNDARY_WORDS = frozenset({"but", "however", "although", "though", "yet", "whereas"})


def normalise(text: str) -> str:
    """Lower-case ``text`` and expand contractions (first :data:`MAX_CHARS` characters)."""
    text = text[:MAX_CHARS].lower().translate(_APOSTROPHES)
    for pattern, replacement in _CONTRACTIONS:
        text = pattern.sub(replacement, text)
    return text


def tokenize(text: str) -> list[str]:
    """Word/number tokens of ``text`` with clause boundaries as :data:`BOUNDARY`."""
    tokens: list[str] = []
    for token in _TOKEN.findall(normalise(text)):
        if token in _BOUNDARY_WORDS or not (token[0].isalnum()):
            if tokens and tokens[-1] != BOUNDARY:
                tokens.append(BOUNDARY)
        else:
            tokens.append(token)
    return tokens


class PhraseTable:
    """Multi-word phrases matched greedily (longest first) on a token list."""

    def __init__(self, phrases: Iterable[str]) -> None:
        self._by_first: dict[str, list[tuple[str, ...]]] = {}
        for phrase in phrases:
            words = tuple(phrase.split())
            self._by_first.setdefault(words[0], []).append(words)
        for options in self._by_first.values():
            options.sort(key=len, reverse=True)

    def match(self, tokens: Sequence[str], i: int) -> tuple[str, ...] | None:
        """The longest phrase starting at ``tokens[i]``, or ``None``."""
        for words in self._by_first.get(tokens[i], ()):
            if tuple(tokens[i : i + len(words)]) == words:
                return words
        return None
