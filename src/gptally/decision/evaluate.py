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

*No answer* is never a correct answer: a decider's ``None`` (a failed or unparseable request),
a decider that raises, and -- for a decider whose ``compile(condition)`` reports a model's
compilation (``CompileResult.source == "llm"``) that failed (the model could not be asked, or
its structured JSON was invalid) -- all 24 states of that condition. Such a condition is
flagged ``compile_failed`` and named in the report's notes; it is *not* decided by the context
rules, which would score the fallback as the model's answer. (With the offline compiler a
condition it does not understand is decided by the context rules: that is the method's own
answer, reported as ``uncovered``.)

Concurrency: ``evaluate_decider(..., run=...)`` takes a map function (``run(items, fn) ->
results`` in order) so that the caller decides how the independent requests are scheduled;
:mod:`gptally.eval.decision` passes :func:`gptally.eval.runner.run_items` with a limit on the
requests in flight and a progress bar. Conditions are compiled (``decider.prepare``) in
batches of :data:`PREPARE_BATCH` before their states are decided, so a policy decider's cache
(64 conditions) always holds the conditions being decided.
"""

from __future__ import annotations

import json
import statistics
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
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
    "PREPARE_BATCH",
    "ConditionReport",
    "EvaluationReport",
    "MapFunction",
    "Suite",
    "SuiteEntry",
    "SuiteReport",
    "evaluate_decider",
    "load_suite",
]

#: names of the built-in suites (files ``gptally/data/conditions/<name>.json``)
BUILTIN_SUITES: tuple[str, ...] = ("paraphrasing", "adjustment", "scalability")

#: conditions prepared (compiled) together before their states are decided
PREPARE_BATCH = 32

#: ``run(items, function) -> [function(item) for item in items]``, in the items' order
MapFunction = Callable[[Sequence[Any], Callable[[Any], Any]], list[Any]]


def _sequential(items: Sequence[Any], function: Callable[[Any], Any]) -> list[Any]:
    return [function(item) for item in items]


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
        compile_failed: the model could not compile the condition (its 24 states are no
            answer).
        compile_latency_s: time the decider spent compiling the condition [s] (deciders that
            compile; None otherwise).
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
    compile_failed: bool = False
    compile_latency_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        out = dict(self.__dict__)
        out["findings"] = list(self.findings)
        return out


@dataclass(frozen=True)
class SuiteReport:
    """The result for a suite (see the module docstring for the aggregation).

    ``median_latency_s`` is over the decisions actually made (None when none was: every
    condition failed to compile); ``tokens_per_decision`` is the mean over the decisions that
    reported tokens (Table 5.5's "Tokens" row), None when none did.
    """

    name: str
    conditions: tuple[ConditionReport, ...]
    balanced_accuracy: float
    pooled_balanced_accuracy: float
    median_latency_s: float | None
    tokens: int | None
    citation: str = ""
    tokens_per_decision: float | None = None

    @property
    def no_answer(self) -> int:
        """States without an answer, over the suite's conditions."""
        return sum(c.no_answer for c in self.conditions)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        return {
            "suite": self.name,
            "balanced_accuracy": self.balanced_accuracy,
            "pooled_balanced_accuracy": self.pooled_balanced_accuracy,
            "median_latency_s": self.median_latency_s,
            "tokens": self.tokens,
            "tokens_per_decision": self.tokens_per_decision,
            "no_answer": self.no_answer,
            "conditions": [c.to_dict() for c in self.conditions],
        }


@dataclass(frozen=True)
class EvaluationReport:
    """Results per suite and overall."""

    decider: str
    suites: tuple[SuiteReport, ...]
    balanced_accuracy: float
    pooled_balanced_accuracy: float
    median_latency_s: float | None
    tokens: int | None
    notes: tuple[str, ...] = field(default=())

    @property
    def no_answer(self) -> int:
        """States without an answer, over every suite."""
        return sum(s.no_answer for s in self.suites)

    @property
    def compile_failures(self) -> tuple[tuple[str, str], ...]:
        """``(suite, condition id)`` of the conditions the model could not compile."""
        return tuple((s.name, c.id) for s in self.suites for c in s.conditions if c.compile_failed)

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
                "no_answer": self.no_answer,
                "compile_failures": [list(f) for f in self.compile_failures],
            },
            "suites": {s.name: s.to_dict() for s in self.suites},
        }


