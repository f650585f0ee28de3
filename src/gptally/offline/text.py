"""Word tokens for the offline interpreter (internal).

Lower-cases, expands English contractions ("don't" -> "do not", "I'm" -> "i am"), splits
into word and number tokens, and marks clause boundaries (punctuation and contrastive
conjunctions) with :data:`BOUNDARY` so that negation and intensifiers do not reach across
clauses.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

__all__ = ["BOUNDARY", "MAX_CHARS", "PhraseTable", "normalise", "tokenize", "tokenize_normal"]

#: Token that separates clauses.
BOUNDARY = "|"
#: Only the first characters of an utterance are read (a 5 s transcript is far shorter).
MAX_CHARS = 2_000

_APOSTROPHES = str.maketrans({"\u2019": "'", "\u2018": "'", "`": "'", "\u00b4": "'"})
_NOT_STEMS = {"ca": "can", "wo": "will", "ai": "am", "can": "can"}
_SUFFIXES = {"m": " am", "re": " are", "ll": " will", "ve": " have", "d": " would", "s": " s"}
_CONTRACTION = re.compile(
    r"\b(ca|wo|ai|do|does|did|is|are|was|were|have|has|had|could|would|should|must|need)"
    r"n'?t\b|\b(can)not\b|n't\b|'(m|re|ll|ve|d|s)\b|\b(im)\b"
)


def _expand(match: re.Match[str]) -> str:
    stem = match.group(1) or match.group(2)
    suffix, im = match.group(3), match.group(4)
    if stem is not None:
        if stem in _NOT_STEMS:
            return f"{_NOT_STEMS[stem]} not"
        return f"{stem} not"
    if suffix is not None:
        return _SUFFIXES[suffix]
    if im is not None:
        return "i am"
    return " not"


_TOKEN = re.compile(r"[^\W\d_]+|\d+(?:\.\d+)?|[.,;:!?()]")
_BOUNDARY_WORDS = frozenset({"but", "however", "although", "though", "yet", "whereas"})


def normalise(text: str) -> str:
    """Lower-case ``text`` and expand contractions (first :data:`MAX_CHARS` characters)."""
    text = text[:MAX_CHARS].lower().translate(_APOSTROPHES)
    return _CONTRACTION.sub(_expand, text) if ("'" in text or "t" in text or "im" in text) else text


def tokenize(text: str) -> list[str]:
    """Word/number tokens of ``text`` with clause boundaries as :data:`BOUNDARY`."""
    return tokenize_normal(normalise(text))


def tokenize_normal(normal: str) -> list[str]:
    """:func:`tokenize` for a text already passed through :func:`normalise`."""
    tokens: list[str] = []
    for token in _TOKEN.findall(normal):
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
