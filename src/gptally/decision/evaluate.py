"""The decision evaluation of Sections 4.4.2 and 5.2.1 for any decider.

A suite is a list of conditions, each with a *reference* written in the canonical grammar
(:mod:`gptally.decision.reference`); the reference labels the 24 states
(:mod:`gptally.decision.states`) and the decider receives the condition text. The built-in
suites are the Appendix 8.3 condition sets in ``gptally/data/conditions/`` (see their
``citation`` fields: Table 8.1 lists the adjustment conditions; the thesis points to an
external repository for the paraphrasing and scalability lists, so those suites hold the
examples the thesis gives in Section 4.4.2 plus conditions written for gptally in the same
style, each marked with its source).

Aggregation: per condition, accuracy and balanced accuracy over the 24 states; per suite,
``balanced_accuracy`` is the mean of the per-condition balanced accuracies (Table 5.5 reports
means), and ``pooled_balanced_accuracy`` is computed over all the suite's predictions at once.
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from gptally.decision.decider import Decider, DecisionOutcome
from gptally.decision.decision import Decision
from gptally.decision.metrics import accuracy, balanced_accuracy
from gptally.decision.reference import reference_labels
from gptally.decision.states import DecisionState, decision_states
from gptally.errors import ConfigError

__all__ = [
    "BUILTIN_SUITES",
    "ConditionReport",
    "EvaluationReport",
    "Suite",
    "SuiteEntry",
    "SuiteReport",
    "evaluate_decider",
    "load_suite",
]

#: names of the built-in suites (files ``gptally/data/conditions/<name>.json``)
BUILTIN_SUITES: tuple[str, ...] = ("paraphrasing", "adjustment", "scalability")


@dataclass(frozen=True)
class SuiteEntry:
    """One condition of a suite: the text the decider gets and its canonical reference."""

    condition: str
    reference: str
    id: str = ""
    source: str = ""


@dataclass(frozen=True)
class Suite:
    """A named list of conditions."""

    name: str
    entries: tuple[SuiteEntry, ...]
    citation: str = ""


def _entries(items: Any, origin: str) -> tuple[SuiteEntry, ...]:
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{origin}: expected a non-empty JSON list of conditions")
    entries: list[SuiteEntry] = []
    for i, item in enumerate(items):
        if not isinstance(item, dict) or not isinstance(item.get("condition"), str):
            raise ConfigError(f"{origin}: item {i} needs a string 'condition'")
        reference = item.get("reference", item["condition"])
        if not isinstance(reference, str):
            raise ConfigError(f"{origin}: item {i} has a non-string 'reference'")
        entries.append(
            SuiteEntry(
                item["condition"],
                reference,
                str(item.get("id", i + 1)),
                str(item.get("source", "")),
            )
        )
    return tuple(entries)


def load_suite(name_or_path: str | Path) -> Suite:
    """Load a built-in suite by name, or a JSON file.

    A file holds either a list of ``{"condition": ..., "reference": ...}`` objects or an
    object ``{"suite": name, "citation": ..., "conditions": [...]}``.

    Raises:
        ConfigError: unknown name, unreadable file or wrong structure.
    """
    name = str(name_or_path)
    if name in BUILTIN_SUITES:
        text = (
            resources.files("gptally").joinpath(f"data/conditions/{name}.json").read_text("utf-8")
        )
        origin = f"built-in suite {name}"
    else:
        path = Path(name)
        try:
            text = path.read_text("utf-8")
        except OSError as error:
            raise ConfigError(
                f"suite {name!r} is neither {', '.join(BUILTIN_SUITES)} "
                f"nor a readable file: {error}"
            ) from error
        origin = str(path)
        name = path.stem
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise ConfigError(f"{origin}: invalid JSON: {error}") from error
    if isinstance(data, dict):
        return Suite(
            str(data.get("suite", name)),
            _entries(data.get("conditions"), origin),
            str(data.get("citation", "")),
        )
    return Suite(name, _entries(data, origin))


@dataclass(frozen=True)
class ConditionReport:
    """The result for one condition over the 24 states.

    Attributes:
        id, condition, reference, source: the suite entry.
        accuracy, balanced_accuracy: over the states (no answer is wrong).
        no_answer: states without an answer.
        contradictory_states: states where the decider reported contradicting rules or a
            demand for a forbidden decision (policy deciders; 0 for deciders that cannot tell).
        uncovered_states: states no rule covered (policy deciders).
        predictions, labels: decision indices (1-3; None for no answer).
        median_latency_s: median decision time [s].
        tokens: total tokens used (None when the decider reports none).
        policy: the compiled policy in words (policy deciders; "" otherwise).
        findings: ``"kind: message"`` for what the system would tell the user (policy
            deciders).
        no_answer_reason: the most common reason a state got no answer (e.g. the model
            could not be reached, a replay transcript has no such request), "" if none.
    """

    id: str
    condition: str
    reference: str
    source: str
    accuracy: float
    balanced_accuracy: float
    no_answer: int
    contradictory_states: int
    uncovered_states: int
    predictions: tuple[int | None, ...]
    labels: tuple[int, ...]
    median_latency_s: float
    tokens: int | None
    policy: str = ""
    findings: tuple[str, ...] = ()
    no_answer_reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        out = dict(self.__dict__)
        out["findings"] = list(self.findings)
        return out


@dataclass(frozen=True)
class SuiteReport:
    """The result for a suite (see the module docstring for the aggregation)."""

    name: str
    conditions: tuple[ConditionReport, ...]
    balanced_accuracy: float
    pooled_balanced_accuracy: float
    median_latency_s: float
    tokens: int | None
    citation: str = ""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        return {
            "suite": self.name,
            "balanced_accuracy": self.balanced_accuracy,
            "pooled_balanced_accuracy": self.pooled_balanced_accuracy,
            "median_latency_s": self.median_latency_s,
            "tokens": self.tokens,
            "conditions": [c.to_dict() for c in self.conditions],
        }


@dataclass(frozen=True)
class EvaluationReport:
    """Results per suite and overall."""

    decider: str
    suites: tuple[SuiteReport, ...]
    balanced_accuracy: float
    pooled_balanced_accuracy: float
    median_latency_s: float
    tokens: int | None
    notes: tuple[str, ...] = field(default=())

    def suite(self, name: str) -> SuiteReport:
        """The report of the suite called ``name``."""
        for s in self.suites:
            if s.name == name:
                return s
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary (``--json`` output of ``gptally eval decision``)."""
        return {
            "decider": self.decider,
            "notes": list(self.notes),
            "overall": {
                "balanced_accuracy": self.balanced_accuracy,
                "pooled_balanced_accuracy": self.pooled_balanced_accuracy,
                "median_latency_s": self.median_latency_s,
                "tokens": self.tokens,
            },
            "suites": {s.name: s.to_dict() for s in self.suites},
        }