def _tokens(outcomes: Iterable[DecisionOutcome]) -> int | None:
    values = [o.total_tokens for o in outcomes]
    known = [v for v in values if v is not None]
    return sum(known) if known else None


def _tokens_per_decision(outcomes: Iterable[DecisionOutcome]) -> float | None:
    known = [o.total_tokens for o in outcomes if o.total_tokens is not None]
    return statistics.fmean(known) if known else None


def _median_latency(outcomes: Iterable[tuple[DecisionOutcome, bool]]) -> float | None:
    decided = [o.latency_s for o, ran in outcomes if ran]
    return statistics.median(decided) if decided else None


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


@dataclass(frozen=True)
class _Prepared:
    """A condition after ``decider.prepare``: its compilation, or why it failed."""

    policy: str = ""
    findings: tuple[str, ...] = ()
    failure: str = ""  # non-empty: no answer in every state, with this reason
    compile_latency_s: float | None = None


def _prepare(decider: Decider, condition: str) -> _Prepared:
    start = time.perf_counter()
    try:
        decider.prepare(condition)
        compile_ = getattr(decider, "compile", None)
        if not callable(compile_):
            return _Prepared()
        result = compile_(condition)
    except Exception as error:  # a decider must not raise; if one does, it is no answer
        return _Prepared(
            failure=f"preparing the condition failed: {type(error).__name__}: {error}"[:300]
        )
    latencies = getattr(decider, "compile_latency_s", None)
    latency = latencies.get(condition) if isinstance(latencies, dict) else None
    if latency is None:
        latency = time.perf_counter() - start
    findings = tuple(f"{f.kind}: {f.message}" for f in result.findings)
    if result.source == "llm" and not result.understood:
        reason = next(
            (f.message for f in result.findings if f.kind == "not_understood"),
            "the model gave no valid policy for the condition",
        )
        return _Prepared(
            findings=findings,
            failure=f"the model could not compile the condition: {reason}"[:400],
            compile_latency_s=float(latency),
        )
    return _Prepared(result.policy.describe(), findings, "", float(latency))


def _decide(decider: Decider, state: DecisionState, condition: str) -> DecisionOutcome:
    try:
        return decider.decide(state.context.with_condition(condition))
    except Exception as error:  # a decider must not raise; if one does, it is no answer
        return DecisionOutcome(
            None, decider.kind, "no-answer", reason=f"{type(error).__name__}: {error}"[:300]
        )


def _condition_report(
    entry: SuiteEntry,
    prepared: _Prepared,
    outcomes: Sequence[DecisionOutcome],
    labels: Sequence[Decision],
) -> ConditionReport:
    predictions = [o.decision for o in outcomes]
    ran = not prepared.failure
    return ConditionReport(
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
        median_latency_s=statistics.median(o.latency_s for o in outcomes) if ran else 0.0,
        tokens=_tokens(outcomes),
        policy=prepared.policy,
        findings=prepared.findings,
        no_answer_reason=_no_answer_reason(outcomes),
        compile_failed=bool(prepared.failure),
        compile_latency_s=prepared.compile_latency_s,
    )


def _evaluate_suite(
    decider: Decider,
    suite: Suite,
    entry_labels: Sequence[list[Decision]],
    states: Sequence[DecisionState],
    run: MapFunction,
    on_state: Callable[[bool], None] | None,
) -> tuple[list[ConditionReport], list[tuple[DecisionOutcome, bool]], list[Decision]]:
    reports: list[ConditionReport] = []
    outcomes: list[tuple[DecisionOutcome, bool]] = []
    labels: list[Decision] = []
    entries = list(zip(suite.entries, entry_labels, strict=True))
    for first in range(0, len(entries), PREPARE_BATCH):
        batch = entries[first : first + PREPARE_BATCH]
        prepared: list[_Prepared] = run(
            [entry for entry, _ in batch], lambda e: _prepare(decider, e.condition)
        )
        failed = [p for p in prepared if p.failure]
        if on_state is not None:
            for _ in range(len(failed) * len(states)):
                on_state(True)
        work = [(k, state) for k, p in enumerate(prepared) if not p.failure for state in states]

        def one(item: tuple[int, DecisionState], batch: list[Any] = batch) -> DecisionOutcome:
            outcome = _decide(decider, item[1], batch[item[0]][0].condition)
            if on_state is not None:
                on_state(outcome.decision is None)
            return outcome

        decided = iter(run(work, one))
        for (entry, entry_label), p in zip(batch, prepared, strict=True):
            if p.failure:
                chunk = [DecisionOutcome(None, decider.kind, "no-answer", reason=p.failure)] * len(
                    states
                )
            else:
                chunk = [next(decided) for _ in states]
            reports.append(_condition_report(entry, p, chunk, entry_label))
            outcomes += [(o, not p.failure) for o in chunk]
            labels += entry_label
    return reports, outcomes, labels


