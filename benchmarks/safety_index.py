"""Benchmark of the Safety Index: one state (the control loop's call) and large batches.

Run: ``python benchmarks/safety_index.py [--json] [--n 1000000]``. Prints what it measured;
targets (issue 2): scalar median <= 10 us; >= 10 million states/s for 10^6 states on one core,
memory no more than a few temporaries of the input size.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
import tracemalloc

import numpy as np

from gptally.safety_index import danger_score, safety_index, speed_scale


def scalar_timings(repeats: int = 20000) -> list[float]:
    """Per-call wall time of one state, in microseconds."""
    rng = np.random.default_rng(0)
    states = [
        (
            [float(x) for x in rng.uniform(-1, 1, 3)],
            [0.3, 0.0, 0.3],
            [float(x) for x in rng.uniform(-0.5, 0.5, 3)],
            [0.1, 0.0, 0.0],
        )
        for _ in range(256)
    ]
    out = []
    clock = time.perf_counter_ns
    for i in range(repeats):
        xh, xr, vh, vr = states[i & 255]
        t0 = clock()
        si = safety_index(xh, xr, vh, vr, gpt_factor=1.5)
        speed_scale(si)
        out.append((clock() - t0) / 1000.0)
    return out


def batch_rate(n: int, repeats: int = 5) -> tuple[float, float, int]:
    """(states per second, best seconds, peak traced bytes) for ``n`` states in ``(n, 3)``."""
    rng = np.random.default_rng(1)
    xh = rng.uniform(-1, 1, (n, 3))
    vh = rng.uniform(-0.5, 0.5, (n, 3))
    xr = np.array([0.3, 0.0, 0.3])
    vr = np.array([0.1, 0.0, 0.0])
    danger_score(xh[:1000], xr, vh[:1000], vr)  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        danger_score(xh, xr, vh, vr, gpt_factor=1.5)
        best = min(best, time.perf_counter() - t0)
    tracemalloc.start()
    danger_score(xh, xr, vh, vr, gpt_factor=1.5)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return n / best, best, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--n", type=int, default=1_000_000)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    scalar = scalar_timings()
    rate, seconds, peak = batch_rate(args.n)
    input_bytes = args.n * 3 * 8
    report = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scalar_median_us": statistics.median(scalar),
        "scalar_p99_us": float(np.percentile(scalar, 99)),
        "batch_states": args.n,
        "batch_seconds": seconds,
        "batch_states_per_s": rate,
        "batch_peak_bytes": peak,
        "batch_peak_over_input": peak / input_bytes,
    }
    if args.json:
        print(json.dumps(report))
        return
    print(f"machine: {report['machine']}, python {report['python']}, numpy {report['numpy']}")
    print(
        f"one state (SI + speed scale): median {report['scalar_median_us']:.2f} us, "
        f"p99 {report['scalar_p99_us']:.2f} us   (target median <= 10 us)"
    )
    print(
        f"batch of {args.n:,} states: {seconds * 1e3:.1f} ms = {rate / 1e6:.1f} M states/s "
        f"(target >= 10 M/s); peak memory {peak / 1e6:.0f} MB = "
        f"{report['batch_peak_over_input']:.1f} x one (N, 3) input"
    )


if __name__ == "__main__":
    main()
