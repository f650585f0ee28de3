"""Static checks of a compiled policy: contradictions, forbidden demands, gaps -- said out loud.

The thesis found that GPT-4 silently ignores contradictory conditions (Table 5.8) and guesses
on ambiguous ones (Table 5.7). A :class:`~gptally.decision.policy.Policy` is instead checked
exhaustively before it is used: its conditions are intervals, so the state space splits into
finitely many cells in which every rule either applies or not, and one representative per
cell decides the whole cell exactly. Each finding names the user's clauses involved, the
region of the state space, the resolution that :mod:`gptally.decision.engine` applies there,
and a sentence the system can say to the user.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from gptally.decision.context_rules import MAX_WAIT_S, WAIT_DISTANCE_M
from gptally.decision.decision import Decision
from gptally.decision.engine import CompiledPolicy
from gptally.decision.policy import Condition, Policy

__all__ = ["Finding", "FindingKind", "check_policy"]

FindingKind = Literal[
    "not_understood", "interpreted", "contradiction", "forbidden", "gap", "infeasible"
]


@dataclass(frozen=True)
class Finding:
    """One thing the system should tell the user about their condition.

    Attributes:
        kind: ``not_understood`` (no policy could be built from some words),
            ``interpreted`` (a vague word was given a documented meaning),
            ``contradiction`` (rules demand different decisions in the same state),
            ``forbidden`` (a rule or the default demands a forbidden decision),
            ``gap`` (no rule and no default covers some states),
            ``infeasible`` (a rule demands a change of objective where no block is left).
        message: a sentence the system can say to the user.
        clauses: the user's clauses involved.
        region: the states concerned, in words.
        resolution: the decision the policy takes there (None when it depends on the
            state). For ``infeasible`` it is CHANGE_OBJECTIVE, the user's demand, which
            Eq. 3.12 then turns into staying where the arm is (no block to go to).
    """

    kind: FindingKind
    message: str
    clauses: tuple[str, ...] = ()
    region: str = ""
    resolution: Decision | None = None


def _conditions(policy: Policy) -> Iterable[Condition]:
    for rule in policy.rules:
        yield rule.when
        if rule.unless is not None:
            yield rule.unless
    for prohibition in policy.forbidden:
        yield prohibition.when


def _cuts(values: Iterable[float | None], extra: Sequence[float] = ()) -> list[float]:
    """Left ends of the elementary half-open intervals of [0, inf) cut at ``values``."""
    points = {0.0, *(float(v) for v in values if v is not None and v > 0.0), *extra}
    return sorted(points)


def _interval(points: list[float], i: int, unit: str, integer: bool = False) -> str:
    low = points[i]
    high = points[i + 1] if i + 1 < len(points) else math.inf
    if integer:
        lo, hi = int(low), (None if math.isinf(high) else int(high) - 1)
        if hi == lo:
            return f"{lo} block{'s' if lo != 1 else ''} left"
        if hi is None:
            return f"{lo} or more blocks left"
        return f"{lo} to {hi} blocks left"
    if math.isinf(high):
        return f"{low:g} {unit} or more"
    if low == 0.0:
        return f"below {high:g} {unit}"
    return f"between {low:g} and {high:g} {unit}"


@dataclass(frozen=True)
class _Grid:
    distance: list[float]
    blocks: list[float]
    time: list[float]

    def cells(self) -> Iterable[tuple[int, int, int, int]]:
        return itertools.product(
            range(2), range(len(self.distance)), range(len(self.blocks)), range(len(self.time))
        )

    def describe(self, cells: Sequence[tuple[int, int, int, int]]) -> str:
        dims = [sorted({c[k] for c in cells}) for k in range(4)]
        sizes = (2, len(self.distance), len(self.blocks), len(self.time))
        if len(cells) != math.prod(len(d) for d in dims):
            # not a product region: list a few cells
            shown = "; ".join(self._cell_words(c) for c in cells[:3])
            return shown + ("; ..." if len(cells) > 3 else "")
        parts: list[str] = []
        if len(dims[0]) < 2:
            parts.append("picking" if dims[0][0] == 0 else "placing")
        if len(dims[1]) < sizes[1]:
            parts.append(
                "the distance to the objective is "
                + " or ".join(_interval(self.distance, i, "m") for i in dims[1])
            )
        if len(dims[2]) < sizes[2]:
            parts.append(" or ".join(_interval(self.blocks, i, "", integer=True) for i in dims[2]))
        if len(dims[3]) < sizes[3]:
            parts.append(
                "stopped for " + " or ".join(_interval(self.time, i, "s") for i in dims[3])
            )
        return " and ".join(parts) if parts else "in every situation"

    def _cell_words(self, cell: tuple[int, int, int, int]) -> str:
        a, d, b, t = cell
        return (
            f"{'picking' if a == 0 else 'placing'}, distance {_interval(self.distance, d, 'm')}, "
            f"{_interval(self.blocks, b, '', integer=True)}, stopped {_interval(self.time, t, 's')}"
        )


def _grid(policy: Policy) -> _Grid:
    conditions = list(_conditions(policy))
    distance = _cuts(
        [c.distance_min_m for c in conditions] + [c.distance_max_m for c in conditions],
        [WAIT_DISTANCE_M],
    )
    blocks = _cuts(
        [c.blocks_left_min for c in conditions]
        + [c.blocks_left_max + 1 if c.blocks_left_max is not None else None for c in conditions],
        [1.0],
    )
    time = _cuts(
        [c.time_min_s for c in conditions] + [c.time_max_s for c in conditions], [MAX_WAIT_S]
    )
    return _Grid(distance, blocks, time)


def _when(region: str) -> str:
    return region if region == "in every situation" else f"when {region}"


def _quote(clause: str) -> str:
    return f"\u201c{clause.strip()}\u201d" if clause.strip() else "(an unnamed rule)"


def check_policy(policy: Policy) -> tuple[Finding, ...]:
    """Check a policy exhaustively; return its findings (empty when it is clean).

    Raises nothing for any valid :class:`Policy`.
    """
    if policy.is_empty:
        return ()  # nothing to check; the caller reports "not understood" / "no condition"
    compiled = CompiledPolicy(policy)
    grid = _grid(policy)
    groups: dict[
        tuple[FindingKind, tuple[int, ...], Decision | None], list[tuple[int, int, int, int]]
    ] = {}
    infeasible: dict[tuple[int, ...], list[tuple[int, int, int, int]]] = {}
    for cell in grid.cells():
        a, di, bi, ti = cell
        picking = a == 0
        d, b, t = grid.distance[di], grid.blocks[bi], grid.time[ti]
        verdict = compiled.evaluate(picking, d, int(b), t)
        key_rules = verdict.rules
        if verdict.contradictory:
            groups.setdefault(("contradiction", key_rules, verdict.decision), []).append(cell)
        if verdict.forbidden_conflict:
            groups.setdefault(("forbidden", key_rules, verdict.decision), []).append(cell)
        if verdict.uncovered:
            groups.setdefault(("gap", (), None), []).append(cell)
        if len(compiled.forbidden_in(picking, d, int(b), t)) == 3:
            groups.setdefault(("forbidden", (), Decision.WAIT), []).append(cell)
        if verdict.decision is Decision.CHANGE_OBJECTIVE and int(b) == 0:
            infeasible.setdefault(key_rules, []).append(cell)

    findings: list[Finding] = []
    for (kind, rule_ids, decision), cells in groups.items():
        region = grid.describe(cells)
        rules = [policy.rules[i] for i in rule_ids]
        clauses = tuple(dict.fromkeys(r.clause or r.describe() for r in rules))
        if kind == "contradiction":
            asked = " and ".join(
                f"to {r.action.words} ({_quote(r.clause or r.describe())})" for r in rules
            )
            assert decision is not None
            message = (
                f"Your conditions disagree {_when(region)}: you asked me {asked}. "
                f"There I will {decision.words}, "
                + ("as your priority says." if policy.priority else "the more cautious choice.")
            )
        elif (
            kind == "forbidden"
            and not rule_ids
            and len(
                compiled.forbidden_in(
                    cells[0][0] == 0,
                    grid.distance[cells[0][1]],
                    int(grid.blocks[cells[0][2]]),
                    grid.time[cells[0][3]],
                )
            )
            == 3
        ):
            clauses = tuple(
                dict.fromkeys(p.clause or f"never {p.decision}" for p in policy.forbidden)
            )
            message = (
                f"{_when(region).capitalize()} you forbade every decision "
                f"({', '.join(_quote(c) for c in clauses)}). The arm is stopped, so there I "
                "will wait."
            )
        elif kind == "forbidden":
            banned = [p for p in policy.forbidden]
            clauses = clauses + tuple(
                dict.fromkeys(p.clause or f"never {p.decision}" for p in banned)
            )
            if not rules and policy.default_clause:
                clauses = (policy.default_clause, *clauses)
            assert decision is not None
            message = (
                f"{_when(region).capitalize()} you asked me for something you also forbade "
                f"({', '.join(_quote(c) for c in clauses)}). I will not do what is forbidden; "
                f"there I will {decision.words}."
            )
        else:
            message = (
                f"You did not say what to do {_when(region).replace('every', 'any')}. "
                "There I will decide as without "
                "a condition: wait when close to the objective, not wait for more than "
                f"{MAX_WAIT_S:g} s, change objective only while picking and only if another "
                "block is closer, otherwise withdraw"
                + (", and never do what you forbade." if policy.forbidden else ".")
            )
        findings.append(Finding(kind, message, clauses, region, decision))
    for rule_ids, cells in infeasible.items():
        region = grid.describe(cells)
        clauses = tuple(
            dict.fromkeys(policy.rules[i].clause or policy.rules[i].describe() for i in rule_ids)
        ) or ((policy.default_clause,) if policy.default_clause else ())
        findings.append(
            Finding(
                "infeasible",
                f"{_when(region).capitalize()} you asked me to change objective, but no other "
                "block is left; the arm will stay where it is (Eq. 3.12).",
                clauses,
                region,
                Decision.CHANGE_OBJECTIVE,
            )
        )
    return tuple(findings)
