"""Prompts 1-6 of the thesis as versioned templates (gptally.prompts)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gptally.errors import ConfigError, InvalidInputError
from gptally.llm.base import ChatMessage
from gptally.parsing import parse_point
from gptally.prompts import (
    PROMPTS,
    PromptRegistry,
    PromptTemplate,
    format_distance,
    format_duration,
    format_number,
    format_point,
    render_decision,
    render_full_withdrawal,
    render_gpt_factor,
    render_modified_withdrawal,
    render_objective,
    render_router,
)


def _text(messages: list[ChatMessage]) -> str:
    return "\n\n".join(m.content for m in messages)


def _decision_example(**overrides: object) -> list[ChatMessage]:
    # the state printed in Appendix 8.3 (Prompt 3)
    kwargs: dict[str, object] = dict(
        picking=True,
        objective=(-0.5, 0.0, 0.1),
        end_effector=(-0.4, 0.0, 0.1),
        remaining_blocks=[(-0.45, 0.05, 0.1)],
        time_stopped_s=2.0,
        condition="Always wait !",
    )
    kwargs.update(overrides)
    return render_decision(**kwargs)  # type: ignore[arg-type]


RENDERERS = {
    "router": lambda: render_router("I am very confident around robots"),
    "gpt_factor": lambda: render_gpt_factor("Very confident around robots"),
    "decision": _decision_example,
    "modified_withdrawal": lambda: render_modified_withdrawal(
        request="Move toward the left side of the stack!", parking_position=(0.3, 0.0, 0.4)
    ),
    "full_withdrawal": lambda: render_full_withdrawal(
        request="Move toward the left side of the stack!",
        end_effector=(0.1, 0.1, 0.3),
        obstacle_position=(0.2, 0.2, 0.3),
    ),
    "objective": lambda: render_objective(
        request="Take a block between the robot and me!",
        boxes=[(-0.45, 0.05, 0.1), (0.3, -0.2, 0.1), (0.5, 0.2, 0.1)],
        end_effector=(-0.4, 0.0, 0.1),
    ),
}


# --------------------------------------------------------------------------- format
def test_format_matches_the_thesis() -> None:
    assert format_point((0.3, 0.0, 0.4)) == "[x: 0.3m, y: 0.0m, z: 0.4m]"
    assert format_point((-0.45, 0.05, 0.1)) == "[x: -0.45m, y: 0.05m, z: 0.1m]"
    assert format_distance(math.dist((-0.45, 0.05, 0.1), (-0.4, 0.0, 0.1))) == "0.07m"
    assert format_duration(2.0) == "2.0s"
    assert format_number(-0.0001) == "0.0"
    assert format_number(1) == "1.0"


@pytest.mark.parametrize("bad", [(0.1, 0.2), (0.1, 0.2, 0.3, 0.4), "abc", (math.nan, 0, 0)])
def test_format_point_rejects_bad_points(bad: object) -> None:
    with pytest.raises(InvalidInputError):
        format_point(bad)  # type: ignore[arg-type]


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(-9.9, 9.9, allow_nan=False)] * 3))
def test_formatted_point_parses_back(point: tuple[float, float, float]) -> None:
    parsed = parse_point(format_point(point))
    for got, want in zip(parsed.as_tuple(), point, strict=True):
        assert abs(got - want) <= 0.005 + 1e-12


# --------------------------------------------------------------------------- registry
def test_registry_holds_the_six_thesis_prompts() -> None:
    assert set(PROMPTS) == {*RENDERERS, "withdraw_intent", "object_intent"}
    versions = PROMPTS.versions()
    assert {name: versions[name] for name in RENDERERS} == dict.fromkeys(RENDERERS, "thesis-1")
    assert versions["withdraw_intent"] == versions["object_intent"] == "gptally-1"
    for name in RENDERERS:
        template = PROMPTS[name]
        assert template.key == f"{name}@thesis-1"
        assert PROMPTS[template.key] is template
        assert template.source.startswith("Appendix 8.")
    assert "gpt_factor@thesis-1" in PROMPTS.keys_with_versions()


def test_registry_rejects_duplicates_and_unknown_names() -> None:
    registry = PromptRegistry()
    template = PromptTemplate("x", "v1", "test", render_router)
    registry.register(template)
    with pytest.raises(ConfigError):
        registry.register(PromptTemplate("x", "v1", "test", render_router))
    registry.register(PromptTemplate("x", "v2", "test", render_gpt_factor))
    assert registry["x"].version == "v2"
    assert registry["x@v1"] is template
    assert registry.get("nope") is None
    with pytest.raises(KeyError):
        registry["nope"]


@pytest.mark.parametrize("name", sorted(RENDERERS))
def test_rendering_is_deterministic_and_chat_shaped(name: str) -> None:
    first, second = RENDERERS[name](), RENDERERS[name]()
    assert first == second
    assert [m.role for m in first] == ["system", "user"]
    assert all(m.content and m.content == m.content.strip() for m in first)
    assert "$" not in _text(first)  # the thesis's LaTeX is rendered as plain text


def test_template_call_is_render() -> None:
    assert PROMPTS["router"]("hello") == render_router("hello")


# --------------------------------------------------------------------------- thesis text
def test_prompt1_router_text() -> None:
    text = _text(render_router("I am very confident around robots"))
    assert text.startswith(
        "You are a robot stack maker which has to interpret the message from a user and "
        "guess which action he is speaking about."
    )
    assert (
        "[4] Information on the direction where the robot should pick up a block (which block "
        "he should pick and/or where). If you believe that the input has absolutely nothing "
        "to do with any of these answers, please send [5]." in text
    )
    assert "The message of the user is: I am very confident around robots" in text
    assert text.endswith("[x] where x is the number of the action.")


def test_prompt2_gpt_factor_text() -> None:
    text = _text(render_gpt_factor("Very confident around robots"))
    assert (
        "For example, Safety Index = 1.0 is a totally neutral use, someone who is confident "
        "could be safety index = 0.8 and someone who is not confident could be safety index "
        "= 1.2." in text
    )
    assert "The way the user is feeling is: Very confident around robots" in text
    assert text.endswith(
        "only give me the new value in the format: [x] where x is the safety index and not "
        "any other text."
    )


def test_prompt3_reproduces_the_printed_state() -> None:
    text = _text(_decision_example())
    assert (
        "The robot (you) is currently trying to pick up a block. The position of the current "
        "objective block is: [x: -0.5m, y: 0.0m, z: 0.1m]. The robot has been stuck in this "
        "position for: 2.0s. There is currently 1 block left on the table ready to be picked "
        "up. The positions of the 1 objects are the following: box1: [x: -0.45m, y: 0.05m, "
        "z: 0.1m] dist = (0.07m), The distance between the end effector of the robot and the "
        "current objective is 0.1m. The robot is stuck because it is in a dangerous situation "
        "which prevents him from moving closer to the objective. The position of the "
        "end-effector is [x: -0.4m, y: 0.0m, z: 0.1m]." in text
    )
    assert "If you have been stuck in a situation for more than 5 seconds, you should not" in text
    assert "Special request from the user:\n\nAlways wait !" in text
    assert "wait [1], go to an intermediate location, and try again to go to the" in text


def test_prompt3_variants() -> None:
    placing = _text(_decision_example(picking=False, remaining_blocks=[], condition=None))
    assert "currently trying to place a block" in placing
    assert "There are currently 0 blocks left" in placing
    assert "The positions of the" not in placing
    assert "Special request from the user" not in placing
    many = _text(_decision_example(remaining_blocks=[(0.1, 0.1, 0.1)] * 3))
    assert "There are currently 3 blocks left" in many and "box3:" in many
    assert "human body part" not in many
    with_human = _text(_decision_example(human_position=(0.5, 0.1, 0.2)))
    assert "closest human body part is [x: 0.5m, y: 0.1m, z: 0.2m]" in with_human
    with pytest.raises(InvalidInputError):
        _decision_example(time_stopped_s=-1.0)
    with pytest.raises(InvalidInputError):
        _decision_example(end_effector=(0.1, math.inf, 0.0))


def test_prompt4_modified_withdrawal_text() -> None:
    text = _text(RENDERERS["modified_withdrawal"]())
    assert "The current position of the attraction point is: [x: 0.3m, y: 0.0m, z: 0.4m]." in text
    assert "The user is located in [x: 0.7m, y: 0.0m, z: 0.1m]." in text
    assert "There is a stack located in: [x: 0.3m, y: 0.3m, z: 0.1m]." in text
    assert "If the user asks to move more to the left, y should decrease." in text
    assert "in addition to the angle requirement: Move toward the left side of the stack!" in text
    assert "[x: XXX, y: XXX, z: XXX] where XXX are the actual value" in text


def test_prompt5_full_withdrawal_computes_the_obstacle_direction() -> None:
    text = _text(RENDERERS["full_withdrawal"]())
    assert "The current obstacle direction is: [x: 0.1m, y: 0.1m, z: 0.0m]." in text
    assert "The position of the end-effector is: [x: 0.1m, y: 0.1m, z: 0.3m]." in text
    assert "The position of the obstacle is: [x: 0.2m, y: 0.2m, z: 0.3m]." in text
    assert "between the end-effector and the obstacle is: 0.14m." in text
    assert "should be bigger than 1.57 rad. In other words" in text
    assert "which must be bigger than 0.2m." in text
    other = _text(
        render_full_withdrawal(
            request="up",
            end_effector=(0.1, 0.1, 0.3),
            obstacle_position=(0.2, 0.2, 0.3),
            phi_lim_rad=2.0,
        )
    )
    assert "bigger than 2.0 rad" in other
    with pytest.raises(InvalidInputError):
        render_full_withdrawal(
            request="up", end_effector=(0, 0, 0), obstacle_position=(1, 0, 0), phi_lim_rad=4.0
        )


def test_prompt6_lists_every_box_with_its_distance() -> None:
    text = _text(RENDERERS["objective"]())
    assert (
        "box1: [x: -0.45m, y: 0.05m, z: 0.1m] dist = (0.07m), box2: [x: 0.3m, y: -0.2m, "
        "z: 0.1m] dist = (0.73m), box3:" in text
    )
    assert "The request of the user that you must apply for your decision is: Take a block" in text
    assert text.endswith("[x] where x is the number of the box.")
    with pytest.raises(InvalidInputError):
        render_objective(request="any", boxes=[], end_effector=(0, 0, 0))


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=200))
def test_user_text_is_inserted_verbatim(words: str) -> None:
    assert f"The way the user is feeling is: {words.strip()}" in _text(render_gpt_factor(words))
    assert f"The message of the user is: {words.strip()}" in _text(render_router(words))


def test_non_string_text_is_rejected() -> None:
    with pytest.raises(InvalidInputError):
        render_gpt_factor(1.5)  # type: ignore[arg-type]
