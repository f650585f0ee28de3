"""Tests of the UR5e model: pinocchio vs an independent DH product, Jacobians vs finite
differences, capsules, limits and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gptally.errors import InvalidInputError, JointLimitError
from gptally.robot import (
    JOINT_NAMES,
    LINK_NAMES,
    EndEffectorState,
    JointState,
    JointVelocityLimitError,
    Robot,
    SimulatedArm,
    UR5e,
)

# Universal Robots' published UR5e DH table, typed in again here on purpose so that the
# reference below shares nothing with the model under test.
D = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
A = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
ALPHA = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]

ROBOT = UR5e()
angles = st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False)
configurations = arrays(np.float64, 6, elements=angles)
FAST = settings(max_examples=60, deadline=None)


def dh_forward(q: np.ndarray) -> np.ndarray:
    """Plain standard-DH product: prod_i Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    pose = np.eye(4)
    for theta, d, a, alpha in zip(q, D, A, ALPHA, strict=True):
        ct, st_, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        link = np.array(
            [
                [ct, -st_ * ca, st_ * sa, a * ct],
                [st_, ct * ca, -ct * sa, a * st_],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        pose = pose @ link
    return pose


def test_zero_configuration_matches_the_published_geometry() -> None:
    pose = ROBOT.forward_kinematics(np.zeros(6))
    # stretched arm: x = a2 + a3, y = -(d4 + d6), z = d1 - d5, flange z along -y
    np.testing.assert_allclose(pose[:3, 3], [-0.8172, -0.2329, 0.0628], atol=1e-12)
    np.testing.assert_allclose(pose[:3, 2], [0.0, -1.0, 0.0], atol=1e-12)


@FAST
@given(configurations)
def test_pinocchio_pose_matches_independent_dh(q: np.ndarray) -> None:
    np.testing.assert_allclose(ROBOT.forward_kinematics(q), dh_forward(q), atol=1e-10)


@FAST
@given(configurations, st.floats(0.0, 0.4))
def test_tcp_is_the_flange_moved_along_its_z_axis(q: np.ndarray, offset: float) -> None:
    robot = UR5e(gripper_offset=offset)
    flange = dh_forward(q)
    expected = flange[:3, 3] + offset * flange[:3, 2]
    np.testing.assert_allclose(robot.tcp_position(q), expected, atol=1e-10)
    np.testing.assert_allclose(robot.tcp_pose(q)[:3, 3], expected, atol=1e-10)
    np.testing.assert_allclose(robot.tcp_pose(q)[:3, :3], flange[:3, :3], atol=1e-10)


def _numeric_jacobian(q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    jac = np.zeros((6, 6))
    for j in range(6):
        step = np.zeros(6)
        step[j] = eps
        plus, minus = dh_forward(q + step), dh_forward(q - step)
        jac[:3, j] = (plus[:3, 3] - minus[:3, 3]) / (2 * eps)
        rotation_rate = (plus[:3, :3] - minus[:3, :3]) / (2 * eps)
        omega = rotation_rate @ dh_forward(q)[:3, :3].T  # skew-symmetric [w]x
        jac[3:, j] = [omega[2, 1], omega[0, 2], omega[1, 0]]
    return jac


@FAST
@given(configurations)
def test_jacobian_matches_finite_differences(q: np.ndarray) -> None:
    np.testing.assert_allclose(ROBOT.jacobian(q), _numeric_jacobian(q), atol=1e-6)


@FAST
@given(configurations)
def test_tcp_jacobian_matches_finite_differences_of_tcp_position(q: np.ndarray) -> None:
    eps = 1e-6
    numeric = np.zeros((3, 6))
    for j in range(6):
        step = np.zeros(6)
        step[j] = eps
        numeric[:, j] = (ROBOT.tcp_position(q + step) - ROBOT.tcp_position(q - step)) / (2 * eps)
    np.testing.assert_allclose(ROBOT.tcp_jacobian(q)[:3], numeric, atol=1e-6)


@FAST
@given(
    configurations,
    st.integers(0, len(LINK_NAMES) - 1),
    arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)),
)
def test_point_jacobian_matches_finite_differences(
    q: np.ndarray, link: int, point: np.ndarray
) -> None:
    joint = ROBOT.link_joints[link]
    frame = ROBOT.joint_placements(q)[joint]
    local = np.linalg.solve(frame, np.append(point, 1.0))  # the point, fixed on the link
    eps = 1e-6
    numeric = np.zeros((3, 6))
    for j in range(6):
        step = np.zeros(6)
        step[j] = eps
        plus = ROBOT.joint_placements(q + step)[joint] @ local
        minus = ROBOT.joint_placements(q - step)[joint] @ local
        numeric[:, j] = (plus[:3] - minus[:3]) / (2 * eps)
    jac = ROBOT.point_jacobian(q, link, point)
    np.testing.assert_allclose(jac, numeric, atol=1e-6)
    # joints beyond the link's own joint cannot move it
    assert np.all(jac[:, joint + 1 :] == 0.0)


@FAST
@given(
    configurations,
    arrays(np.int64, 4, elements=st.integers(0, len(LINK_NAMES) - 1)),
    arrays(np.float64, (4, 3), elements=st.floats(-1.0, 1.0)),
    arrays(np.float64, (4, 3), elements=st.floats(-1.0, 1.0)),
)
def test_projected_rows_equal_direction_times_point_jacobian(
    q: np.ndarray, links: np.ndarray, points: np.ndarray, directions: np.ndarray
) -> None:
    rows = ROBOT.projected_point_jacobians(q, links, points, directions)
    batch = ROBOT.point_jacobians(q, links, points)
    for i in range(4):
        np.testing.assert_allclose(rows[i], directions[i] @ batch[i], atol=1e-12)
        np.testing.assert_allclose(
            batch[i], ROBOT.point_jacobian(q, int(links[i]), points[i]), atol=1e-12
        )


@FAST
@given(
    configurations,
    st.integers(0, len(LINK_NAMES) - 1),
    arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)),
    arrays(np.float64, 6, elements=st.floats(-3.0, 3.0)),
)
def test_point_velocity_equals_point_jacobian_times_dq(
    q: np.ndarray, link: int, point: np.ndarray, dq: np.ndarray
) -> None:
    """The orchestrator's witness-point velocity, computed without forming the Jacobian."""
    expected = ROBOT.point_jacobian(q, link, point) @ dq
    got = ROBOT._point_velocity(q, link, point.tolist(), dq)
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_cached_kinematics_follow_in_place_changes_and_still_validate() -> None:
    """The cache skips re-validating only the configuration it was computed at."""
    arm = UR5e()
    q = np.array(arm.home)
    first = arm.tcp_position(q)
    q[0] += 0.5  # same array object, new values
    moved = arm.tcp_position(q)
    assert not np.allclose(first, moved)
    np.testing.assert_allclose(moved, UR5e().tcp_position(q.copy()), atol=1e-15)
    with pytest.raises(InvalidInputError):
        arm.tcp_position(np.full(6, np.nan))
    with pytest.raises(InvalidInputError):
        arm.tcp_position(q.astype(np.float32)[:5])
    np.testing.assert_allclose(arm.tcp_position(q.astype(np.float32)), moved, atol=1e-6)


