"""Reference evaluator of the canonical condition grammar (labels for the 24 states).

Independent of the offline compiler on purpose (a separate, strict parser), so that a
decider's balanced accuracy is measured against the meaning of the condition, not against
gptally's own reading of it. It accepts only the canonical grammar of Appendix 8.3 and
Section 4.4.2 (case and spacing free, LaTeX ``$``/``\\text{}`` ignored)::

    condition := sentence { sentence }
    sentence  := "always" D "when" C { "and always" D "when" C }
               | "when" C { ("with" | "and") C } "," ["always"] D
               | "otherwise" ["always"] D
               | "never" D
    D         := "wait" | "withdraw" | "change objective"
    C         := "picking" | "placing"
               | "there are" N "blocks left on the table ready to be picked up"
               | N "block" ["s"] "left"
               | ["the"] "distance between the end effector of the robot and the current
                 objective is" B | ["the"] "distance with the objective is" B
    B         := "< 0.2m" | "0.2m < x < 0.4m" | "> 0.4m"      (the bands of Section 4.4)

Sentences end with "." (a "," before "never"/"otherwise" also ends one, as in Table 8.1).
A reference must be unambiguous: a state matched by rules with different decisions, a state
no rule or default covers, or a label that a "never" forbids raises
:class:`ReferenceError`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from gptally.decision.decision import Decision, TaskAction
from gptally.decision.states import DecisionState, band_of
from gptally.errors import ConfigError

__all__ = ["ReferenceCondition", "ReferenceError", "parse_reference", "reference_labels"]


class ReferenceError(ConfigError):
    """A reference condition is not in the canonical grammar, or is ambiguous."""


_D = r"(wait|withdraw|change objective)"
_BANDS = {"<0.2": 1, "0.2<x<0.4": 2, ">0.4": 3}


@dataclass(frozen=True)
class _Test:
    action: TaskAction | None = None
    band: int | None = None
    blocks: int | None = None

    def holds(self, action: TaskAction, band: int, blocks: int) -> bool:
        return (
            (self.action is None or self.action is action)
            and (self.band is None or self.band == band)
            and (self.blocks is None or self.blocks == blocks)
        )


@dataclass(frozen=True)
class ReferenceCondition:
    """A parsed canonical condition: rules (conjunctions of tests), default, prohibitions."""

    text: str
    rules: tuple[tuple[Decision, tuple[_Test, ...]], ...]
    default: Decision | None
    never: frozenset[Decision]

    def label(self, action: TaskAction, band: int, blocks_left: int) -> Decision:
        """The decision the condition demands in a state.

        Raises:
            ReferenceError: the state is contradictory, uncovered, or its label forbidden.
        """
        hits = {
            d for d, tests in self.rules if all(t.holds(action, band, blocks_left) for t in tests)
        }
        if len(hits) > 1:
            raise ReferenceError(f"reference {self.text!r} is contradictory in a state")
        label = hits.pop() if hits else self.default
        if label is None:
            raise ReferenceError(f"reference {self.text!r} does not cover a state")
        if label in self.never:
            raise ReferenceError(f"reference {self.text!r} demands a forbidden decision")
        return label


def _decision(word: str) -> Decision:
    return {"wait": Decision.WAIT, "withdraw": Decision.WITHDRAW}.get(
        word, Decision.CHANGE_OBJECTIVE
    )


def _normalise(text: str) -> str:
    t = text.lower()
    t = re.sub(r"\\text\{([^}]*)\}", r"\1", t).replace("$", " ").replace("\\", " ")
    t = t.replace("end-effector", "end effector")
    t = re.sub(r"(\d)\s+m\b", r"\1m", t)
    t = re.sub(r"\s*<\s*", " < ", t)
    t = re.sub(r"\s*>\s*", " > ", t)
    t = re.sub(r"\s+", " ", t)
    t = re.sub(
        r"(?:the )?distance (?:between the end effector of the robot and the current objective"
        r"|with the objective) is",
        "distance_to_objective is",
        t,
    )
    return t.strip()


def _cond(text: str, whole: str) -> _Test:
    c = text.strip()
    if c in ("picking", "placing"):
        return _Test(action=TaskAction(c))
    m = re.fullmatch(
        r"(?:there are )?(\d+) blocks? left(?: on the table ready to be picked up)?", c
    )
    if m:
        return _Test(blocks=int(m.group(1)))
    m = re.fullmatch(r"distance_to_objective is (.+)", c)
    if m:
        band = m.group(1).replace(" ", "").replace("m", "")
        if band in _BANDS:
            return _Test(band=_BANDS[band])
    raise ReferenceError(f"not a canonical condition: {c!r} in {whole!r}")


def parse_reference(text: str) -> ReferenceCondition:
    """Parse a condition in the canonical grammar.

    Raises:
        ReferenceError: the text is not in the canonical grammar.
    """
    t = _normalise(text)
    t = re.sub(r",\s*(never|otherwise)\b", r". \1", t)
    sentences = [s.strip(" ,") for s in re.split(r"(?<!\d)\.(?!\d)", t) if s.strip(" ,")]
    if not sentences:
        raise ReferenceError("empty reference condition")
    rules: list[tuple[Decision, tuple[_Test, ...]]] = []
    default: Decision | None = None
    never: set[Decision] = set()
    for s in sentences:
        if m := re.fullmatch(rf"never {_D}", s):
            never.add(_decision(m.group(1)))
        elif m := re.fullmatch(rf"otherwise(?: always)? {_D}", s):
            if default is not None:
                raise ReferenceError(f"two defaults in {text!r}")
            default = _decision(m.group(1))
        elif s.startswith("always "):
            for part in re.split(r" and (?=always )", s):
                m = re.fullmatch(rf"always {_D} when (.+)", part)
                if not m:
                    raise ReferenceError(f"not a canonical rule: {part!r}")
                tests = tuple(_cond(c, text) for c in re.split(r" (?:and|with) ", m.group(2)))
                rules.append((_decision(m.group(1)), tests))
        elif m := re.fullmatch(rf"when (.+), (?:always )?{_D}", s):
            tests = tuple(_cond(c, text) for c in re.split(r" (?:and|with) ", m.group(1)))
            rules.append((_decision(m.group(2)), tests))
        else:
            raise ReferenceError(f"not a canonical sentence: {s!r}")
    return ReferenceCondition(text, tuple(rules), default, frozenset(never))


def reference_labels(reference: str, states: Sequence[DecisionState]) -> tuple[Decision, ...]:
    """Label ``states`` with the decision the canonical condition ``reference`` demands.

    Raises:
        ReferenceError: not canonical, or ambiguous in one of the states.
    """
    parsed = parse_reference(reference)
    return tuple(
        parsed.label(s.action, band_of(s.context.distance_to_objective_m), s.blocks_left)
        for s in states
    )
