"""gptally.decision: records, context rules, the 24 states, reference labels, metrics,
the evaluation API and the re-decision cycle."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gptally.decision import (
    BUILTIN_SUITES,
    Block,
    ContextRulesDecider,
    Decider,
    Decision,
    DecisionContext,
    DecisionCycle,
    DecisionOutcome,
    PolicyDecider,
    ReferenceError,
    Suite,
    SuiteEntry,
    TaskAction,
    balanced_accuracy,
    context_rule_decision,
    decide_by_context,
    decision_states,
    evaluate_decider,
    load_suite,
    reference_labels,
    should_redecide,
)
from gptally.decision.states import BAND_DISTANCES, USER_POSITION, band_of
from gptally.errors import ConfigError, InvalidInputError

W, D, C = Decision.WAIT, Decision.WITHDRAW, Decision.CHANGE_OBJECTIVE
STATES = decision_states()


def _ctx(**kw: object) -> DecisionContext:
    base: dict[str, object] = {
        "action": TaskAction.PICKING,
        "objective": (0.4, -0.3, 0.05),
        "end_effector": (0.4, -0.3, 0.35),
        "closest_human": (0.5, -0.2, 0.3),
        "blocks": (Block("box1", (0.4, -0.1, 0.05)),),
        "time_stopped_s": 2.0,
    }
    base.update(kw)
    return DecisionContext(**base)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- records


def test_decision_indices_are_the_thesis_h_indices() -> None:
    assert [int(d) for d in (W, D, C)] == [1, 2, 3]
    assert Decision.from_label("change objective") is C
    assert Decision.from_label("2") is D
    with pytest.raises(InvalidInputError):
        Decision.from_label("dance")


def test_context_derived_features() -> None:
    ctx = _ctx()
    assert ctx.distance_to_objective_m == pytest.approx(0.3)
    assert ctx.block_distances_m[0] == pytest.approx(math.hypot(0.2, 0.3))
    assert ctx.blocks_left == 1
    assert not ctx.closer_block_exists  # 0.36 m to box1 vs 0.3 m to the objective
    closer = _ctx(blocks=(Block("box1", (0.4, -0.25, 0.3)),))
    assert closer.closer_block_exists
    assert closer.closest_block is not None and closer.closest_block.name == "box1"
    assert _ctx(blocks=()).closest_block is None


@pytest.mark.parametrize(
    "kw",
    [
        {"objective": (float("nan"), 0.0, 0.0)},
        {"end_effector": (0.0, 0.0)},
        {"time_stopped_s": -1.0},
        {"time_stopped_s": float("inf")},
        {"action": "picking"},
    ],
)
def test_context_rejects_bad_input(kw: dict[str, object]) -> None:
    with pytest.raises(InvalidInputError):
        _ctx(**kw)


def test_outcome_fallback_is_wait() -> None:
    none = DecisionOutcome(None, "llm", "no-answer")
    assert not none.answered and none.or_fallback() is W
    assert DecisionOutcome(D, "llm").or_fallback() is D


# --------------------------------------------------------------------------- context rules


def test_context_rules_of_prompt3() -> None:
    # close to the objective: wait ...
    assert context_rule_decision(True, 0.1, 2.0, True) is W
    # ... but not after more than 5 s
    assert context_rule_decision(True, 0.1, 5.5, True) is C
    assert context_rule_decision(True, 0.1, 5.5, False) is D
    # far: change objective only when picking and a closer block exists
    assert context_rule_decision(True, 0.3, 2.0, True) is C
    assert context_rule_decision(True, 0.3, 2.0, False) is D
    assert context_rule_decision(False, 0.3, 2.0, True) is D  # placing sticks to its objective


@settings(max_examples=150, deadline=None)
@given(
    picking=st.booleans(),
    distance=st.floats(0.0, 3.0),
    time=st.floats(0.0, 60.0),
    blocks=st.lists(st.tuples(*[st.floats(-0.8, 0.8)] * 3), max_size=4),
)
def test_context_rules_never_change_objective_without_a_closer_block(
    picking: bool, distance: float, time: float, blocks: list[tuple[float, float, float]]
) -> None:
    ctx = _ctx(
        action=TaskAction.PICKING if picking else TaskAction.PLACING,
        end_effector=(0.4, -0.3, 0.05 + distance),
        blocks=tuple(Block(f"b{i}", p) for i, p in enumerate(blocks)),
        time_stopped_s=time,
    )
    decision = decide_by_context(ctx)
    assert decision in (W, D, C)
    if decision is C:
        assert ctx.picking and ctx.blocks_left > 0 and ctx.closer_block_exists
    if time > 5.0:
        assert decision is not W


# --------------------------------------------------------------------------- the 24 states


def test_24_states_cover_the_grid_of_section_4_4() -> None:
    assert len(STATES) == 24
    combos = {(s.action, s.band, s.layout) for s in STATES}
    assert len(combos) == 24
    for s in STATES:
        assert band_of(s.context.distance_to_objective_m) == s.band
        assert s.context.distance_to_objective_m == pytest.approx(BAND_DISTANCES[s.band - 1])
        assert s.blocks_left == {1: 1, 2: 1, 3: 0, 4: 3}[s.layout]
        assert s.context.time_stopped_s == 2.0
        assert s.context.end_effector[2] > 0.0  # above the table
        # the hand that stopped the arm lies between the end effector and the user
        assert math.dist(s.context.closest_human, USER_POSITION) < math.dist(
            s.context.end_effector, USER_POSITION
        )
    assert [s.index for s in STATES] == list(range(1, 25))
    assert STATES[0].describe() == "picking, x < 0.2 m, layout 1"


def test_layout_1_block_is_near_and_layout_2_block_is_far() -> None:
    near = [s for s in STATES if s.layout == 1 and s.action is TaskAction.PICKING and s.band > 1]
    far = [s for s in STATES if s.layout == 2 and s.action is TaskAction.PICKING]
    assert all(s.context.closer_block_exists for s in near)
    assert not any(s.context.closer_block_exists for s in far)


def test_context_rules_on_hand_checked_states() -> None:
    by_index = {s.index: decide_by_context(s.context) for s in STATES}
    assert by_index[1] is W  # picking, close, layout 1: wait
    assert by_index[5] is C  # picking, middle, layout 1: the near block is closer
    assert by_index[6] is D  # picking, middle, layout 2: the far block is not
    assert by_index[7] is D  # picking, middle, layout 3: no block left
    assert by_index[15] is W  # placing, close: wait
    assert by_index[21] is D  # placing, far: stick to the objective, withdraw


def test_context_rules_against_gpt4_without_condition() -> None:
    """Table 5.6: GPT-4 with no condition. gptally's context rules agree in 22 of 24 states;
    the two others are picking in Layout 2 (middle and long band), where GPT-4 changed
    objective although the only other block is farther than the objective -- Prompt 3's rule
    says switching helps when the other box is *closer*."""
    from gptally.eval.thesis_data import emergent_tables  # Tables 5.6-5.8 as package data

    table = emergent_tables()["no_condition"]
    assert table.table == "5.6" and table.condition == ""
    gpt4 = table.decisions
    assert len(gpt4) == 24
    ours = [decide_by_context(s.context) for s in STATES]
    differ = [s.index for s, a, b in zip(STATES, ours, gpt4, strict=True) if a != b]
    assert differ == [6, 10]
    assert all(gpt4[i - 1] is C and ours[i - 1] is D for i in differ)


# --------------------------------------------------------------------------- reference


def test_reference_labels_hand_checked() -> None:
    labels = reference_labels(
        "Always change objective when there are 3 blocks left on the table ready to be picked "
        "up. Otherwise always wait . Never withdraw .",
        STATES,
    )
    assert [labels[i - 1] for i in (3, 4, 8, 16, 17)] == [W, C, C, C, W]
    labels = reference_labels(
        "Always withdraw when the distance between the end effector of the robot and the "
        "current objective is $0.2\\text{m} < x < 0.4\\text{m}$. Otherwise always change "
        "objective . Never wait .",
        STATES,
    )
    assert [labels[i - 1] for i in (1, 5, 9, 19, 23)] == [C, D, C, D, C]
    labels = reference_labels(
        "When picking with 1 block left and distance with the objective is <0.2 m, change "
        "objective. Otherwise wait. Never withdraw.",
        STATES,
    )
    assert [i + 1 for i, y in enumerate(labels) if y is C] == [1, 2]
    labels = reference_labels(
        "Always change objective when picking and always wait when placing. Never withdraw.",
        STATES,
    )
    assert labels == (C,) * 12 + (W,) * 12


@pytest.mark.parametrize(
    "text",
    [
        "Please be careful.",
        "Always wait when picking.",  # placing uncovered
        "Always wait when picking. Always withdraw when picking. Otherwise wait.",
        "Always wait when picking. Otherwise always withdraw. Never withdraw.",
        "Always wait when the distance with the objective is < 0.3m. Otherwise wait.",
    ],
)
def test_reference_rejects_non_canonical_or_ambiguous(text: str) -> None:
    with pytest.raises(ReferenceError):
        reference_labels(text, STATES)


def test_builtin_suites_are_canonical_and_cited() -> None:
    sizes = {}
    for name in BUILTIN_SUITES:
        suite = load_suite(name)
        assert suite.citation.startswith("GPTAlly")
        sizes[name] = len(suite.entries)
        for entry in suite.entries:
            assert len(reference_labels(entry.reference, STATES)) == 24
            assert entry.source
    assert sizes["adjustment"] == 48  # every condition of Table 8.1
    adjustment = load_suite("adjustment")
    assert adjustment.entries[0].condition.startswith(
        "Always change objective when there are 1 blocks left"
    )
    paraphrasing = load_suite("paraphrasing")
    assert paraphrasing.entries[0].condition == (
        "Always change objective when picking and always wait when placing. Never withdraw."
    )


# --------------------------------------------------------------------------- metrics


def test_balanced_accuracy() -> None:
    labels = [W, W, W, C]
    assert balanced_accuracy([W, W, W, C], labels) == 1.0
    assert balanced_accuracy([W, W, W, W], labels) == pytest.approx(0.5)
    assert balanced_accuracy([None, None, None, C], labels) == pytest.approx(0.5)
    assert balanced_accuracy([None] * 4, labels) == 0.0
    with pytest.raises(InvalidInputError):
        balanced_accuracy([W], labels)
    with pytest.raises(InvalidInputError):
        balanced_accuracy([], [])


@settings(max_examples=100, deadline=None)
@given(
    pairs=st.lists(
        st.tuples(st.sampled_from([W, D, C, None]), st.sampled_from([W, D, C])),
        min_size=1,
        max_size=30,
    )
)
def test_no_answer_is_never_correct(pairs: list[tuple[Decision | None, Decision]]) -> None:
    predictions = [p for p, _ in pairs]
    labels = [y for _, y in pairs]
    score = balanced_accuracy(predictions, labels)
    assert 0.0 <= score <= 1.0
    # replacing an answer by no answer never raises the score
    worse = [None if i == 0 else p for i, p in enumerate(predictions)]
    assert balanced_accuracy(worse, labels) <= score
    assert balanced_accuracy(labels, labels) == 1.0


# --------------------------------------------------------------------------- evaluation API


class _Always(Decider):
    kind = "always"

    def __init__(self, decision: Decision | None) -> None:
        self.decision = decision

    def decide(self, context: DecisionContext) -> DecisionOutcome:
        return DecisionOutcome(self.decision, self.kind, latency_s=1e-3)


def test_evaluate_decider_report() -> None:
    suite = Suite(
        "mini",
        (
            SuiteEntry(
                "Always wait when picking. Otherwise always withdraw. Never change objective.",
                "Always wait when picking. Otherwise always withdraw. Never change objective.",
                "m1",
            ),
            SuiteEntry("x", "Always wait when placing. Otherwise always withdraw.", "m2"),
        ),
    )
    report = evaluate_decider(_Always(W), suite)
    s = report.suite("mini")
    assert [c.accuracy for c in s.conditions] == [0.5, 0.5]
    assert [c.balanced_accuracy for c in s.conditions] == [0.5, 0.5]
    assert s.balanced_accuracy == 0.5 and report.balanced_accuracy == 0.5
    assert s.median_latency_s == pytest.approx(1e-3)
    none = evaluate_decider(_Always(None), suite)
    assert none.balanced_accuracy == 0.0
    assert none.suites[0].conditions[0].no_answer == 24
    policy = evaluate_decider(PolicyDecider(), suite)
    first, second = policy.suites[0].conditions
    assert first.accuracy == 1.0
    assert second.uncovered_states == 24  # "x" is not understood: context rules decide
    assert policy.to_dict()["suites"]["mini"]["conditions"][0]["id"] == "m1"


def test_evaluate_counts_contradictions_per_condition() -> None:
    suite = Suite(
        "c",
        (
            SuiteEntry(
                "Always wait when picking. Always change objective when the distance between "
                "the end effector of the robot and the current objective is > 0.4m. Otherwise "
                "withdraw.",
                "Always wait when picking. When placing and distance with the objective is "
                "> 0.4m, change objective. Otherwise always withdraw.",
            ),
        ),
    )
    condition = evaluate_decider(PolicyDecider(), suite).suites[0].conditions[0]
    assert condition.contradictory_states == 4  # picking x long band x 4 layouts
    assert condition.accuracy == 1.0  # resolved to the cautious WAIT


def test_load_suite_from_file(tmp_path: pytest.TempPathFactory) -> None:
    path = tmp_path / "mine.json"  # type: ignore[operator]
    path.write_text('[{"condition": "Always wait!", "reference": "Otherwise always wait."}]')
    suite = load_suite(path)
    assert suite.name == "mine" and suite.entries[0].reference == "Otherwise always wait."
    bad = tmp_path / "bad.json"  # type: ignore[operator]
    bad.write_text('{"conditions": 3}')
    with pytest.raises(ConfigError):
        load_suite(bad)
    with pytest.raises(ConfigError):
        load_suite(tmp_path / "missing.json")  # type: ignore[operator]


def test_context_decider_baseline_on_builtin_suites() -> None:
    report = evaluate_decider(ContextRulesDecider(), list(BUILTIN_SUITES))
    assert 0.0 < report.balanced_accuracy < 0.7  # ignoring the condition is far from the labels


# --------------------------------------------------------------------------- cycle


def test_should_redecide_after_two_seconds() -> None:
    assert not should_redecide(1.99)
    assert should_redecide(2.0)
    with pytest.raises(InvalidInputError):
        should_redecide(float("nan"))


class _Scripted(Decider):
    def __init__(self, answers: list[Decision | None]) -> None:
        self.answers = answers
        self.calls = 0

    def decide(self, context: DecisionContext) -> DecisionOutcome:
        self.calls += 1
        return DecisionOutcome(self.answers.pop(0), "test")


def test_cycle_redecides_every_two_seconds_while_waiting() -> None:
    decider = _Scripted([None, W, D])
    cycle = DecisionCycle(decider)
    ctx = _ctx()
    first = cycle.tick(ctx, 10.0)
    assert first is not None and first.decision is W and not first.redecision  # no answer -> WAIT
    assert cycle.tick(ctx, 11.0) is None
    second = cycle.tick(ctx, 12.0)
    assert second is not None and second.redecision and second.decision is W
    third = cycle.tick(ctx, 14.5)
    assert third is not None and third.decision is D
    assert cycle.tick(ctx, 30.0) is None  # withdrawing: no re-decision
    assert cycle.tick(None, 31.0) is None and cycle.current is None  # the arm moves again
    assert decider.calls == 3
    with pytest.raises(InvalidInputError):
        DecisionCycle(decider, redecide_after_s=0.0)


class _Broken(Decider):
    kind = "broken"

    def decide(self, context: DecisionContext) -> DecisionOutcome:
        raise RuntimeError("a decider bug")


def test_cycle_turns_a_raising_decider_into_no_answer() -> None:
    event = DecisionCycle(_Broken()).tick(_ctx(), 0.0)
    assert event is not None and event.decision is W  # the documented no-answer fallback
    assert event.outcome.decision is None and "RuntimeError" in event.outcome.reason


def test_cycle_with_context_rules_stops_waiting_after_five_seconds() -> None:
    # close to the objective (0.1 m) and no closer block: Prompt 3 says wait, for 5 s at most
    ctx = _ctx(end_effector=(0.4, -0.3, 0.15), blocks=())
    cycle = DecisionCycle(ContextRulesDecider())
    decisions = []
    for t in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0):
        event = cycle.tick(ctx.with_time_stopped(t), t)
        decisions.append(None if event is None else event.decision)
    assert decisions == [W, None, W, None, W, None, D, None, None]


def test_bad_reference_is_reported_before_the_decider_is_asked() -> None:
    decider = _Scripted([W] * 100)
    suite = Suite(
        "mixed",
        (
            SuiteEntry("Always wait!", "Otherwise always wait.", "ok"),
            SuiteEntry("Wait a bit", "wait a bit", "bad"),
        ),
    )
    with pytest.raises(ConfigError, match="'mixed', condition bad"):
        evaluate_decider(decider, suite)
    assert decider.calls == 0  # no model paid for a suite that cannot be scored


def test_no_answers_are_explained() -> None:
    suite = Suite("one", (SuiteEntry("Always wait!", "Otherwise always wait.", "w"),))
    report = evaluate_decider(_Always(None), suite)
    condition = report.suites[0].conditions[0]
    assert condition.no_answer == 24 and condition.no_answer_reason == "no reason given"
    assert report.notes and report.notes[0].startswith("24 of 24 decisions gave no answer")
    assert report.to_dict()["notes"] == list(report.notes)
    assert evaluate_decider(_Always(W), suite).notes == ()


class _Raising(Decider):
    kind = "raising"

    def decide(self, context: DecisionContext) -> DecisionOutcome:
        raise RuntimeError("a bug in somebody's decider")


def test_a_failed_model_compilation_is_no_answer_in_every_state() -> None:
    from gptally.llm.testing import FunctionLLM

    text = "Always wait when picking. Otherwise always withdraw."
    suite = Suite("s", (SuiteEntry(text, text, "a"),))
    report = evaluate_decider(PolicyDecider(FunctionLLM(lambda m, s: "not json")), suite)
    condition = report.suites[0].conditions[0]
    assert condition.compile_failed and condition.no_answer == 24
    assert condition.predictions == (None,) * 24 and condition.balanced_accuracy == 0.0
    assert "could not compile" in condition.no_answer_reason
    assert report.compile_failures == (("s", "a"),) and report.median_latency_s is None
    assert any("could not compile 1 condition(s) (s/a)" in n for n in report.notes)
    # the offline compiler's own reading is the method's answer, never "no answer"
    offline = evaluate_decider(PolicyDecider(), suite).suites[0].conditions[0]
    assert not offline.compile_failed and offline.no_answer == 0
    raising = evaluate_decider(_Raising(), suite).suites[0].conditions[0]
    assert raising.no_answer == 24 and "RuntimeError" in raising.no_answer_reason