def _tokens(outcomes: Iterable[DecisionOutcome]) -> int | None:
    values = [o.total_tokens for o in outcomes]
    known = [v for v in values if v is not None]
    return sum(known) if known else None


def _no_answer_reason(outcomes: Iterable[DecisionOutcome]) -> str:
    reasons = Counter(o.reason or "no reason given" for o in outcomes if o.decision is None)
    return reasons.most_common(1)[0][0] if reasons else ""


def _labels(
    suite: Suite, entry: SuiteEntry, index: int, states: Sequence[DecisionState]
) -> list[Decision]:
    try:
        return list(reference_labels(entry.reference, states))
    except ConfigError as error:
        raise ConfigError(
            f"suite {suite.name!r}, condition {entry.id or index + 1}: {error}"
        ) from error


def _evaluate_entry(
    decider: Decider,
    entry: SuiteEntry,
    states: Sequence[DecisionState],
    labels: list[Decision],
) -> tuple[ConditionReport, list[DecisionOutcome], list[Decision]]:
    decider.prepare(entry.condition)
    outcomes = [decider.decide(s.context.with_condition(entry.condition)) for s in states]
    predictions = [o.decision for o in outcomes]
    policy: str = ""
    findings: tuple[str, ...] = ()
    compile_ = getattr(decider, "compile", None)
    if callable(compile_):
        result = compile_(entry.condition)
        policy = result.policy.describe()
        findings = tuple(f"{f.kind}: {f.message}" for f in result.findings)
    report = ConditionReport(
        id=entry.id,
        condition=entry.condition,
        reference=entry.reference,
        source=entry.source,
        accuracy=accuracy(predictions, labels),
        balanced_accuracy=balanced_accuracy(predictions, labels),
        no_answer=sum(1 for p in predictions if p is None),
        contradictory_states=sum(1 for o in outcomes if o.contradictory or o.forbidden_conflict),
        uncovered_states=sum(1 for o in outcomes if o.uncovered),
        predictions=tuple(int(p) if p is not None else None for p in predictions),
        labels=tuple(int(y) for y in labels),
        median_latency_s=statistics.median(o.latency_s for o in outcomes),
        tokens=_tokens(outcomes),
        policy=policy,
        findings=findings,
        no_answer_reason=_no_answer_reason(outcomes),
    )
    return report, outcomes, labels


