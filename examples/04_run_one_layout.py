"""04 -- One pick in the shared workspace: the fast loop, a stop, and a decision.

A simulated UR5e (:class:`gptally.robot.SimulatedArm`) goes for a block on the user's
left while the user's hand reaches into its path, pauses, and withdraws. Every 2 ms cycle
(the fast loop of DESIGN.md section 2):

1. the Safety Index of the hand and the end effector (Alg. 2, Eq. 3.4) with the user's
   GPT_f, estimated once from what they said (offline interpreter);
2. the speed scale m(SI) (Eq. 3.15), capped by the ISO/TS 15066 speed-and-separation
   floor (:func:`gptally.ssm.ssm_scale`), which no GPT_f can lift;
3. when the arm stops (DS > 0.8), the decision module chooses wait / withdraw / change
   objective (:class:`gptally.decision.PolicyDecider`, the user's condition compiled
   offline).

Run: ``python examples/04_run_one_layout.py`` (no network; about a second).
"""

from __future__ import annotations

import numpy as np

from gptally import estimate_gpt_factor
from gptally.decision import Block, DecisionContext, PolicyDecider, TaskAction
from gptally.robot import SimulatedArm
from gptally.safety_index import safety_index_or_stop, speed_scale
from gptally.ssm import ssm_scale

CONDITION = "Wait if you are closer than 20 cm from your objective. Otherwise withdraw."
BLOCK = np.array([0.30, -0.35, 0.12])  # the block to pick, on the user's left [m]
OTHER_BLOCKS = (Block("box1", (0.20, -0.45, 0.05)),)
SPEED = 0.25  # nominal TCP speed [m/s]


def hand_at(t: float) -> tuple[np.ndarray, np.ndarray]:
    """The user's hand: reaches in for 1 s, holds 1.5 s, goes back in 1 s [m, m/s]."""
    rest, reach = np.array([0.95, -0.20, 0.15]), np.array([0.62, -0.30, 0.12])
    if t < 1.0:
        return rest + (reach - rest) * t, reach - rest
    if t < 2.5:
        return reach, np.zeros(3)
    back = min(t - 2.5, 1.0)
    return reach + (rest - reach) * back, (rest - reach) if back < 1.0 else np.zeros(3)


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def run(said: str, *, verbose: bool) -> float | None:
    """One pick for a user who said ``said``; returns the completion time [s] or None."""
    gpt_factor = estimate_gpt_factor(said)
    decider = PolicyDecider()
    decider.prepare(CONDITION)
    arm = SimulatedArm()
    arm.move_to(BLOCK, speed=SPEED)
    stopped_since: float | None = None
    decided = False
    print(f"\nuser said {said!r}: GPT_f = {gpt_factor:.2f}")
    for cycle in range(int(8.0 * arm.rate)):
        t = arm.time
        hand, hand_velocity = hand_at(t)
        ee = arm.end_effector_state()
        to_block = BLOCK - ee.position
        commanded = SPEED * to_block / max(float(np.linalg.norm(to_block)), 1e-9)  # v_r*
        si = safety_index_or_stop(
            hand, ee.position, hand_velocity, commanded, gpt_factor=gpt_factor
        )
        towards = hand - ee.position
        distance = float(np.linalg.norm(towards))
        approach = float(commanded @ towards) / max(distance, 1e-9)
        scale = min(speed_scale(si), ssm_scale(distance, approach))
        arm.set_speed_scale(scale)
        if scale == 0.0:
            stopped_since = t if stopped_since is None else stopped_since
            if not decided and t - stopped_since >= 0.5:
                context = DecisionContext(
                    action=TaskAction.PICKING,
                    objective=(float(BLOCK[0]), float(BLOCK[1]), float(BLOCK[2])),
                    end_effector=(
                        float(ee.position[0]),
                        float(ee.position[1]),
                        float(ee.position[2]),
                    ),
                    closest_human=(float(hand[0]), float(hand[1]), float(hand[2])),
                    blocks=OTHER_BLOCKS,
                    time_stopped_s=t - stopped_since,
                    condition=CONDITION,
                )
                outcome = decider.decide(context)
                print(
                    f"  t={t:.2f} s stopped {context.distance_to_objective_m:.2f} m from the "
                    f"block: decision {outcome.or_fallback().label} ({outcome.basis})"
                )
                decided = True
        else:
            stopped_since = None
        if verbose and cycle % int(0.5 * arm.rate) == 0:
            print(f"  t={t:4.2f} s  hand {distance:.2f} m  SI {si:.2f}  speed scale {scale:.2f}")
        arm.step()
        if arm.target_reached:
            print(f"  block reached after {arm.time:.2f} s")
            return arm.time
    print("  block not reached within 8 s")
    return None


run("I feel normal around robots", verbose=True)
for said in ("I feel very confident, give me everything you have", "I am very afraid of robots"):
    run(said, verbose=False)
