"""Tests of the workspace W and of constraint satisfaction (Section 3.7, Eq. 3.12-3.15)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gptally.constraints import (
    Constraints,
    Fallback,
    GoToObject,
    GoToParking,
    GoToPoint,
    Rule,
    Stay,
)
from gptally.errors import ParameterError
from gptally.safety_index import speed_scale
from gptally.workspace import (
    DEFAULT_PARKING,
    UR5E_WORKSPACE,
    Workspace,
    WorkspaceViolation,
    angle_between,
    withdrawal_angle,
)

ROBOT = (0.45, 0.10, 0.30)
OBSTACLE = (0.60, 0.10, 0.30)  # the hand, in +x of the end effector
OBJECTS = ((0.3, -0.3, 0.1), (0.4, 0.2, 0.1), (0.2, 0.35, 0.1))
C = Constraints()

coord = st.floats(-2.0, 2.0, allow_nan=False)
points = st.tuples(coord, coord, coord)


# ------------------------------------------------------------------ workspace W


def test_default_parking_is_in_w() -> None:
    assert UR5E_WORKSPACE.contains(DEFAULT_PARKING)
    assert DEFAULT_PARKING in UR5E_WORKSPACE


@pytest.mark.parametrize(
    ("point", "violation"),
    [
        ((0.0, 0.9, 0.5), WorkspaceViolation.REACH),  # 0.92 m from the shoulder
        ((0.3, -0.3, 0.2), WorkspaceViolation.HEIGHT),  # z must be > 0.2 (Prompt 5)
        ((0.3, -0.3, 0.05), WorkspaceViolation.HEIGHT),
        ((0.05, 0.05, 0.5), WorkspaceViolation.BASE_KEEPOUT),
        ((0.6, 0.1, 0.4), WorkspaceViolation.USER_KEEPOUT),  # 0.14 m from the user's axis
        ((math.nan, 0.0, 0.4), WorkspaceViolation.NOT_FINITE),
        ((math.inf, 0.0, 0.4), WorkspaceViolation.NOT_FINITE),
    ],
)
def test_each_rule_of_w(point: tuple[float, float, float], violation: WorkspaceViolation) -> None:
    assert violation in UR5E_WORKSPACE.violations(point)
    assert not UR5E_WORKSPACE.contains(point)


def test_w_rejects_what_is_not_a_point() -> None:
    for value in ("[x: 0.3, y: 0, z: 0.4]", (0.3, 0.0), (0.3, 0.0, 0.4, 1.0), None, 3.0):
        assert UR5E_WORKSPACE.violations(value) == (WorkspaceViolation.NOT_FINITE,)  # type: ignore[arg-type]
    assert "abc" not in UR5E_WORKSPACE


@given(points)
def test_w_matches_its_definition(p: tuple[float, float, float]) -> None:
    x, y, z = p
    inside = (
        math.dist(p, (0.0, 0.0, 0.1625)) <= 0.85
        and z > 0.2
        and math.hypot(x, y) >= 0.15
        and math.hypot(x - 0.7, y) >= 0.30
    )
    assert UR5E_WORKSPACE.contains(p) == inside


def test_user_keepout_follows_the_user() -> None:
    point = (0.3, -0.4, 0.4)
    assert UR5E_WORKSPACE.contains(point)
    moved = UR5E_WORKSPACE.with_user((0.35, -0.5, 0.1))
    assert WorkspaceViolation.USER_KEEPOUT in moved.violations(point)


@pytest.mark.parametrize(
    "kwargs",
    [{"reach": 0.0}, {"reach": math.nan}, {"base_keepout_radius": -0.1}, {"user_position": (1, 2)}],
)
def test_workspace_rejects_bad_parameters(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        Workspace(**kwargs)  # type: ignore[arg-type]


@given(points, points)
def test_angle_matches_eq_3_9(a: tuple[float, float, float], b: tuple[float, float, float]) -> None:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-6 or nb < 1e-6:
        return
    expected = math.acos(float(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0)))
    assert angle_between(a, b) == pytest.approx(expected, abs=1e-6)


def test_angle_is_nan_for_a_zero_vector() -> None:
    assert math.isnan(angle_between((0, 0, 0), (1, 0, 0)))
    assert math.isnan(withdrawal_angle(ROBOT, ROBOT, OBSTACLE))  # d_new = 0
    assert withdrawal_angle((0.3, 0.1, 0.3), ROBOT, OBSTACLE) == pytest.approx(math.pi)


# ------------------------------------------------------------------ Eq. 3.12


def test_a_real_object_is_accepted() -> None:
    checked = C.object_choice(1, OBJECTS, ROBOT, si=0.95)
    assert checked.command == GoToObject(1, OBJECTS[1], speed_scale(0.95))
    assert checked.command.box_number == 2
    assert checked.accepted and checked.fallbacks == ()


@pytest.mark.parametrize("choice", [3, -1, 99, True, (0.9, 0.9, 0.1), (0.3, -0.3, 0.15)])
def test_an_object_that_is_not_there_means_stay(choice: object) -> None:
    checked = C.object_choice(choice, OBJECTS, ROBOT, si=0.95)  # type: ignore[arg-type]
    assert checked.command == Stay(ROBOT)
    assert checked.command.speed_scale == 0.0
    assert checked.rules == (Rule.OBJECT_NOT_REMAINING,)
    assert checked.fallbacks[0].rejected == choice
    assert checked.fallbacks[0].used == ROBOT


def test_an_object_proposed_by_position_is_matched_within_tolerance() -> None:
    checked = C.object_choice((0.305, -0.3, 0.1), OBJECTS, ROBOT, si=0.95)
    assert isinstance(checked.command, GoToObject)
    assert checked.command.index == 0
    assert checked.command.position == OBJECTS[0]


def test_a_nan_object_is_not_a_real_object() -> None:
    objects = ((math.nan, 0.0, 0.1), *OBJECTS)
    assert C.object_choice(0, objects, ROBOT, si=0.95).rules == (Rule.OBJECT_NOT_REMAINING,)
    assert isinstance(C.object_choice(1, objects, ROBOT, si=0.95).command, GoToObject)


def test_no_answer_means_stay() -> None:
    checked = C.object_choice(None, OBJECTS, ROBOT, si=0.95, raw="hmm", no_answer_reason="x")
    assert checked.command == Stay(ROBOT)
    assert checked.fallbacks == (Fallback(Rule.NO_ANSWER, "hmm", ROBOT, "x"),)


# ------------------------------------------------------------------ Eq. 3.13 / 3.14


def test_a_point_in_w_away_from_the_obstacle_is_accepted() -> None:
    point = (0.3, -0.1, 0.4)
    checked = C.intermediate_point(point, ROBOT, OBSTACLE, si=1.0)
    assert checked.command == GoToPoint(point, 1.0)
    assert checked.accepted


@pytest.mark.parametrize(
    ("point", "detail"),
    [((0.3, -0.1, 0.15), "height"), ((0.0, 0.0, 0.5), "base_keepout"), ((0.0, 0.0, 5.0), "reach")],
)
def test_eq_3_13_outside_w_goes_to_parking(point: tuple[float, ...], detail: str) -> None:
    checked = C.intermediate_point(point, ROBOT, OBSTACLE, si=1.0)
    assert checked.command == GoToParking(DEFAULT_PARKING, 1.0)
    assert checked.rules == (Rule.OUTSIDE_WORKSPACE,)
    assert checked.fallbacks[0].rejected == point
    assert checked.fallbacks[0].used == DEFAULT_PARKING
    assert detail in checked.fallbacks[0].detail


def test_eq_3_14_inside_w_but_within_the_angle_goes_to_parking() -> None:
    point = (0.5, 0.4, 0.35)  # in W, but d_new has a +x component, like d_obs
    assert UR5E_WORKSPACE.contains(point)
    assert withdrawal_angle(point, ROBOT, OBSTACLE) < math.pi / 2
    checked = C.intermediate_point(point, ROBOT, OBSTACLE, si=1.0)
    assert checked.command == GoToParking(DEFAULT_PARKING, 1.0)
    assert checked.rules == (Rule.ANGLE_LIMIT,)


def test_phi_lim_is_configurable() -> None:
    point = (0.45, -0.3, 0.3)  # d_new is perpendicular to d_obs: phi_new = pi/2
    strict = Constraints(phi_lim=2.0)
    loose = Constraints(phi_lim=1.0)
    assert strict.intermediate_point(point, ROBOT, OBSTACLE, 1.0).rules == (Rule.ANGLE_LIMIT,)
    assert loose.intermediate_point(point, ROBOT, OBSTACLE, 1.0).accepted


def test_unknown_obstacle_means_parking() -> None:
    checked = C.intermediate_point((0.3, -0.1, 0.4), ROBOT, (math.nan, 0, 0), si=1.0)
    assert checked.command == GoToParking(DEFAULT_PARKING, 1.0)
    assert checked.rules == (Rule.ANGLE_LIMIT,)


def test_a_moved_parking_is_checked_like_a_point() -> None:
    ok = C.parking_target((0.3, -0.1, 0.4), ROBOT, OBSTACLE, si=1.0)
    assert ok.command == GoToParking((0.3, -0.1, 0.4), 1.0, moved=True)
    bad = C.parking_target((0.3, -0.1, -1.0), ROBOT, OBSTACLE, si=1.0)
    assert bad.command == GoToParking(DEFAULT_PARKING, 1.0, moved=False)


def test_constraints_reject_a_parking_outside_w() -> None:
    with pytest.raises(ParameterError):
        Constraints(parking=(0.3, 0.0, 0.1))
    with pytest.raises(ParameterError):
        Constraints(phi_lim=4.0)


# ------------------------------------------------------------------ Eq. 3.15


@settings(max_examples=200)
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True))
def test_eq_3_15_never_exceeds_m_si(si: float, requested: float) -> None:
    scale, fallback = C.speed(si, requested)
    assert 0.0 <= scale <= 1.0
    if not math.isfinite(si):
        assert scale == 0.0 and fallback is not None and fallback.rule is Rule.INVALID_STATE
    else:
        assert scale <= speed_scale(si)
        if math.isfinite(requested) and requested >= 1.0:
            assert scale == speed_scale(si)


def test_speed_is_m_si_and_a_larger_request_is_reported() -> None:
    assert 0.0 < speed_scale(0.5) < 1.0
    assert C.speed(0.5, requested=0.1) == (0.1, None)
    scale, fallback = C.speed(0.5, requested=1.0)
    assert scale == speed_scale(0.5)
    assert fallback == Fallback(Rule.SPEED_LIMIT, 1.0, scale, "lowered to m(SI)")


def test_stopped_arm_gets_zero_speed_on_every_command() -> None:
    si = 0.1  # DS = 0.9 > 0.8: stopped
    assert speed_scale(si) == 0.0
    assert C.object_choice(0, OBJECTS, ROBOT, si).command.speed_scale == 0.0
    assert C.intermediate_point((0.3, -0.1, 0.4), ROBOT, OBSTACLE, si).command.speed_scale == 0.0


def test_nan_si_means_stay() -> None:
    for checked in (
        C.object_choice(0, OBJECTS, ROBOT, math.nan),
        C.intermediate_point((0.3, -0.1, 0.4), ROBOT, OBSTACLE, math.nan),
    ):
        assert isinstance(checked.command, Stay)
        assert checked.rules == (Rule.INVALID_STATE,)


def test_a_broken_speed_function_means_stop() -> None:
    def nan_scale(si: float) -> float:
        return math.nan

    def raising(si: float) -> float:
        raise ValueError("boom")

    for fn in (nan_scale, raising):
        c = Constraints(speed_scale_fn=fn)
        assert c.speed(0.9)[0] == 0.0
        assert isinstance(c.object_choice(0, OBJECTS, ROBOT, 0.9).command, Stay)
    too_fast = Constraints(speed_scale_fn=lambda si: 7.0)
    assert too_fast.speed(0.9)[0] == 1.0


def test_is_admissible_rejects_what_the_rules_reject() -> None:
    assert C.is_admissible(Stay(ROBOT), OBJECTS, ROBOT, OBSTACLE, 0.9)
    assert C.is_admissible(GoToParking(DEFAULT_PARKING, 0.0), OBJECTS, ROBOT, OBSTACLE, 0.1)
    assert not C.is_admissible(GoToParking(DEFAULT_PARKING, 1.0), OBJECTS, ROBOT, OBSTACLE, 0.1)
    assert not C.is_admissible(GoToObject(7, (0.0, 0.0, 0.0), 0.0), OBJECTS, ROBOT, OBSTACLE, 0.1)
    assert not C.is_admissible(GoToPoint((0.5, 0.4, 0.35), 0.0), OBJECTS, ROBOT, OBSTACLE, 0.1)
    assert not C.is_admissible(Stay(ROBOT, 0.5), OBJECTS, ROBOT, OBSTACLE, 1.0)


def test_scaling_by_si_alone_is_not_a_fallback() -> None:
    si = 0.5
    assert speed_scale(si) < 1.0
    assert C.speed(si) == (speed_scale(si), None)
    checked = C.intermediate_point((0.3, -0.1, 0.4), ROBOT, OBSTACLE, si)
    assert checked.fallbacks == () and checked.command.speed_scale == speed_scale(si)
    assert C.speed(np.float32(0.5))[0] == speed_scale(float(np.float32(0.5)))
    assert C.speed("0.5")[1] is not None  # type: ignore[arg-type]


def test_the_user_may_walk_up_to_the_parking_position() -> None:
    near = C.with_user((0.35, 0.05, 0.1))  # the user now stands next to P_parking
    assert near.parking == C.parking and not near.parking_is_clear
    assert C.parking_is_clear
    assert WorkspaceViolation.USER_KEEPOUT in near.workspace.violations((0.3, -0.1, 0.4))
    rejected = near.intermediate_point((0.3, -0.1, 0.4), ROBOT, OBSTACLE, 1.0)
    assert rejected.rules == (Rule.OUTSIDE_WORKSPACE,)
    assert rejected.command == GoToParking(near.parking, 1.0)


def test_checked_records_are_json_for_the_event_log() -> None:
    import json

    checked = C.intermediate_point((math.nan, 0.0, 0.4), ROBOT, OBSTACLE, 1.0, raw="[x: nan]")
    record = json.loads(json.dumps(checked.to_dict(), allow_nan=False))
    assert record["command"] == {
        "kind": "go_to_parking",
        "point": list(DEFAULT_PARKING),
        "speed_scale": 1.0,
        "moved": False,
    }
    assert record["fallbacks"][0]["rule"] == "eq_3_13_workspace"
    assert record["fallbacks"][0]["rejected"] == ["nan", 0.0, 0.4]
    assert record["accepted"] is False and record["raw"] == "[x: nan]"
    stay = C.object_choice(5, OBJECTS, ROBOT, 1.0).to_dict()
    assert stay["command"]["kind"] == "stay" and stay["fallbacks"][0]["rejected"] == 5