def evaluate_decider(
    decider: Decider,
    suite: Suite | str | Sequence[Suite | str],
    states: Sequence[DecisionState] | None = None,
) -> EvaluationReport:
    """Run ``decider`` on every condition of one or several suites over the 24 states.

    Args:
        decider: any :class:`~gptally.decision.decider.Decider`.
        suite: a :class:`Suite`, a built-in suite name or file path, or a list of them.
        states: the states to use (default: :func:`~gptally.decision.states.decision_states`).

    Raises:
        ConfigError: a suite cannot be loaded or a reference is not canonical/ambiguous.
    """
    states = tuple(states) if states is not None else decision_states()
    suites = [suite] if isinstance(suite, (Suite, str)) else list(suite)
    loaded = [s if isinstance(s, Suite) else load_suite(s) for s in suites]
    # every reference is labelled before the decider is asked anything (a model costs money)
    all_entry_labels = [
        [_labels(s, entry, i, states) for i, entry in enumerate(s.entries)] for s in loaded
    ]
    suite_reports: list[SuiteReport] = []
    all_outcomes: list[DecisionOutcome] = []
    all_predictions: list[Decision | None] = []
    all_labels: list[Decision] = []
    per_condition: list[float] = []
    for s, entry_labels in zip(loaded, all_entry_labels, strict=True):
        reports: list[ConditionReport] = []
        outcomes: list[DecisionOutcome] = []
        predictions: list[Decision | None] = []
        labels: list[Decision] = []
        for entry, entry_label in zip(s.entries, entry_labels, strict=True):
            report, out, lab = _evaluate_entry(decider, entry, states, entry_label)
            reports.append(report)
            outcomes += out
            predictions += [o.decision for o in out]
            labels += lab
        suite_reports.append(
            SuiteReport(
                s.name,
                tuple(reports),
                statistics.fmean(r.balanced_accuracy for r in reports),
                balanced_accuracy(predictions, labels),
                statistics.median(o.latency_s for o in outcomes),
                _tokens(outcomes),
                s.citation,
            )
        )
        per_condition += [r.balanced_accuracy for r in reports]
        all_outcomes += outcomes
        all_predictions += predictions
        all_labels += labels
    missing = sum(1 for p in all_predictions if p is None)
    notes: tuple[str, ...] = ()
    if missing:
        notes = (
            f"{missing} of {len(all_predictions)} decisions gave no answer (counted as wrong); "
            f"most common reason: {_no_answer_reason(all_outcomes)}",
        )
    return EvaluationReport(
        decider=decider.kind,
        suites=tuple(suite_reports),
        balanced_accuracy=statistics.fmean(per_condition),
        pooled_balanced_accuracy=balanced_accuracy(all_predictions, all_labels),
        median_latency_s=statistics.median(o.latency_s for o in all_outcomes),
        tokens=_tokens(all_outcomes),
        notes=notes,
    )
