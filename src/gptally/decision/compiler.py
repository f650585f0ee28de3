"""Offline compiler: a user's condition text -> :class:`~gptally.decision.policy.Policy`.

Deterministic, no model, no network: the baseline and the fallback of the LLM compiler, and
the embedded default. It reads the condition grammar of Appendix 8.3 ::

    Always X when C. Otherwise always Y. Never Z.
    Always X when C1 and always Y when C2. Never Z.
    When C1 with C2 and C3, X. Otherwise Y. Never Z.

and its paraphrases: synonyms of the three decisions ("stay put", "back off", "switch to
another block", ...), of the conditions ("while you are picking", "with 1 cube remaining",
"closer than 20 cm from your objective", "0.2m < x < 0.4m", "after 5 seconds"), any order
("X when C" / "when C, X" / "if C then X" / "X if C" / "X whenever C"), exceptions ("X
unless C", "X except when C"), defaults ("otherwise", "in all other cases", "else", "by
default"), prohibitions ("never", "don't ever", "do not", "refrain from", "avoid", "X is
forbidden") and a priority ("prefer X over Y", "if in doubt, X").

It never guesses: every word of every clause must be accounted for (a decision, a condition,
a connective, or a word of the filler lexicon). A clause with anything else -- a condition on
something the policy cannot express ("when the human is close"), two decisions at once
("wait or withdraw"), an unknown word -- makes the whole text *not understood*: the result
is a Policy with no rules and a ``not_understood`` finding naming the clause, so the caller
can say so and decide as without a condition. Vague but documented words ("close to the
objective" = below 0.2 m, Prompt 3's "very small"; "far from the objective" = 0.4 m or more,
Section 4.4's long band) are accepted with an ``interpreted`` finding.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from gptally.decision.analysis import Finding, check_policy
from gptally.decision.decision import Decision
from gptally.decision.policy import Condition, DecisionName, Policy, Prohibition, Rule

__all__ = ["MAX_CONDITION_CHARS", "CompileResult", "compile_condition"]

#: Longest condition text compiled [characters]; longer text is not understood.
MAX_CONDITION_CHARS = 2000


@dataclass(frozen=True)
class CompileResult:
    """The outcome of compiling a condition.

    Attributes:
        policy: the compiled policy (no rules when the text was not understood or empty).
        findings: what the system should tell the user (not understood, contradictions,
            forbidden demands, gaps, infeasible demands, interpretations).
        understood: False when some words could not be read; the policy is then empty.
        source: ``"offline"``, ``"llm"`` or ``"none"`` (no condition given).
    """

    policy: Policy
    findings: tuple[Finding, ...] = ()
    understood: bool = True
    source: str = "offline"

    def summary(self) -> str:
        """What the system can tell the user: its reading of the condition and the findings."""
        if not self.understood:
            return " ".join(f.message for f in self.findings)
        lines = [f"I will {self.policy.describe()}."]
        lines += [f.message for f in self.findings]
        return " ".join(lines)


# --------------------------------------------------------------------------- lexicon

_DECISION_PATTERNS: tuple[tuple[str, str], ...] = (
    (
        "c",
        r"(?:chang(?:e|es|ed|ing)|switch(?:es|ed|ing)?|swap(?:s|ping)?|alter(?:s|ing)?)"
        r"(?: (?:of|to|the|your|its|my|current|an?|another|other))*"
        r" (?:objectives?|targets?|goals?|blocks?|cubes?|box(?:es)?|objects?)"
        r"|(?:pick(?:ing)?|take|taking|grab(?:bing)?|go(?:ing)? for|choos(?:e|ing)|select(?:ing)?"
        r"|get(?:ting)?|mov(?:e|ing) (?:on )?to|head(?:ing)? for|aim(?:ing)? for"
        r"|go(?:ing)? after|look(?:ing)? for|try(?:ing)? for)(?: up)?"
        r" (?:an?other|a different|a new|some other|the other|other|another)"
        r" (?:block|cube|box|object|objective|target|goal|one)s?"
        r"|(?:a |an )?(?:new|different|other|another) (?:objective|target|goal)"
        r"|change of (?:objective|target|goal)",
    ),
    (
        "d",
        r"withdraw(?:s|ing|al|n)?|retreat(?:s|ing)?|back(?:ing)? (?:off|away|up)"
        r"|mov(?:e|ing) (?:back|away)"
        r"|step(?:ping)? back|retract(?:s|ing)?|pull(?:ing)? back"
        r"|(?:go(?:ing)?|mov(?:e|ing)) (?:back )?to (?:an?|the) (?:intermediate|safe|parking)"
        r" (?:location|position|point|spot)",
    ),
    (
        "w",
        r"wait(?:s|ing|ed)?|stay(?:s|ing)? (?:still|put|where (?:you are|it is))"
        r"|remain(?:s|ing)? (?:still|in place|where (?:you are|it is))"
        r"|hold(?:s|ing)? (?:still|on|(?:your |its )?position)|paus(?:e|es|ing)|stand(?:ing)? still"
        r"|keep(?:ing)? still|be patient|do nothing|stay(?:s|ing)?",
    ),
)

_DECISION_RE = re.compile("|".join(f"(?P<{k}>\\b(?:{p})\\b)" for k, p in _DECISION_PATTERNS))
_DECISION_OF = {"w": Decision.WAIT, "d": Decision.WITHDRAW, "c": Decision.CHANGE_OBJECTIVE}

_NUMBER_WORDS = {
    "no": 0,
    "zero": 0,
    "none": 0,
    "one": 1,
    "a single": 1,
    "one single": 1,
    "single": 1,
    "a": 1,
    "an": 1,
    "two": 2,
    "three": 3,
    "four": 4,
    "five": 5,
    "six": 6,
}
_NUM = r"\d+(?:\.\d+)?|\.\d+"
_COUNT = r"\d+|no|zero|one single|a single|single|one|two|three|four|five|six|an?"
_OBJECT = r"(?:blocks?|cubes?|box(?:es)?|objects?|objectives?|targets?|items?|pieces?)"

# comparison words -> "<" or ">"
_LESS = (
    r"<=|=<|<|less than|smaller than|lower than|shorter than|under|below|closer than|nearer than"
    r"|within|at most|no more than|not more than|up to|inferior to|fewer than|before"
)
_MORE = (
    r">=|=>|>|more than|greater than|larger than|bigger than|longer than|over|above|further than"
    r"|farther than|beyond|at least|no less than|not less than|exceeds|exceeding|superior to"
    r"|after|past"
)
_LEN_UNIT = r"(?:m|cm|mm|meters?|metres?|centimeters?|centimetres?|millimeters?|millimetres?)\b"
_TIME_UNIT = r"(?:s|sec|secs|seconds?)\b"
_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}

_HUMAN = re.compile(
    r"\b(?:human|user|person|people|me|my|i|hands?|arms?|body|head|collaborator|operator|worker|him|her|them)\b"
)
_DIST_SUBJECT = re.compile(r"\b(?:distance|objective|goal|target|destination)\b")


def _words(text: str) -> frozenset[str]:
    return frozenset(text.split())


_FILLER_WORDS = (
    "always consistently invariably systematically constantly each every time times at "
    "all please you your the robot robots it its should must need needs to have has be is "
    "are am do does shall will would can could may might just simply then also instead "
    "make sure and a an of with in on for that this there here what when whenever while if "
    "as long during case cases situations situation state states by any kind sort moment "
    "so now ok okay go going means mean i.e e.g yourself same under one them keep rather "
    "but up still"
)
# words that are filler only next to a condition of their kind ("the distance between the
# end effector of the robot and the current objective is < 0.2 m")
_CONTEXT_WORDS = {
    "distance": _words(
        "distance dist x d between end effector effectors arm gripper tool current currently "
        "objective goal target destination from away"
    ),
    "blocks": _words(
        "blocks block cubes cube boxes box objects object left remaining remain remains "
        "available table ready picked"
    ),
    "time": _words("stuck stopped immobilized blocked been being"),
}
_FILLER = frozenset(_FILLER_WORDS.split())


def _unit_scale(unit: str | None) -> float:
    if not unit:
        return 1.0
    u = unit.lower()
    if u.startswith("cent") or u == "cm":
        return 0.01
    if u.startswith("mill") or u == "mm":
        return 0.001
    return 1.0


# --------------------------------------------------------------------------- normalisation


def _normalise(text: str) -> str:
    t = text.lower()
    t = (
        t.replace("\u2019", "'")
        .replace("\u2018", "'")
        .replace("\u201c", '"')
        .replace("\u201d", '"')
    )
    t = t.replace("\u2264", "<=").replace("\u2265", ">=").replace("&lt;", "<").replace("&gt;", ">")
    t = t.replace("\u2013", "-").replace("\u2014", "-")
    t = re.sub(r"\\text\{([^}]*)\}", r"\1", t)
    t = re.sub(r"\\(?:mathrm|textrm|mathit)\{([^}]*)\}", r"\1", t)
    t = re.sub(r"\\(?:lt)\b", "<", t)
    t = re.sub(r"\\(?:gt)\b", ">", t)
    t = re.sub(r"\\le(?:q)?\b", "<=", t)
    t = re.sub(r"\\ge(?:q)?\b", ">=", t)
    t = t.replace("$", " ").replace("\\,", " ").replace("\\", " ").replace("*", " ")
    t = t.replace("end-effector", "end effector").replace("pick-up", "pick up")
    t = re.sub(r"\b(you|we|they)'re\b", r"\1 are", t)
    t = re.sub(r"\b(it|that|there|what)'s\b", r"\1 is", t)
    t = re.sub(r"\b(you|we|they|i)'ll\b", r"\1 will", t)
    # "be patient and wait" is one decision, not two
    t = re.sub(
        r"\b(?:be patient|stay still|stand still|hold still|keep still|stop) and wait\b", "wait", t
    )
    t = re.sub(r"\bwait (?:and|to) (?:be patient|stay still|hold still)\b", "wait", t)
    # "under no circumstances (should you) X" -> "never X"; "under any circumstances" is filler
    t = re.sub(
        r"\b(?:under no circumstances?|in no case|at no time|by no means)\b"
        r"(?:\s*,)?(?:\s+(?:should|must|shall|will|may|can|do)(?: you| it| the robot)?)?",
        " never ",
        t,
    )
    t = re.sub(r"\b(?:under any circumstances?|in any case|at any time|whatsoever|ever)\b", " ", t)
    # numbers glued to units: "0.2m" -> "0.2 m"; "20cm" -> "20 cm"
    t = re.sub(r"(\d)(m|cm|mm|s|sec|secs|seconds?|meters?|metres?)\b", r"\1 \2", t)
    # "withdrawing must never happen" -> "never withdrawing"
    t = re.sub(
        r"\b(" + "|".join(p for _, p in _DECISION_PATTERNS) + r")\b\s+(?:must|should|shall|may)\s+"
        r"never\s+(?:happen|occur|be done|be an option)\b",
        r" never \1",
        t,
    )
    # arrows: "withdraw -> never" = "never withdraw"; "picking -> wait" = "when picking, wait"
    t = re.sub(r"([^;.,>]+?)\s*(?:->|=>|\u2192)\s*never\b", r" never \1", t)
    t = re.sub(r"([^;.,>]+?)\s*(?:->|=>|\u2192)\s*", r" when \1, ", t)
    t = re.sub(r"\b(?:in the middle of|in the process of)\b", " ", t)
    t = re.sub(r"\b(?:is|are) what i (?:want|would like|expect)\b", " ", t)
    t = re.sub(r"\b(?:and )?(?:get|gets|got|become|becomes) (?:stuck|stopped|blocked)\b", " ", t)
    # "wait for 5 s, then withdraw" -> "wait for less than 5 s. withdraw after 5 s"
    t = re.sub(
        rf"\bwait (?:for )?(?:up to |at most )?(?P<n>{_NUM}) ?(?:s|sec|secs|seconds?)\b,?"
        r"\s*(?:and )?then,?\s*(?P<x>[^.;!?]*)",
        lambda m: f"wait for less than {m.group('n')} s. {m.group('x')} after {m.group('n')} s",
        t,
    )
    # negations of a decision -> the single marker "never"
    t = re.sub(
        r"\b(?:never ever|do not ever|don't ever|dont ever|do not|don't|dont|must not|mustn't"
        r"|should not|shouldn't|may not|cannot|can't|can not|are not allowed to|is not allowed to"
        r"|not allowed to|are forbidden to|refrain from|avoid|stop yourself from|no)\s+"
        r"(?=(?:ever\s+|at all\s+|again\s+)*(?:"
        + "|".join(p for _, p in _DECISION_PATTERNS)
        + r")\b)",
        " never ",
        t,
    )
    t = re.sub(r"\bnever\s+(?:ever|at all)\b", "never", t)
    t = re.sub(
        r"\bwithout\s+(?=(?:" + "|".join(p for _, p in _DECISION_PATTERNS) + r")\b)",
        " and never ",
        t,
    )
    t = re.sub(
        r"^\s*(?:i want you to|i would like you to|i'd like you to|i need you to|i ask you to"
        r"|please make sure to|make sure to|remember to|you should|you must|please)\s+",
        "",
        t,
    )
    t = re.sub(
        r"\b(?:and|,) to (?=(?:" + "|".join(p for _, p in _DECISION_PATTERNS) + r")\b)", " and ", t
    )
    # "X is forbidden / not allowed / prohibited" -> "never X"
    t = re.sub(
        r"\b(" + "|".join(p for _, p in _DECISION_PATTERNS) + r")\b\s+(?:is|are)\s+"
        r"(?:forbidden|prohibited|not allowed|not permitted|banned|not an option"
        r"|out of the question)",
        r" never \1",
        t,
    )
    t = re.sub(r"\bnot (?:be )?picking\b", "placing", t)
    t = re.sub(r"\bnot (?:be )?placing\b", "picking", t)
    return t


_SENTENCE_SPLIT = re.compile(r"(?<!\d)\.(?!\d)|\.(?=\s|$)|[;!?\n]")
_CONNECTOR = re.compile(r"\s*(?:,\s*(?:and|but)?|\band\b|\bbut\b|\bwhereas\b)\s*")


# --------------------------------------------------------------------------- clause parsing


class _NotUnderstoodError(Exception):
    def __init__(self, clause: str, reason: str) -> None:
        super().__init__(reason)
        self.clause = clause
        self.reason = reason


def _mask_decisions(segment: str) -> tuple[str, list[Decision]]:
    found: list[Decision] = []

    def repl(m: re.Match[str]) -> str:
        key = m.lastgroup or "w"
        found.append(_DECISION_OF[key])
        return f" \u27e8{key}\u27e9 "

    return _DECISION_RE.sub(repl, segment), found


def _split_segments(sentence: str) -> list[str]:
    """Split a sentence at connectors where both sides name a decision."""
    pieces: list[str] = []
    rest = sentence
    while True:
        split_at = None
        for m in _CONNECTOR.finditer(rest):
            left, right = rest[: m.start()], rest[m.end() :]
            if _DECISION_RE.search(left) and (
                _DECISION_RE.search(right) or re.search(r"\bnever\b", right)
            ):
                split_at = m
                break
        if split_at is None:
            pieces.append(rest)
            return [p for p in (x.strip(" ,") for x in pieces) if p]
        pieces.append(rest[: split_at.start()])
        rest = rest[split_at.end() :]


@dataclass
class _CondParse:
    condition: Condition
    interpreted: list[str]

    def allowed_words(self) -> frozenset[str]:
        """Extra filler words allowed next to the kinds of conditions parsed."""
        c = self.condition
        words: frozenset[str] = frozenset()
        if c.distance_min_m is not None or c.distance_max_m is not None:
            words |= _CONTEXT_WORDS["distance"]
        if c.blocks_left_min is not None or c.blocks_left_max is not None:
            words |= _CONTEXT_WORDS["blocks"]
        if c.time_min_s is not None or c.time_max_s is not None:
            words |= _CONTEXT_WORDS["time"]
        return words


def _parse_conditions(text: str, clause: str) -> tuple[str, _CondParse]:
    """Recognise the condition phrases of ``text``; return the text with them masked."""
    fields: dict[str, object] = {}
    interpreted: list[str] = []

    def put(name: str, value: object) -> None:
        if name in fields and fields[name] != value:
            raise _NotUnderstoodError(clause, f"two different values for {name}")
        fields[name] = value

    t = " " + text + " "

    # ---- time stopped: "after 5 seconds", "for more than 5 s", "less than 3 s"
    def time_repl(m: re.Match[str]) -> str:
        value = float(m.group("n"))
        comparator = (m.group("cmp") or "").strip()
        if re.fullmatch(_LESS, comparator):
            put("time_max_s", value)
        else:
            put("time_min_s", value)
        return " \u27e8t\u27e9 "

    t = re.sub(
        rf"(?:(?:you )?(?:have|has) been (?:stuck|stopped|waiting|immobilized|blocked) )?"
        rf"(?:(?:stuck|stopped|waiting|immobilized|blocked)\s+)?(?:for\s+)?"
        rf"(?P<cmp>{_LESS}|{_MORE})\s+(?P<n>{_NUM})\s*{_TIME_UNIT}"
        r"(?:\s+(?:of waiting|of being stuck))?",
        time_repl,
        t,
    )
    if re.search(rf"(?:{_NUM})\s*{_TIME_UNIT}", t):
        raise _NotUnderstoodError(clause, "a time without a comparison")

    # ---- blocks left: "there are 1 blocks left on the table ready to be picked up"
    def count_value(word: str) -> int:
        word = word.strip()
        return int(word) if word.isdigit() else _NUMBER_WORDS[word]

    def blocks_repl(m: re.Match[str]) -> str:
        n = count_value(m.group("n"))
        comparator = (m.group("cmp") or "").strip()
        post = (m.group("post") or "").strip()
        if post:
            if comparator:
                raise _NotUnderstoodError(clause, "two comparisons of the blocks left")
            comparator = "at least" if post == "or more" else "at most"
        if comparator in ("more than", "over", "greater than"):
            put("blocks_left_min", n + 1)
        elif comparator in ("at least", "no less than", "not less than"):
            put("blocks_left_min", n)
        elif comparator in ("fewer than", "less than"):
            if n == 0:
                raise _NotUnderstoodError(clause, "fewer than zero blocks")
            put("blocks_left_max", n - 1)
        elif comparator in ("at most", "no more than", "not more than", "up to"):
            put("blocks_left_max", n)
        else:
            put("blocks_left_min", n)
            put("blocks_left_max", n)
        return " \u27e8b\u27e9 "

    t = re.sub(
        rf"(?:there (?:are|is) |with |having |you have )?(?:still |only |exactly |just )?"
        rf"(?P<cmp>more than|over|greater than|at least|no less than|not less than|fewer than"
        rf"|less than|at most|no more than|not more than|up to)?\s*"
        rf"\b(?P<n>{_COUNT})(?P<post>\s+or (?:more|fewer|less))?"
        rf"\s+(?:other |more |remaining |additional |available )?{_OBJECT}"
        rf"(?:\s+(?:are |is )?(?:still\s+)?(?:left|remaining|remain|available|to pick(?: up)?))"
        rf"(?:\s+(?:on|in) the (?:table|workspace|board))?(?:\s+(?:ready )?to be picked(?: up)?)?",
        blocks_repl,
        t,
    )
    for phrase in (
        r"(?:the )?table is empty",
        r"nothing (?:is )?left(?: on the table)?",
        r"(?:there (?:are|is) |the table has )?no (?:other |more )?"
        r"(?:blocks?|cubes?|box(?:es)?|objects?)"
        r"(?: (?:are |is )?(?:left|remaining|available|on the table))?",
        r"(?:picking |taking )?the last (?:block|cube|box|object)",
    ):

        def zero(m: re.Match[str]) -> str:
            put("blocks_left_min", 0)
            put("blocks_left_max", 0)
            if m.group(0).startswith(("picking", "taking")):
                put("action", "picking")
            return " \u27e8b\u27e9 "

        t = re.sub(rf"\b{phrase}\b", zero, t)

    def some_repl(m: re.Match[str]) -> str:
        put("blocks_left_min", 1)
        return " \u27e8b\u27e9 "

    t = re.sub(
        r"\b(?:there (?:are|is) )?(?:still )?(?:other|more|another|remaining|some other) "
        r"(?:blocks?|cubes?|box(?:es)?|objects?) (?:are |is )?(?:still )?"
        r"(?:left|remaining|available|on the table|to pick(?: up)?)\b",
        some_repl,
        t,
    )

    # ---- distance to the objective
    dist_hits = 0

    def dist_put(low: float | None, high: float | None) -> None:
        nonlocal dist_hits
        dist_hits += 1
        if low is not None and low > 0:
            put("distance_min_m", low)
        if high is not None:
            put("distance_max_m", high)

    def range_repl(m: re.Match[str]) -> str:
        a = float(m.group("a")) * _unit_scale(m.group("ua") or m.group("ub"))
        b = float(m.group("b")) * _unit_scale(m.group("ub") or m.group("ua"))
        if not a < b:
            raise _NotUnderstoodError(clause, "an empty distance range")
        dist_put(a, b)
        return " \u27e8r\u27e9 "

    t = re.sub(
        rf"(?P<a>{_NUM})\s*(?P<ua>{_LEN_UNIT})?\s*<=?\s*(?:x|d|distance|dist)\s*<=?\s*"
        rf"(?P<b>{_NUM})\s*(?P<ub>{_LEN_UNIT})?",
        range_repl,
        t,
    )
    t = re.sub(
        rf"\b(?:is )?(?:between|from)\s+(?P<a>{_NUM})\s*(?P<ua>{_LEN_UNIT})?\s*(?:and|to|-)\s*"
        rf"(?P<b>{_NUM})\s*(?P<ub>{_LEN_UNIT})",
        range_repl,
        t,
    )

    def cmp_repl(m: re.Match[str]) -> str:
        value = float(m.group("n")) * _unit_scale(m.group("u"))
        comparator = m.group("cmp").strip()
        if re.fullmatch(_LESS, comparator):
            if value <= 0:
                raise _NotUnderstoodError(clause, "a distance below zero")
            dist_put(None, value)
        else:
            dist_put(value, None)
        return " \u27e8r\u27e9 "

    t = re.sub(
        rf"(?:(?:x|d|distance|dist)\s*)?(?P<cmp>{_LESS}|{_MORE})\s*(?P<n>{_NUM})\s*(?P<u>{_LEN_UNIT})"
        rf"(?:\s+(?:away|far|close))?",
        cmp_repl,
        t,
    )
    if re.search(rf"(?:{_NUM})\s*{_LEN_UNIT}", t):
        raise _NotUnderstoodError(clause, "a distance without a comparison")

    # vague distances (documented interpretations)
    def near_repl(m: re.Match[str]) -> str:
        dist_put(None, 0.2)
        interpreted.append(
            f"\u201c{m.group(0).strip()}\u201d read as a distance below 0.2 m (Prompt 3)"
        )
        return " \u27e8r\u27e9 "

    def far_repl(m: re.Match[str]) -> str:
        dist_put(0.4, None)
        interpreted.append(
            f"\u201c{m.group(0).strip()}\u201d read as a distance of 0.4 m or more (Section 4.4)"
        )
        return " \u27e8r\u27e9 "

    obj = r"(?:the |your |its )?(?:current )?(?:objective|goal|target|destination)"
    t = re.sub(rf"\b(?:very |really )?(?:close|near)(?: to)? {obj}", near_repl, t)
    t = re.sub(rf"\b(?:very |really )?far (?:away )?from {obj}", far_repl, t)

    if dist_hits:
        if _HUMAN.search(t):
            raise _NotUnderstoodError(clause, "a distance to the person (not in a policy)")
        if not _DIST_SUBJECT.search(text):
            raise _NotUnderstoodError(clause, "a distance without saying to what")

    # ---- action flag
    def picking_repl(m: re.Match[str]) -> str:
        put("action", "picking")
        return " \u27e8a\u27e9 "

    def placing_repl(m: re.Match[str]) -> str:
        put("action", "placing")
        return " \u27e8a\u27e9 "

    tail = (
        r"(?: (?:up )?(?:an? |the |one |some )?(?:block|cube|box|object|objective)s?)?"
        r"(?: them| it| one)?(?: phase| stage| motion)?"
    )
    t = re.sub(
        r"\b(?:(?:are|is|am) )?(?:going to |about to |trying to )?(?:the )?"
        r"(?:picking|pick(?:s|ed)? up|pick|grasping|grasp|grabbing|grab|collecting|fetching|taking)"
        r"(?: up)?" + tail + r"\b",
        picking_repl,
        t,
    )
    t = re.sub(
        r"\b(?:(?:are|is|am) )?(?:going to |about to |trying to )?(?:the )?"
        r"(?:placing|place|putting (?:it |the block |a block |blocks |them )?down"
        r"|put (?:it |the block |a block |blocks |them )?down"
        r"|depositing|deposit|stacking|stack|dropping (?:it )?off|releasing|carrying|delivering)"
        + tail
        + r"(?: (?:on|onto) the stack)?\b",
        placing_repl,
        t,
    )
    try:
        condition = Condition.model_validate(fields)
    except ValueError as error:
        raise _NotUnderstoodError(clause, f"an impossible condition ({error})") from error
    return t, _CondParse(condition, interpreted)


_MARKERS = {
    "otherwise": re.compile(
        r"\b(?:otherwise|else|in (?:all|any|every) other (?:cases?|situations?|states?)"
        r"|in other (?:cases?|situations?)|(?:at )?all other times|the rest of the time"
        r"|by default|if not"
        r"|(?:with|at|for) any other distance(?: between the end effector and the objective)?"
        r"|in any other situation|in the other cases?)\b"
    ),
    "unless": re.compile(
        r"\b(?:unless|except (?:when|if|while)|but not (?:when|if|while)|except)\b"
    ),
    "never": re.compile(r"\bnever\b"),
}


_CONDITION_MARKER = re.compile(r"\b(?:when|whenever|if|while|during|as long as|in case)\b")


def _check_leftovers(masked: str, clause: str, *conditions: _CondParse) -> None:
    masked = re.sub(r"\u27e8[a-z]\u27e9", " ", masked)
    words = re.findall(r"[a-z][a-z'.]*|\d+(?:\.\d+)?|[<>=]+", masked)
    allowed = _FILLER.union(*(c.allowed_words() for c in conditions))
    unknown = [w for w in words if w.strip(".") not in allowed]
    if unknown:
        raise _NotUnderstoodError(clause, f"unknown words: {' '.join(unknown[:6])}")
    if _CONDITION_MARKER.search(masked) and all(c.condition.is_empty for c in conditions):
        raise _NotUnderstoodError(clause, "a condition I could not read")


_PRIORITY_RE = re.compile(
    r"^(?:(?:if|when) in doubt,?\s*(?P<doubt>\u27e8[wdc]\u27e9)"
    r"|(?:i |you )?prefer\s*(?P<a>\u27e8[wdc]\u27e9)\s*(?:over|to|rather than)"
    r"\s*(?P<b>\u27e8[wdc]\u27e9)"
    r"|(?P<c>\u27e8[wdc]\u27e9)\s*(?:takes|has|gets) (?:priority|precedence)"
    r"(?: over\s*(?P<d>\u27e8[wdc]\u27e9))?"
    r")$"
)


@dataclass
class _Assembly:
    rules: list[Rule] = field(default_factory=list)
    defaults: list[tuple[Decision, str]] = field(default_factory=list)
    prohibitions: list[Prohibition] = field(default_factory=list)
    priority: list[Decision] = field(default_factory=list)
    interpreted: list[tuple[str, str]] = field(default_factory=list)


def _token_decisions(masked: str) -> list[Decision]:
    return [_DECISION_OF[k] for k in re.findall(r"\u27e8([wdc])\u27e9", masked)]


def _conjoin(a: Condition, b: Condition) -> Condition | None:
    """The conjunction of two conditions, or None when it holds nowhere."""
    fa, fb = a.model_dump(), b.model_dump()
    if fa["action"] and fb["action"] and fa["action"] != fb["action"]:
        return None
    merged: dict[str, object] = {"action": fa["action"] or fb["action"]}
    for low, high in (
        ("distance_min_m", "distance_max_m"),
        ("blocks_left_min", "blocks_left_max"),
        ("time_min_s", "time_max_s"),
    ):
        lows = [v for v in (fa[low], fb[low]) if v is not None]
        highs = [v for v in (fa[high], fb[high]) if v is not None]
        merged[low] = max(lows) if lows else None
        merged[high] = min(highs) if highs else None
    try:
        return Condition.model_validate(merged)
    except ValueError:
        return None  # an empty interval


def _complement(condition: Condition) -> list[Condition]:
    """Conditions whose union is exactly where ``condition`` does not hold."""
    pieces: list[Condition] = []
    if condition.action is not None:
        pieces.append(Condition(action="placing" if condition.action == "picking" else "picking"))
    if condition.distance_min_m is not None and condition.distance_min_m > 0:
        pieces.append(Condition(distance_max_m=condition.distance_min_m))
    if condition.distance_max_m is not None:
        pieces.append(Condition(distance_min_m=condition.distance_max_m))
    if condition.blocks_left_min is not None and condition.blocks_left_min > 0:
        pieces.append(Condition(blocks_left_max=condition.blocks_left_min - 1))
    if condition.blocks_left_max is not None:
        pieces.append(Condition(blocks_left_min=condition.blocks_left_max + 1))
    if condition.time_min_s is not None and condition.time_min_s > 0:
        pieces.append(Condition(time_max_s=condition.time_min_s))
    if condition.time_max_s is not None:
        pieces.append(Condition(time_min_s=condition.time_max_s))
    return pieces


_ONLY = re.compile(r"\bonly\b")


def _parse_segment(segment: str, out: _Assembly) -> None:
    clause = segment.strip()
    masked, decisions = _mask_decisions(clause)
    back = re.match(r"^\s*(?:in which case|in that case|then)\s*(\u27e8[wdc]\u27e9)\s*$", masked)
    if back:
        previous = out.rules[-1] if out.rules else None
        if previous is None or previous.unless is None:
            raise _NotUnderstoodError(clause, "'in which case' without an 'unless' before it")
        decision = _DECISION_OF[back.group(1)[1]]
        out.rules.append(Rule(decision=decision.label, when=previous.unless, clause=clause))
        return
    compact = re.sub(r"\s+", " ", masked).strip(" ,:")
    priority = _PRIORITY_RE.match(compact)
    if priority:
        names = [g for g in priority.groups() if g]
        for tok in names:
            decision = _DECISION_OF[tok[1]]
            if decision not in out.priority:
                out.priority.append(decision)
        return
    if not decisions:
        raise _NotUnderstoodError(clause, "no decision (wait, withdraw, change objective) named")
    if len(set(decisions)) > 1:
        raise _NotUnderstoodError(clause, "several decisions in one clause")
    decision = decisions[0]
    kinds = {k for k, rx in _MARKERS.items() if rx.search(masked)}
    for k in kinds:
        masked = _MARKERS[k].sub(" ", masked) if k != "unless" else masked
    label: DecisionName = decision.label
    if "unless" in kinds:
        parts = _MARKERS["unless"].split(masked, maxsplit=1)
        head, tail = parts[0], parts[1]
        head_masked, when = _parse_conditions(head, clause)
        tail_masked, unless = _parse_conditions(tail, clause)
        _check_leftovers(head_masked, clause, when)
        _check_leftovers(tail_masked, clause, unless)
        if unless.condition.is_empty:
            raise _NotUnderstoodError(clause, "'unless' without a condition")
        if "otherwise" in kinds or _ONLY.search(head_masked + tail_masked):
            raise _NotUnderstoodError(clause, "'unless' mixed with 'otherwise' or 'only'")
        if "never" in kinds:
            # "never X unless C": X is forbidden wherever C does not hold
            for piece in _complement(unless.condition):
                region = _conjoin(when.condition, piece)
                if region is not None:
                    out.prohibitions.append(Prohibition(decision=label, when=region, clause=clause))
        else:
            out.rules.append(
                Rule(decision=label, when=when.condition, unless=unless.condition, clause=clause)
            )
        out.interpreted += [(clause, i) for i in when.interpreted + unless.interpreted]
        return
    rest, cond = _parse_conditions(masked, clause)
    only = bool(_ONLY.search(rest))
    rest = _ONLY.sub(" ", rest)
    _check_leftovers(rest, clause, cond)
    out.interpreted += [(clause, i) for i in cond.interpreted]
    if only:
        # "X only when C": X where C holds, and X is forbidden wherever C does not
        if "never" in kinds or "otherwise" in kinds or cond.condition.is_empty:
            raise _NotUnderstoodError(clause, "'only' without a plain condition")
        out.rules.append(Rule(decision=label, when=cond.condition, clause=clause))
        for piece in _complement(cond.condition):
            out.prohibitions.append(Prohibition(decision=label, when=piece, clause=clause))
        return
    if "never" in kinds:
        if "otherwise" in kinds:
            raise _NotUnderstoodError(clause, "'never' mixed with 'otherwise'")
        out.prohibitions.append(Prohibition(decision=label, when=cond.condition, clause=clause))
    elif "otherwise" in kinds:
        if not cond.condition.is_empty:
            raise _NotUnderstoodError(clause, "'otherwise' with a condition of its own")
        out.defaults.append((decision, clause))
    else:
        out.rules.append(Rule(decision=label, when=cond.condition, clause=clause))


def compile_condition(text: str) -> CompileResult:
    """Compile a condition text into a :class:`Policy` (offline, deterministic).

    Args:
        text: the user's condition (any string; "" or blank means no condition).

    Returns:
        The policy and its findings. Text that is not fully understood gives an empty
        policy, ``understood=False`` and one ``not_understood`` finding per unreadable
        clause. Never raises for a ``str`` argument.
    """
    if not isinstance(text, str):
        from gptally.errors import InvalidInputError

        raise InvalidInputError("text", text, "expected a string")
    source = text
    if not text.strip():
        return CompileResult(Policy(source_text=source), (), True, "none")
    if len(text) > MAX_CONDITION_CHARS:
        finding = Finding(
            "not_understood",
            f"Your condition is longer than {MAX_CONDITION_CHARS} characters; I did not read "
            "it and will decide as without a condition.",
            (text[:80] + "...",),
        )
        return CompileResult(Policy(source_text=source), (finding,), False)
    normal = _normalise(text)
    out = _Assembly()
    failures: list[_NotUnderstoodError] = []
    for sentence in _SENTENCE_SPLIT.split(normal):
        if not sentence.strip(" ,:-\"'()"):
            continue
        for segment in _split_segments(sentence):
            try:
                _parse_segment(segment, out)
            except _NotUnderstoodError as error:
                failures.append(error)
    if failures:
        findings = tuple(
            Finding(
                "not_understood",
                f"I did not understand \u201c{f.clause}\u201d ({f.reason}). I will ignore "
                "your condition and decide as without one until you rephrase it.",
                (f.clause,),
            )
            for f in failures
        )
        return CompileResult(Policy(source_text=source), findings, False)

    notes: list[Finding] = []
    unconditional = [r for r in out.rules if r.when.is_empty and r.unless is None]
    conditional = [r for r in out.rules if r not in unconditional]
    if (
        unconditional
        and conditional
        and not out.defaults
        and len({r.decision for r in unconditional}) == 1
    ):
        # "Always wait, but change objective when picking": the specific rule is the
        # exception, the unconditional one what happens everywhere else.
        general = unconditional[0]
        out.rules = conditional
        out.defaults.append((general.action, general.clause))
        notes.append(
            Finding(
                "interpreted",
                f"I read \u201c{general.clause}\u201d as what I do wherever your other "
                "conditions do not apply.",
                (general.clause,),
            )
        )
    default: Decision | None = None
    default_clause = ""
    if out.defaults:
        options = list(dict.fromkeys(d for d, _ in out.defaults))
        order = [
            *out.priority,
            *(
                d
                for d in (Decision.WAIT, Decision.WITHDRAW, Decision.CHANGE_OBJECTIVE)
                if d not in out.priority
            ),
        ]
        default = next(d for d in order if d in options)
        default_clause = next(c for d, c in out.defaults if d is default)
        if len(options) > 1:
            notes.append(
                Finding(
                    "contradiction",
                    "You gave several different 'otherwise' decisions ("
                    + ", ".join(f"\u201c{c}\u201d" for _, c in out.defaults)
                    + f"). I will {default.words}, the more cautious one.",
                    tuple(c for _, c in out.defaults),
                    "where no other rule applies",
                    default,
                )
            )
    policy = Policy(
        rules=tuple(out.rules),
        default=default.label if default else None,
        default_clause=default_clause,
        forbidden=tuple(out.prohibitions),
        priority=tuple(p.label for p in out.priority) or None,
        source_text=source,
    )
    for clause, note in out.interpreted:
        notes.append(Finding("interpreted", f"I read {note}.", (clause,)))
    notes.extend(check_policy(policy))
    return CompileResult(policy, tuple(notes), True)
