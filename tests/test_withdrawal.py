"""Tests of h2, the withdrawal (Section 3.6.1, Alg. 5, Eq. 3.6-3.10)."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gptally.constraints import Constraints, GoToParking, GoToPoint, Rule
from gptally.errors import InvalidInputError, LLMTimeoutError, ParameterError
from gptally.intents import Point3, SpatialMove, WithdrawRequest
from gptally.llm.testing import ScriptedLLM
from gptally.robot import UR5e
from gptally.withdrawal import (
    DisengageReason,
    VirtualForceWithdrawal,
    WithdrawalMethod,
    WithdrawalParams,
    WithdrawalScene,
    afull_llm_withdrawal,
    amodified_withdrawal_llm,
    check_full_llm_answer,
    damped_pseudo_inverse,
    full_llm_withdrawal,
    modified_withdrawal_intent,
    modified_withdrawal_llm,
    move_parking,
    plan_withdrawal,
    virtual_forces,
)
from gptally.workspace import DEFAULT_PARKING, withdrawal_angle

ARM = UR5e()
Q0 = np.array(ARM.home, dtype=float)
X0 = ARM.tcp_position(Q0)
HUMAN = X0 + np.array([0.15, 0.0, 0.0])  # a hand 15 cm in front of the end effector
SCENE = WithdrawalScene(
    robot_position=(float(X0[0]), float(X0[1]), float(X0[2])),
    obstacle_position=(float(HUMAN[0]), float(HUMAN[1]), float(HUMAN[2])),
)
C = Constraints()


# ------------------------------------------------------------------ Eq. 3.6


@settings(max_examples=60)
@given(
    st.tuples(*[st.floats(-1, 1)] * 3),
    st.tuples(*[st.floats(-1, 1)] * 3),
    st.tuples(*[st.floats(-1, 1)] * 3),
)
def test_forces_follow_eq_3_6(
    robot: tuple[float, ...], human: tuple[float, ...], park: tuple[float, ...]
) -> None:
    p = WithdrawalParams()
    f = virtual_forces(robot, human, robot, park, p)
    d = math.dist(robot, human)
    assert f.distance == pytest.approx(d)
    assert np.linalg.norm(f.human) == pytest.approx(p.human_force * math.exp(-d / p.force_range))
    if d > 1e-6:  # repulsion points from the human to the robot
        assert np.dot(f.human, np.subtract(robot, human)) >= 0.0
    if math.dist(robot, park) > 1e-6:
        assert np.linalg.norm(f.parking) == pytest.approx(p.parking_force)
        assert np.dot(f.parking, np.subtract(park, robot)) > 0.0
    np.testing.assert_allclose(f.total, f.human + f.parking)


def test_contact_pushes_up() -> None:
    f = virtual_forces((0.3, 0, 0.3), (0.3, 0, 0.3), (0.3, 0, 0.3), (0.3, 0, 0.3))
    np.testing.assert_allclose(f.human, [0.0, 0.0, WithdrawalParams().human_force])
    np.testing.assert_allclose(f.parking, 0.0)


def test_forces_reject_nan() -> None:
    with pytest.raises(InvalidInputError):
        virtual_forces((math.nan, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 1))


def test_damped_pseudo_inverse() -> None:
    J = ARM.tcp_jacobian(Q0)[:3]
    lam = 0.05
    expected = J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(3))
    np.testing.assert_allclose(damped_pseudo_inverse(J, lam), expected, atol=1e-12)
    np.testing.assert_allclose(damped_pseudo_inverse(J, 0.0), np.linalg.pinv(J), atol=1e-9)


@pytest.mark.parametrize("field", ["mass", "force_range", "max_speed", "disengage_distance"])
def test_params_reject_non_positive(field: str) -> None:
    with pytest.raises(ParameterError):
        WithdrawalParams(**{field: 0.0})
    with pytest.raises(ParameterError):
        WithdrawalParams(**{field: math.nan})


# ------------------------------------------------------------------ Alg. 5


def test_withdrawal_moves_away_from_the_human_and_reaches_parking() -> None:
    w = VirtualForceWithdrawal(ARM)
    w.engage(Q0)
    q = Q0.copy()
    distances = [math.dist(X0, HUMAN)]
    for _ in range(5000):
        step = w.step(q, HUMAN, dt=0.002)
        if step.finished:
            break
        q = step.q
        distances.append(float(np.linalg.norm(ARM.tcp_position(q) - HUMAN)))
    assert step.finished
    assert step.reason in (DisengageReason.PARKING_REACHED, DisengageReason.DISPLACEMENT)
    assert distances[-1] > distances[0] + 0.1
    assert distances[50] > distances[0]  # the first motion is already away from the hand
    np.testing.assert_array_equal(w.place_back, Q0)  # Alg. 5 line 1: PlaceBack


def test_step_is_the_pseudo_inverse_of_the_new_velocity() -> None:
    w = VirtualForceWithdrawal(ARM)
    step = w.step(Q0, HUMAN, dt=0.002, speed_scale=0.5)
    J = ARM.tcp_jacobian(Q0)[:3]
    # q* = q + s J# V' dt, and J J# V' is close to V' (lambda is small away from singularities)
    np.testing.assert_allclose(step.qdot, 0.5 * damped_pseudo_inverse(J, 0.05) @ step.velocity)
    np.testing.assert_allclose(J @ step.qdot, 0.5 * step.velocity, atol=2e-3)
    np.testing.assert_allclose(step.q, Q0 + step.qdot * 0.002)
    dv = (step.forces.total / WithdrawalParams().mass) * 0.002  # V = 0 at engagement
    np.testing.assert_allclose(step.velocity, dv)


def test_speed_scale_zero_does_not_move_nor_wind_up() -> None:
    w = VirtualForceWithdrawal(ARM)
    for _ in range(100):
        step = w.step(Q0, HUMAN, dt=0.002, speed_scale=0.0)
        np.testing.assert_array_equal(step.q, Q0)
        assert not step.finished
    resumed = w.step(Q0, HUMAN, dt=0.002, speed_scale=1.0)
    fresh = VirtualForceWithdrawal(ARM).step(Q0, HUMAN, dt=0.002, speed_scale=1.0)
    np.testing.assert_allclose(resumed.velocity, fresh.velocity)  # no stored-up velocity


def test_speed_and_joint_limits_are_respected() -> None:
    params = WithdrawalParams(max_speed=0.05, human_force=50.0, damping=0.0)
    w = VirtualForceWithdrawal(ARM, params=params)
    q = Q0.copy()
    for _ in range(200):
        step = w.step(q, HUMAN, dt=0.002)
        if step.finished:
            break
        assert np.linalg.norm(step.velocity) <= 0.05 + 1e-12
        assert np.max(np.abs(step.qdot)) <= math.pi + 1e-9
        q = step.q


def test_disengage_when_the_human_is_far() -> None:
    w = VirtualForceWithdrawal(ARM)
    far = X0 + np.array([0.0, 0.0, 0.7])
    step = w.step(Q0, far, dt=0.002)
    assert step.finished and step.reason is DisengageReason.HUMAN_FAR
    np.testing.assert_array_equal(step.q, Q0)


def test_disengage_after_d_withdrawing() -> None:
    params = WithdrawalParams(withdrawing_distance=0.05)
    w = VirtualForceWithdrawal(ARM, parking=(0.3, -0.4, 0.5), params=params)
    q = Q0.copy()
    for _ in range(3000):
        step = w.step(q, HUMAN, dt=0.002)
        if step.finished:
            break
        q = step.q
    assert step.reason is DisengageReason.DISPLACEMENT
    assert np.linalg.norm(ARM.tcp_position(q) - X0) == pytest.approx(0.05, abs=0.01)


def test_disengage_at_parking() -> None:
    w = VirtualForceWithdrawal(ARM, parking=tuple(X0))
    step = w.step(Q0, HUMAN, dt=0.002)
    assert step.reason is DisengageReason.PARKING_REACHED


def test_step_rejects_bad_input() -> None:
    w = VirtualForceWithdrawal(ARM)
    with pytest.raises(InvalidInputError):
        w.step(Q0, (math.nan, 0, 0), dt=0.002)
    with pytest.raises(InvalidInputError):
        w.step(Q0, HUMAN, dt=0.0)
    with pytest.raises(InvalidInputError):
        w.step(np.full(6, math.nan), HUMAN, dt=0.002)


def test_apply_adopts_only_parking_commands() -> None:
    w = VirtualForceWithdrawal(ARM)
    w.apply(C.parking_target((0.3, -0.2, 0.4), SCENE.robot_position, SCENE.obstacle_position, 1.0))
    assert w.parking == pytest.approx((0.3, -0.2, 0.4))
    w.apply(
        C.intermediate_point((0.3, -0.3, 0.4), SCENE.robot_position, SCENE.obstacle_position, 1.0)
    )
    assert w.parking == pytest.approx((0.3, -0.2, 0.4))


# ------------------------------------------------------------------ modified withdrawal, geometry


def _request(*moves: SpatialMove) -> WithdrawRequest:
    return WithdrawRequest(moves=moves)


def test_move_left_decreases_y() -> None:
    p = move_parking(_request(SpatialMove(direction="left")), SCENE)
    assert p == pytest.approx((DEFAULT_PARKING[0], DEFAULT_PARKING[1] - 0.1, DEFAULT_PARKING[2]))
    p = move_parking(_request(SpatialMove(direction="right", distance_m=0.2)), SCENE)
    assert p == pytest.approx((0.3, 0.2, 0.4))


def test_left_of_the_stack_is_beside_the_stack() -> None:
    p = move_parking(_request(SpatialMove(direction="left", reference="stack")), SCENE)
    assert p is not None
    sx, sy, _ = SCENE.stack_position
    assert p == pytest.approx((sx, sy - 0.1, DEFAULT_PARKING[2]))


def test_closer_and_further_move_along_the_line() -> None:
    user = SCENE.user_position
    before = math.dist(DEFAULT_PARKING, user)
    closer = move_parking(_request(SpatialMove(direction="closer")), SCENE)
    further = move_parking(_request(SpatialMove(direction="further", distance_m=0.05)), SCENE)
    assert closer is not None and further is not None
    assert math.dist(closer, user) == pytest.approx(before - 0.1)
    assert math.dist(further, user) == pytest.approx(before + 0.05)
    huge = move_parking(_request(SpatialMove(direction="closer", distance_m=2.0)), SCENE)
    assert huge == pytest.approx(user)  # never past the reference


def test_combined_moves_and_explicit_point() -> None:
    p = move_parking(
        _request(SpatialMove(direction="higher"), SpatialMove(direction="left")), SCENE
    )
    assert p == pytest.approx((0.3, -0.1, 0.5))
    point = WithdrawRequest(point=Point3(x=0.2, y=-0.3, z=0.45))
    assert move_parking(point, SCENE) == (0.2, -0.3, 0.45)


def test_modified_withdrawal_intent_is_checked() -> None:
    ok = modified_withdrawal_intent(_request(SpatialMove(direction="left")), SCENE, C, 1.0)
    assert ok.command == GoToParking((0.3, -0.1, 0.4), 1.0, moved=True)
    low = modified_withdrawal_intent(
        _request(SpatialMove(direction="lower", distance_m=0.5)), SCENE, C, 1.0
    )
    assert low.command == GoToParking(DEFAULT_PARKING, 1.0)
    assert low.rules == (Rule.OUTSIDE_WORKSPACE,)
    none = modified_withdrawal_intent(None, SCENE, C, 1.0)
    assert none.command == GoToParking(DEFAULT_PARKING, 1.0) and none.rules == (Rule.NO_ANSWER,)


# ------------------------------------------------------------------ LLM-backed withdrawal


def test_modified_withdrawal_llm_renders_prompt_4_and_checks_the_answer() -> None:
    llm = ScriptedLLM(["**[x: 0.3m, y: -0.2m, z: 0.4m]**"])
    checked = modified_withdrawal_llm(llm, "Move to my left", SCENE, C, 1.0)
    assert checked.command == GoToParking((0.3, -0.2, 0.4), 1.0, moved=True)
    assert checked.prompt == "modified_withdrawal@thesis-1"
    assert checked.raw == "**[x: 0.3m, y: -0.2m, z: 0.4m]**"
    text = "\n".join(m.content for m in llm.calls[0].messages)
    assert "[x: 0.3m, y: 0.0m, z: 0.4m]" in text and "Move to my left" in text


def test_full_llm_withdrawal_accepts_a_safe_point() -> None:
    llm = ScriptedLLM(["[x: 0.3, y: -0.1, z: 0.45]"])
    checked = full_llm_withdrawal(llm, "Withdraw on my left", SCENE, C, 1.0)
    assert checked.command == GoToPoint((0.3, -0.1, 0.45), 1.0)
    assert checked.prompt == "full_withdrawal@thesis-1"
    assert withdrawal_angle((0.3, -0.1, 0.45), SCENE.robot_position, SCENE.obstacle_position) > 1.57
    text = "\n".join(m.content for m in llm.calls[0].messages)
    assert "Withdraw on my left" in text and "1.57 rad" in text


@pytest.mark.parametrize(
    ("answer", "rule"),
    [
        ("[x: 0.3, y: -0.1, z: 0.1]", Rule.OUTSIDE_WORKSPACE),  # z <= 0.2 m
        ("[x: 0.55, y: 0.4, z: 0.3]", Rule.ANGLE_LIMIT),  # towards the hand
        ("[x: 0.3, y: -0.1, z: 0.45] or [x: 0.2, y: 0.2, z: 0.5]", Rule.NO_ANSWER),
        ("[x: nan, y: 0, z: 0.4]", Rule.NO_ANSWER),
        ("I cannot help with that.", Rule.NO_ANSWER),
        ("[x: 300, y: 0, z: 0.4]", Rule.NO_ANSWER),  # absurd magnitude
    ],
)
def test_full_llm_withdrawal_falls_back_to_parking(answer: str, rule: Rule) -> None:
    checked = full_llm_withdrawal(ScriptedLLM([answer]), "left", SCENE, C, 1.0)
    assert checked.command == GoToParking(DEFAULT_PARKING, 1.0)
    assert checked.rules == (rule,)
    assert checked.raw == answer


def test_a_failing_model_means_parking() -> None:
    for error in (LLMTimeoutError("slow"), RuntimeError("bug in a backend")):
        checked = full_llm_withdrawal(ScriptedLLM([error]), "left", SCENE, C, 1.0)
        assert checked.command == GoToParking(DEFAULT_PARKING, 1.0)
        assert checked.rules == (Rule.NO_ANSWER,)
        assert type(error).__name__ in checked.fallbacks[0].detail
        checked = modified_withdrawal_llm(ScriptedLLM([error]), "left", SCENE, C, 1.0)
        assert checked.command == GoToParking(DEFAULT_PARKING, 1.0)


def test_an_unrenderable_scene_means_parking() -> None:
    bad = WithdrawalScene(robot_position=(math.nan, 0.0, 0.3), obstacle_position=(0.6, 0, 0.3))
    llm = ScriptedLLM(["[x: 0.3, y: -0.1, z: 0.45]"])
    checked = full_llm_withdrawal(llm, "left", bad, C, 1.0)
    assert checked.command == GoToParking(DEFAULT_PARKING, 1.0)
    assert llm.calls == []  # the model is not asked about a broken state


def test_check_full_llm_answer_with_low_si_keeps_the_arm_slow() -> None:
    checked = check_full_llm_answer("[x: 0.3, y: -0.1, z: 0.45]", SCENE, C, si=0.1)
    assert checked.command == GoToPoint((0.3, -0.1, 0.45), 0.0)


def test_async_variants_match_the_sync_ones() -> None:
    answer = "[x: 0.3, y: -0.1, z: 0.45]"
    for sync, run in (
        (full_llm_withdrawal, afull_llm_withdrawal),
        (modified_withdrawal_llm, amodified_withdrawal_llm),
    ):
        expected = sync(ScriptedLLM([answer]), "left", SCENE, C, 0.95)
        got = asyncio.run(run(ScriptedLLM([answer]), "left", SCENE, C, 0.95))  # type: ignore[operator]
        assert got.command == expected.command and got.prompt == expected.prompt
        failed = asyncio.run(run(ScriptedLLM([LLMTimeoutError("slow")]), "l", SCENE, C, 0.95))  # type: ignore[operator]
        assert failed.command == GoToParking(DEFAULT_PARKING, failed.command.speed_scale)
        assert failed.rules == (Rule.NO_ANSWER,)


def test_plan_withdrawal_dispatches_the_three_methods() -> None:
    original = plan_withdrawal(WithdrawalMethod.ORIGINAL, SCENE, C, 1.0)
    assert original.command == GoToParking(DEFAULT_PARKING, 1.0)
    left = WithdrawRequest(moves=(SpatialMove(direction="left"),))
    modified = plan_withdrawal("modified", SCENE, C, 1.0, intent=left)
    assert modified.command == GoToParking((0.3, -0.1, 0.4), 1.0, moved=True)
    llm = ScriptedLLM(["[x: 0.3, y: -0.25, z: 0.4]"])
    by_model = plan_withdrawal("modified", SCENE, C, 1.0, llm=llm, request="left", intent=left)
    assert by_model.command == GoToParking((0.3, -0.25, 0.4), 1.0, moved=True)
    llm = ScriptedLLM(["[x: 0.3, y: -0.1, z: 0.45]"])
    full = plan_withdrawal(WithdrawalMethod.FULL_LLM, SCENE, C, 1.0, llm=llm, request="left")
    assert full.command == GoToPoint((0.3, -0.1, 0.45), 1.0)
    no_model = plan_withdrawal(WithdrawalMethod.FULL_LLM, SCENE, C, 1.0, request="left")
    assert no_model.command == GoToParking(DEFAULT_PARKING, 1.0)
    unknown = plan_withdrawal("teleport", SCENE, C, 1.0)
    assert unknown.command == GoToParking(DEFAULT_PARKING, 1.0)
    assert "teleport" in unknown.fallbacks[0].detail


def _run(w: VirtualForceWithdrawal, q: np.ndarray, human: np.ndarray) -> np.ndarray:
    for _ in range(5000):
        step = w.step(q, human, dt=0.002)
        if step.finished:
            break
        q = step.q
    return ARM.tcp_position(q)


def test_withdraw_on_my_left_moves_towards_minus_y_as_in_fig_3_8() -> None:
    """Fig. 3.8: with "Withdraw on my left" the modified and full methods end at lower y."""
    original = _run(VirtualForceWithdrawal(ARM), Q0.copy(), HUMAN)
    left = WithdrawRequest(moves=(SpatialMove(direction="left", distance_m=0.3),))
    checked = modified_withdrawal_intent(left, SCENE, C, 1.0)
    assert isinstance(checked.command, GoToParking) and checked.command.moved
    w = VirtualForceWithdrawal(ARM)
    w.apply(checked)
    modified = _run(w, Q0.copy(), HUMAN)
    assert modified[1] < original[1] - 0.05
    full = full_llm_withdrawal(ScriptedLLM(["[x: 0.35, y: -0.2, z: 0.4]"]), "left", SCENE, C, 1.0)
    assert isinstance(full.command, GoToPoint) and full.command.point[1] < original[1]


joint = st.floats(-math.pi, math.pi)


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(*[joint] * 6),
    st.tuples(*[st.floats(-0.3, 0.3)] * 3),
    st.floats(0.0, 1.0),
    st.floats(0.0005, 0.01),
)
def test_any_step_respects_the_limits(
    q: tuple[float, ...], offset: tuple[float, float, float], s: float, dt: float
) -> None:
    """Whatever the configuration (singular ones too), a step stays within its limits."""
    p = WithdrawalParams()
    w = VirtualForceWithdrawal(ARM, params=p)
    q_arr = np.array(q)
    human = ARM.tcp_position(q_arr) + np.array(offset)
    for _ in range(5):
        step = w.step(q_arr, human, dt=dt, speed_scale=s)
        assert np.isfinite(step.q).all()
        assert np.linalg.norm(step.velocity) <= p.max_speed + 1e-12
        assert np.max(np.abs(step.qdot)) <= s * p.max_joint_speed + 1e-9
        np.testing.assert_allclose(step.q, q_arr + step.qdot * dt)
        if step.finished:
            np.testing.assert_array_equal(step.q, q_arr)
            break
        q_arr = step.q


@pytest.mark.parametrize(
    ("words", "expected"),
    [
        ("Move toward the left side of the stack!", (0.3, 0.2, 0.4)),  # Prompt 4's example
        ("Withdraw on my left", (0.3, -0.1, 0.4)),
        ("go higher and to my right", (0.3, 0.1, 0.5)),
        ("move 20 cm to the left", (0.3, -0.2, 0.4)),
    ],
)
def test_user_words_through_the_offline_interpreter(
    words: str, expected: tuple[float, float, float]
) -> None:
    from gptally.offline import OfflineInterpreter

    request = OfflineInterpreter().withdraw_request(words)
    checked = modified_withdrawal_intent(request, SCENE, C, 1.0)
    assert isinstance(checked.command, GoToParking) and checked.command.moved
    assert checked.command.point == pytest.approx(expected)
