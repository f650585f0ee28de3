"""What the ISO/TS 15066 floor adds to the control cycle (issue 8 target: <= 5 us).

Run: ``python benchmarks/ssm_floor.py [--json]``. Measures, side by side in one run, the Safety
Index + speed scale of one state with and without the floor (one closest pair, the person's
speed measured, and seven pairs with the speed unmeasured).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from gptally.safety_index import safety_index, speed_scale
from gptally.ssm import SeparationPair, SpeedGovernor


def _timed(fn, repeats: int = 20000) -> float:
    clock = time.perf_counter_ns
    samples = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        samples.append(clock() - t0)
    return statistics.median(samples) / 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    governor = SpeedGovernor()
    human, robot, v_ref = [0.7, 0.0, 0.1], [0.35, 0.05, 0.2], [0.1, 0.0, 0.0]
    one = [SeparationPair(0.36, 0.09, 0.0)]
    seven = [SeparationPair(0.3 + 0.05 * i, 0.08, None) for i in range(7)]

    def si_only() -> float:
        return float(speed_scale(safety_index(human, robot, 0, v_ref, gpt_factor=1.0)))

    def with_floor(pairs: list[SeparationPair]) -> float:
        return governor.decide(si_only(), pairs).scale

    base = _timed(si_only)
    floor_one = _timed(lambda: with_floor(one))
    floor_seven = _timed(lambda: with_floor(seven))
    report = {
        "si_cycle_median_us": base,
        "with_floor_1_pair_median_us": floor_one,
        "with_floor_7_pairs_median_us": floor_seven,
        "floor_adds_1_pair_us": floor_one - base,
        "floor_adds_7_pairs_us": floor_seven - base,
    }
    if args.json:
        print(json.dumps(report))
        return
    print(f"SI + speed scale, one state:   {base:.2f} us (median)")
    print(f"  + SSM floor, 1 pair:         {floor_one:.2f} us  (adds {floor_one - base:.2f} us)")
    print(
        f"  + SSM floor, 7 pairs:        {floor_seven:.2f} us  (adds {floor_seven - base:.2f} us)"
    )
    print("target: the floor adds <= 5 us")


if __name__ == "__main__":
    main()
