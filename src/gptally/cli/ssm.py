"""``gptally ssm``: the ISO/TS 15066 speed-and-separation floor for one distance."""

from __future__ import annotations

import argparse
import json
from typing import Any

from gptally.ssm import DEFAULT_SSM, max_robot_speed, protective_distance


def register(subparsers: Any) -> None:
    """Add the ``ssm`` command."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "ssm",
        help="largest robot approach speed allowed by ISO/TS 15066 SSM",
        description="Protective separation distance S_p = S_h + S_r + S_s + C + Z_d + Z_r and "
        "the largest robot speed toward the person that keeps S_p <= D (SI units).",
    )
    parser.add_argument("--distance", type=float, required=True, help="separation D [m]")
    parser.add_argument(
        "--human-speed",
        type=float,
        default=None,
        help="person's speed toward the robot [m/s]; default: the standard's 2.0 (<= 0.5 m) "
        "or 1.6 m/s",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compute and print v_max."""
    params = DEFAULT_SSM
    v_max = max_robot_speed(args.distance, args.human_speed, params=params)
    s_p = protective_distance(v_max, args.human_speed, distance=args.distance, params=params)
    report = {
        "v_max": v_max,
        "protective_distance_at_v_max": s_p,
        "distance": args.distance,
        "human_speed": args.human_speed,
        "parameters": params.as_report(),
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(f"v_max  {v_max:.4f} m/s  (S_p at v_max: {s_p:.4f} m, D = {args.distance} m)")
        print("parameters  " + ", ".join(f"{k}={v:g}" for k, v in params.as_report().items()))
    return 0