@FAST
@given(configurations, configurations)
def test_capsules_are_rigidly_attached_to_their_links(q1: np.ndarray, q2: np.ndarray) -> None:
    first, second = ROBOT.capsules(q1), ROBOT.capsules(q2)
    frames1, frames2 = ROBOT.joint_placements(q1), ROBOT.joint_placements(q2)
    assert first.names == LINK_NAMES
    for k, joint in enumerate(ROBOT.link_joints):
        for end1, end2 in ((first.a[k], second.a[k]), (first.b[k], second.b[k])):
            local1 = np.linalg.solve(frames1[joint], np.append(end1, 1.0))
            local2 = np.linalg.solve(frames2[joint], np.append(end2, 1.0))
            np.testing.assert_allclose(local1, local2, atol=1e-9)
    np.testing.assert_array_equal(first.radius, ROBOT.link_radii)


@FAST
@given(configurations)
def test_capsules_chain_along_the_arm(q: np.ndarray) -> None:
    caps = ROBOT.capsules(q)
    flange = dh_forward(q)
    index = {name: k for k, name in enumerate(caps.names)}
    np.testing.assert_allclose(caps.b[index["wrist_3"]], flange[:3, 3], atol=1e-10)
    np.testing.assert_allclose(caps.a[index["gripper"]], flange[:3, 3], atol=1e-10)
    np.testing.assert_allclose(caps.b[index["gripper"]], ROBOT.tcp_position(q), atol=1e-10)
    np.testing.assert_allclose(caps.a[index["shoulder"]], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(caps.b[index["shoulder"]], [0.0, 0.0, D[0]], atol=1e-12)
    lengths = np.linalg.norm(caps.b - caps.a, axis=1)
    np.testing.assert_allclose(
        lengths, [D[0], -A[1], -A[2], D[3] - 0.007, D[4], D[5], ROBOT.gripper_offset], atol=1e-10
    )


@FAST
@given(configurations, st.integers(0, 5), st.floats(-3.0, 3.0))
def test_a_joint_moves_only_the_links_after_it(q: np.ndarray, joint: int, delta: float) -> None:
    moved = q.copy()
    moved[joint] += delta
    before, after = ROBOT.capsules(q), ROBOT.capsules(moved)
    for k, carrier in enumerate(ROBOT.link_joints):
        if carrier < joint:
            np.testing.assert_allclose(after.a[k], before.a[k], atol=1e-12)
            np.testing.assert_allclose(after.b[k], before.b[k], atol=1e-12)


def test_capsules_are_fresh_arrays() -> None:
    caps = ROBOT.capsules(ROBOT.home)
    kept = caps.a.copy()
    ROBOT.capsules(np.zeros(6))
    np.testing.assert_array_equal(caps.a, kept)


def test_cache_follows_the_values_of_q_not_its_identity() -> None:
    q = np.array(ROBOT.home)
    first = ROBOT.forward_kinematics(q)
    q[2] += 0.3
    np.testing.assert_allclose(ROBOT.forward_kinematics(q), dh_forward(q), atol=1e-10)
    assert not np.allclose(first, ROBOT.forward_kinematics(q))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 5), st.floats(1e-6, 10.0), st.booleans())
