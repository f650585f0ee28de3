"""01 -- Compute a Safety Index (Alg. 2, Eq. 3.4) and the speed scale (Eq. 3.15).

The closest human part is 0.4 m in front of the end effector; the arm moves toward it at
0.3 m/s. The same state is evaluated for a confident user (GPT_f = 0.5), a neutral one
(1.0) and an anxious one (1.5): the more anxious the user, the lower SI and the slower
the arm. Run: ``python examples/01_safety_index.py`` (no network, no model).
"""

from __future__ import annotations

import numpy as np

from gptally.safety_index import assess, safety_index, speed_scale

human = np.array([0.7, 0.0, 0.1])  # the user's hand [m], robot base frame
robot = np.array([0.3, 0.0, 0.1])  # the end effector [m]
robot_velocity = np.array([0.3, 0.0, 0.0])  # toward the user [m/s]

print("GPT_f   SI      DS      speed scale   stop")
for gpt_factor in (0.5, 1.0, 1.5):
    a = assess(human, robot, 0.0, robot_velocity, gpt_factor=gpt_factor)
    print(f"{gpt_factor:4.1f}   {a.si:.3f}   {a.ds:.3f}   {a.speed_scale:.3f}         {a.stop}")

# The same functions take arrays of states: SI along a straight approach, vectorised.
distances = np.linspace(0.05, 1.0, 5)
robots = human - distances[:, None] * np.array([1.0, 0.0, 0.0])
si = safety_index(human, robots, 0.0, robot_velocity, gpt_factor=1.0)
for d, s in zip(distances, si, strict=True):
    print(f"distance {d:.2f} m -> SI {s:.3f}, speed scale {speed_scale(float(s)):.2f}")
