"""06 -- Implement the Robot protocol for your own arm.

gptally's fast loop needs five methods from an arm (:class:`gptally.robot.Robot`): read
the joint state and the tool pose/velocity, command a joint or Cartesian velocity with a
speed scale, and stop. Below, a toy Cartesian "arm" (a point that integrates its velocity
set-point; replace the bodies with calls to RTDE, ros2_control, franka_ros ...) is checked
against the protocol and driven by the same Safety-Index loop as a UR5e.
Run: ``python examples/06_custom_robot.py``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from gptally.robot import EndEffectorState, JointState, Robot
from gptally.safety_index import safety_index_or_stop, speed_scale


class PointArm:
    """A 3-DoF Cartesian gantry: the joints are the TCP's x, y, z [m]."""

    def __init__(self, position: ArrayLike, *, max_speed: float = 0.5) -> None:
        self._p = np.asarray(position, dtype=np.float64).copy()
        self._v = np.zeros(3)
        self._t = 0.0
        self.max_speed = max_speed

    # -- the five methods of the Robot protocol --------------------------------
    def joint_state(self) -> JointState:
        return JointState(q=self._p.copy(), dq=self._v.copy(), stamp=self._t)

    def end_effector_state(self) -> EndEffectorState:
        return EndEffectorState(
            position=self._p.copy(),
            rotation=np.eye(3),
            linear_velocity=self._v.copy(),
            stamp=self._t,
        )

    def command_joint_velocity(self, dq: ArrayLike, speed_scale: float = 1.0) -> None:
        self.command_cartesian_velocity(dq, speed_scale)  # joints are Cartesian here

    def command_cartesian_velocity(self, velocity: ArrayLike, speed_scale: float = 1.0) -> None:
        v = np.asarray(velocity, dtype=np.float64)
        if v.shape != (3,) or not np.isfinite(v).all():
            self.stop()  # never move on a malformed command
            return
        norm = float(np.linalg.norm(v))
        if norm > self.max_speed:
            v = v * (self.max_speed / norm)
        self._v = min(max(float(speed_scale), 0.0), 1.0) * v

    def stop(self) -> None:
        self._v = np.zeros(3)

    # -- simulation only ------------------------------------------------------
    def step(self, dt: float) -> None:
        self._p += self._v * dt
        self._t += dt


arm = PointArm([0.2, 0.3, 0.3])
assert isinstance(arm, Robot)  # runtime-checkable protocol: the five methods are there
goal = np.array([0.2, -0.3, 0.15])  # passes in front of the user, 0.5 m away
hand = np.array([0.7, 0.0, 0.15])  # the user's hand, still
dt = 0.002  # 500 Hz
for cycle in range(2500):
    ee = arm.end_effector_state()
    to_goal = goal - ee.position
    if float(np.linalg.norm(to_goal)) < 2e-3:
        print(f"goal reached at t={ee.stamp:.2f} s")
        break
    commanded = 0.3 * to_goal / float(np.linalg.norm(to_goal))
    si = safety_index_or_stop(hand, ee.position, 0.0, commanded)
    arm.command_cartesian_velocity(commanded, speed_scale(si))
    if cycle % 250 == 0:
        print(
            f"t={ee.stamp:.2f} s  hand {np.linalg.norm(hand - ee.position):.2f} m  "
            f"SI {si:.2f}  scale {speed_scale(si):.2f}"
        )
    arm.step(dt)
else:
    ee = arm.end_effector_state()
    print(
        f"held at {np.round(ee.position, 3)}: {np.linalg.norm(hand - ee.position):.2f} m "
        "from the hand, where the Safety Index stops the arm"
    )