def test_joint_limit_errors_name_the_joint(joint: int, excess: float, above: bool) -> None:
    q = np.zeros(6)
    limit = ROBOT.upper[joint] if above else ROBOT.lower[joint]
    q[joint] = limit + excess if above else limit - excess
    with pytest.raises(JointLimitError) as info:
        ROBOT.check_joint_state(q)
    assert info.value.joint == JOINT_NAMES[joint]
    assert JOINT_NAMES[joint] in str(info.value)
    assert info.value.value == q[joint]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 5), st.floats(1e-6, 10.0))
def test_joint_velocity_errors_name_the_joint(joint: int, excess: float) -> None:
    dq = np.zeros(6)
    dq[joint] = -(math.pi + excess)
    with pytest.raises(JointVelocityLimitError) as info:
        ROBOT.check_joint_state(np.zeros(6), dq)
    assert isinstance(info.value, JointLimitError)
    assert info.value.joint == JOINT_NAMES[joint]
    assert JOINT_NAMES[joint] in str(info.value) and "velocity" in str(info.value)


def test_limits_are_the_published_ones() -> None:
    np.testing.assert_allclose(ROBOT.upper, [2 * math.pi] * 2 + [math.pi] + [2 * math.pi] * 3)
    np.testing.assert_allclose(ROBOT.lower, -ROBOT.upper)
    np.testing.assert_allclose(ROBOT.velocity_limit, np.radians(180.0))
    ROBOT.check_joint_state(ROBOT.upper, ROBOT.velocity_limit)  # the limits themselves are ok


BAD = [math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("bad", BAD)
@pytest.mark.parametrize("joint", [0, 3, 5])
def test_non_finite_joint_values_raise(bad: float, joint: int) -> None:
    q = np.zeros(6)
    q[joint] = bad
    for call in (
        ROBOT.forward_kinematics,
        ROBOT.jacobian,
        ROBOT.capsules,
        ROBOT.tcp_position,
        ROBOT.check_joint_state,
    ):
        with pytest.raises(InvalidInputError) as info:
            call(q)
        assert info.value.argument == "q"
    with pytest.raises(InvalidInputError):
        ROBOT.check_joint_state(np.zeros(6), q)
    with pytest.raises(InvalidInputError):
        ROBOT.point_jacobian(np.zeros(6), 2, [0.0, bad, 0.0])


@pytest.mark.parametrize("q", [np.zeros(5), np.zeros((2, 6)), 0.0, [0.0] * 7, ["a"] * 6, None])
def test_wrong_shapes_raise(q: object) -> None:
    with pytest.raises(InvalidInputError):
        ROBOT.forward_kinematics(q)  # type: ignore[arg-type]


@pytest.mark.parametrize("link", [-1, 7, 100])
def test_unknown_link_raises(link: int) -> None:
    with pytest.raises(InvalidInputError):
        ROBOT.point_jacobian(np.zeros(6), link, np.zeros(3))


@pytest.mark.parametrize(
    ("offset", "radius"), [(-0.1, 0.05), (math.nan, 0.05), (0.1, 0.0), (0.1, math.inf)]
)
def test_bad_gripper_arguments_raise(offset: float, radius: float) -> None:
    with pytest.raises(InvalidInputError):
        UR5e(gripper_offset=offset, gripper_radius=radius)


def test_home_points_the_tool_down_in_front_of_the_base() -> None:
    pose = ROBOT.tcp_pose(ROBOT.home)
    np.testing.assert_allclose(pose[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)
    assert 0.3 < pose[0, 3] < 0.6 and pose[2, 3] > 0.15
    ROBOT.check_joint_state(ROBOT.home)


def test_simulated_arm_satisfies_the_robot_protocol() -> None:
    arm = SimulatedArm()
    assert isinstance(arm, Robot)
    assert isinstance(arm.joint_state(), JointState)
    assert isinstance(arm.end_effector_state(), EndEffectorState)
