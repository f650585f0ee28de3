"""Typed intents at the language boundary (gptally.intents)."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel, ValidationError

from gptally.errors import InvalidInputError, ParseError
from gptally.intents import (
    Direction,
    ObjectCriterion,
    ObjectQuery,
    Point3,
    Reference,
    Relation,
    Route,
    SafetyPerception,
    SpatialMove,
    Topic,
    WithdrawRequest,
    parse_structured,
    structured_output,
)

INTENTS: list[type[BaseModel]] = [SafetyPerception, Route, WithdrawRequest, ObjectQuery]


def test_safety_perception_bounds() -> None:
    assert SafetyPerception(gpt_factor=0.0).gpt_factor == 0.0
    assert SafetyPerception(gpt_factor=2).gpt_factor == 2.0
    for bad in (-0.01, 2.01, math.nan, math.inf, "high"):
        with pytest.raises(ValidationError):
            SafetyPerception(gpt_factor=bad)  # type: ignore[arg-type]
    with pytest.raises(ValidationError):
        SafetyPerception(gpt_factor=1.0, extra=1)  # type: ignore[call-arg]


def test_topic_values_and_prompt1_numbers() -> None:
    assert [str(t) for t in Topic] == ["safety", "condition", "withdraw", "objective", "none"]
    assert [t.value for t in Topic] == [str(t) for t in Topic]
    assert [t.choice for t in Topic] == [1, 2, 3, 4, 5]
    assert all(Topic.from_choice(t.choice) is t for t in Topic)
    assert Topic("withdraw") is Topic.WITHDRAW and Topic.SAFETY == "safety"
    for bad in (0, 6, True, 2.0):
        with pytest.raises(InvalidInputError):
            Topic.from_choice(bad)  # type: ignore[arg-type]
    assert Route(topic="objective").topic is Topic.OBJECTIVE  # type: ignore[arg-type]


def test_withdraw_request_is_moves_xor_point() -> None:
    left = SpatialMove(direction=Direction.LEFT)
    assert left.reference is Reference.USER
    WithdrawRequest(moves=(left,))
    WithdrawRequest(point=Point3(x=0.3, y=-0.2, z=0.4))
    with pytest.raises(ValidationError):
        WithdrawRequest()
    with pytest.raises(ValidationError):
        WithdrawRequest(moves=(left,), point=Point3(x=0.3, y=-0.2, z=0.4))


def test_withdraw_request_rejects_contradictions() -> None:
    def move(d: Direction, r: Reference = Reference.USER) -> SpatialMove:
        return SpatialMove(direction=d, reference=r)

    with pytest.raises(ValidationError):
        WithdrawRequest(moves=(move(Direction.LEFT), move(Direction.RIGHT)))
    with pytest.raises(ValidationError):
        WithdrawRequest(moves=(move(Direction.HIGHER), move(Direction.LOWER)))
    with pytest.raises(ValidationError):
        WithdrawRequest(moves=(move(Direction.CLOSER), move(Direction.FURTHER)))
    # closer to the stack but further from me is a consistent request
    WithdrawRequest(
        moves=(move(Direction.CLOSER, Reference.STACK), move(Direction.FURTHER, Reference.USER))
    )


def test_points_and_distances_are_bounded() -> None:
    with pytest.raises(ValidationError):
        Point3(x=11.0, y=0.0, z=0.0)
    with pytest.raises(ValidationError):
        Point3(x=math.nan, y=0.0, z=0.0)
    with pytest.raises(ValidationError):
        SpatialMove(direction=Direction.LEFT, distance_m=0.0)
    assert Point3(x=0.1, y=0.2, z=0.3).as_tuple() == (0.1, 0.2, 0.3)


def test_object_query() -> None:
    query = ObjectQuery(
        criteria=(
            ObjectCriterion(relation=Relation.RIGHT_OF),
            ObjectCriterion(relation=Relation.CLOSE_TO, reference=Reference.USER),
        )
    )
    assert len(query.criteria) == 2 and query.index is None
    assert ObjectQuery(index=3).index == 3
    with pytest.raises(ValidationError):
        ObjectQuery()
    with pytest.raises(ValidationError):
        ObjectQuery(index=0)


def _walk(node: Any) -> list[dict[str, Any]]:
    found: list[dict[str, Any]] = []
    if isinstance(node, dict):
        if node.get("type") == "object" and "properties" in node:
            found.append(node)
        for value in node.values():
            found += _walk(value)
    elif isinstance(node, list):
        for value in node:
            found += _walk(value)
    return found


@pytest.mark.parametrize("model", INTENTS, ids=lambda m: m.__name__)
def test_structured_output_schema_is_strict(model: type[BaseModel]) -> None:
    request = structured_output(model)
    assert request.name == model.__name__ and request.strict
    json.dumps(request.schema)  # serialisable for the request body
    objects = _walk(dict(request.schema))
    assert objects, "the schema describes at least one object"
    for node in objects:
        assert node["additionalProperties"] is False
        assert set(node["required"]) == set(node["properties"])
    assert "default" not in json.dumps(request.schema)
    loose = structured_output(model, strict=False)
    assert loose.schema == model.model_json_schema()


EXAMPLES: list[BaseModel] = [
    SafetyPerception(gpt_factor=1.5),
    Route(topic=Topic.CONDITION),
    WithdrawRequest(
        moves=(SpatialMove(direction=Direction.LEFT, reference=Reference.STACK, distance_m=0.1),)
    ),
    WithdrawRequest(point=Point3(x=0.3, y=-0.2, z=0.4)),
    ObjectQuery(criteria=(ObjectCriterion(relation=Relation.BETWEEN, exclude=True),)),
]


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: type(e).__name__)
def test_parse_structured_round_trip(example: BaseModel) -> None:
    model = type(example)
    assert parse_structured(model, example.model_dump_json()) == example
    fenced = f"```json\n{example.model_dump_json()}\n```"
    assert parse_structured(model, fenced) == example


@pytest.mark.parametrize(
    "text", ["", "[1.5]", "{", '{"gpt_factor": 3}', '{"gpt_factor": "NaN"}', '{"x": 1}', "null"]
)
def test_parse_structured_rejects_invalid_answers(text: str) -> None:
    with pytest.raises(ParseError):
        parse_structured(SafetyPerception, text)


@settings(max_examples=120, deadline=None)
@given(
    st.one_of(
        st.text(max_size=200),
        st.recursive(
            st.none() | st.booleans() | st.floats() | st.text(max_size=10),
            lambda inner: (
                st.lists(inner, max_size=3)
                | st.dictionaries(
                    st.sampled_from(["gpt_factor", "topic", "moves", "point", "criteria", "x"]),
                    inner,
                    max_size=3,
                )
            ),
            max_leaves=8,
        ).map(json.dumps),
    )
)
def test_parse_structured_only_raises_parse_error(text: str) -> None:
    for model in INTENTS:
        try:
            result = parse_structured(model, text)
        except ParseError:
            continue
        assert isinstance(result, model)
        if isinstance(result, SafetyPerception):
            assert 0.0 <= result.gpt_factor <= 2.0
