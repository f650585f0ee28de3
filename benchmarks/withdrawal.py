"""The full-LLM withdrawal check without the model call (issue 5, "Speed": under 50 us).

Measured side by side in one run, each as the median of many single calls:

* ``check_us``: :func:`gptally.withdrawal.check_full_llm_answer` -- strict parsing of a
  Prompt 5 answer plus Eq. 3.9 / 3.13 / 3.14 / 3.15 -- for an answer that is accepted
  (``accepted_answer``) and one rejected by the angle limit (``rejected_answer``);
* ``parse_us``: :func:`gptally.parsing.parse_point` alone (the parser's share);
* ``constraints_us``: :meth:`gptally.constraints.Constraints.intermediate_point` alone;
* ``objective_check_us``: :func:`gptally.objective.check_objective_answer` (Prompt 6
  answer + Eq. 3.12) on a 25-block scene, for comparison;
* ``step_us``: one control period of the virtual-force withdrawal (Alg. 5) on the UR5e.

Usage: ``python benchmarks/withdrawal.py [--n 20000] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numpy as np

from gptally.constraints import Constraints
from gptally.objective import ObjectiveScene, check_objective_answer
from gptally.parsing import parse_point
from gptally.robot.ur5e import UR5e
from gptally.withdrawal import VirtualForceWithdrawal, WithdrawalScene, check_full_llm_answer

TARGET_US = 50.0
ACCEPTED = "[x: 0.3m, y: -0.1m, z: 0.45m]"
REJECTED = "[x: 0.55m, y: 0.4m, z: 0.3m]"


def _median_us(fn: Callable[[], object], n: int) -> float:
    for _ in range(min(n, 1000)):  # warm-up
        fn()
    samples = []
    clock = time.perf_counter_ns
    for _ in range(n):
        t0 = clock()
        fn()
        samples.append(clock() - t0)
    return statistics.median(samples) / 1000.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="calls per measurement")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()

    constraints = Constraints()
    robot, obstacle = (0.45, 0.1, 0.3), (0.6, 0.1, 0.3)
    scene = WithdrawalScene(robot_position=robot, obstacle_position=obstacle)
    si = 0.95
    assert check_full_llm_answer(ACCEPTED, scene, constraints, si).accepted
    assert not check_full_llm_answer(REJECTED, scene, constraints, si).accepted

    grid = tuple((x, y, 0.1) for x in (0.2, 0.3, 0.4, 0.5, 0.6) for y in (-0.4, -0.2, 0, 0.2, 0.4))
    objective = ObjectiveScene(objects=grid, robot_position=robot)

    arm = UR5e()
    q = np.array(arm.home, dtype=float)
    human = arm.tcp_position(q) + np.array([0.15, 0.0, 0.0])
    withdrawal = VirtualForceWithdrawal(arm)
    withdrawal.engage(q)

    n = args.n
    result = {
        "check_us": _median_us(lambda: check_full_llm_answer(ACCEPTED, scene, constraints, si), n),
        "check_rejected_us": _median_us(
            lambda: check_full_llm_answer(REJECTED, scene, constraints, si), n
        ),
        "parse_us": _median_us(lambda: parse_point(ACCEPTED), n),
        "constraints_us": _median_us(
            lambda: constraints.intermediate_point((0.3, -0.1, 0.45), robot, obstacle, si), n
        ),
        "objective_check_us": _median_us(
            lambda: check_objective_answer("[7]", objective, constraints, si), n
        ),
        "step_us": _median_us(lambda: withdrawal.step(q, human, 0.002), max(n // 10, 100)),
        "target_us": TARGET_US,
        "n": n,
    }
    result["meets_target"] = max(result["check_us"], result["check_rejected_us"]) < TARGET_US
    if args.json:
        print(json.dumps(result))
    else:
        print(f"full-LLM withdrawal check (parse + Eq. 3.9/3.13-3.15), median of {n} calls:")
        print(f"  accepted answer        {result['check_us']:8.2f} us")
        print(f"  rejected (angle limit) {result['check_rejected_us']:8.2f} us")
        print(f"  of which parse_point   {result['parse_us']:8.2f} us")
        print(f"  of which constraints   {result['constraints_us']:8.2f} us")
        print(f"objective check (Prompt 6 + Eq. 3.12) {result['objective_check_us']:8.2f} us")
        print(f"virtual-force step (Alg. 5, UR5e)     {result['step_us']:8.2f} us")
        verdict = "meets" if result["meets_target"] else "MISSES"
        print(f"target: median < {TARGET_US:.0f} us -> {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