def evaluate_decider(
    decider: Decider,
    suite: Suite | str | Sequence[Suite | str],
    states: Sequence[DecisionState] | None = None,
    *,
    run: MapFunction | None = None,
    on_state: Callable[[bool], None] | None = None,
) -> EvaluationReport:
    """Run ``decider`` on every condition of one or several suites over the 24 states.

    Args:
        decider: any :class:`~gptally.decision.decider.Decider`.
        suite: a :class:`Suite`, a built-in suite name or file path, or a list of them.
        states: the states to use (default: :func:`~gptally.decision.states.decision_states`).
        run: how the independent requests are scheduled: ``run(items, fn)`` returns
            ``[fn(item) for item in items]`` in order (default: sequentially in this thread;
            :func:`gptally.eval.runner.run_items` runs them concurrently with a limit).
            ``decider`` must then be thread-safe (the built-in deciders are).
        on_state: called once per state with ``True`` when it got no answer (a progress
            bar's ``advance``).

    Raises:
        ConfigError: a suite cannot be loaded or a reference is not canonical/ambiguous.
    """
    states = tuple(states) if states is not None else decision_states()
    mapper: MapFunction = run if run is not None else _sequential
    suites = [suite] if isinstance(suite, (Suite, str)) else list(suite)
    loaded = [s if isinstance(s, Suite) else load_suite(s) for s in suites]
    # every reference is labelled before the decider is asked anything (a model costs money)
    all_entry_labels = [
        [_labels(s, entry, i, states) for i, entry in enumerate(s.entries)] for s in loaded
    ]
    suite_reports: list[SuiteReport] = []
    all_outcomes: list[tuple[DecisionOutcome, bool]] = []
    all_labels: list[Decision] = []
    per_condition: list[float] = []
    for s, entry_labels in zip(loaded, all_entry_labels, strict=True):
        reports, outcomes, labels = _evaluate_suite(
            decider, s, entry_labels, states, mapper, on_state
        )
        plain = [o for o, _ in outcomes]
        suite_reports.append(
            SuiteReport(
                s.name,
                tuple(reports),
                statistics.fmean(r.balanced_accuracy for r in reports),
                balanced_accuracy([o.decision for o in plain], labels),
                _median_latency(outcomes),
                _tokens(plain),
                s.citation,
                _tokens_per_decision(plain),
            )
        )
        per_condition += [r.balanced_accuracy for r in reports]
        all_outcomes += outcomes
        all_labels += labels
    plain_all = [o for o, _ in all_outcomes]
    missing = sum(1 for o in plain_all if o.decision is None)
    notes: list[str] = []
    if missing:
        notes.append(
            f"{missing} of {len(plain_all)} decisions gave no answer (counted as wrong); "
            f"most common reason: {_no_answer_reason(plain_all)}"
        )
    failures = [(r.name, c.id) for r in suite_reports for c in r.conditions if c.compile_failed]
    if failures:
        named = ", ".join(f"{name}/{cid}" for name, cid in failures[:10])
        more = f" and {len(failures) - 10} more" if len(failures) > 10 else ""
        notes.append(
            f"the model could not compile {len(failures)} condition(s) ({named}{more}): their "
            f"{len(states)} states each count as no answer, not as the context rules' decision"
        )
    return EvaluationReport(
        decider=decider.kind,
        suites=tuple(suite_reports),
        balanced_accuracy=statistics.fmean(per_condition),
        pooled_balanced_accuracy=balanced_accuracy([o.decision for o in plain_all], all_labels),
        median_latency_s=_median_latency(all_outcomes),
        tokens=_tokens(plain_all),
        notes=tuple(notes),
    )
