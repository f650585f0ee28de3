"""``gptally eval``: the evaluation commands, and ``gptally eval decision``.

``gptally eval decision [--suite paraphrasing|adjustment|scalability|FILE]... [--decider
llm|policy|context] [--llm SPEC] [--base-url URL] [--json]`` runs a decider over the 24
states of Section 4.4 for every condition of the suites (default: the three built-in
Appendix 8.3 suites) and prints the balanced accuracy per suite and overall (Table 5.5),
per-condition accuracies, contradictory/uncovered state counts and the median latency.
A FILE is a JSON list of ``{"condition": "...", "reference": "..."}``: the decider gets
``condition``; the labels come from ``reference`` in the canonical grammar
(:mod:`gptally.decision.reference`). The default decider is the offline PolicyDecider (no
network); ``--decider policy --llm SPEC`` compiles conditions with the model in structured
mode; ``--decider llm --llm SPEC`` asks Prompt 3 at every state.

Adding another ``gptally eval`` subcommand
------------------------------------------
This module owns the ``eval`` group. Another module ``gptally/cli/eval_<name>.py`` attaches a
subcommand at import time and defines no ``register`` of its own::

    from gptally.cli.eval_decision import add_eval_command

    def _configure(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--json", action="store_true")
        parser.set_defaults(func=run)          # run(args) -> int

    add_eval_command("gpt-factor", _configure, help="GPT_f against the user study")

:func:`register` imports every ``gptally.cli.eval_*`` module before it builds the group, so
the order of discovery does not matter.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
from collections.abc import Callable
from typing import Any

from gptally.errors import ConfigError

__all__ = ["add_eval_command", "register", "run_decision"]

Configure = Callable[[argparse.ArgumentParser], None]
_EVAL_COMMANDS: dict[str, tuple[Configure, str, str]] = {}


def add_eval_command(name: str, configure: Configure, *, help: str, description: str = "") -> None:
    """Attach ``gptally eval NAME``: ``configure(parser)`` adds its arguments and ``func``.

    Raises:
        ConfigError: ``name`` is already taken by another configure function.
    """
    existing = _EVAL_COMMANDS.get(name)
    if existing is not None and existing[0] is not configure:
        raise ConfigError(f"gptally eval {name} is registered twice")
    _EVAL_COMMANDS[name] = (configure, help, description or help)


def _import_eval_modules() -> None:
    import gptally.cli as cli

    for info in pkgutil.iter_modules(cli.__path__):
        if info.name.startswith("eval_") and info.name != "eval_decision":
            importlib.import_module(f"gptally.cli.{info.name}")


def register(subparsers: Any) -> None:
    """Add the ``eval`` command group with every registered evaluation."""
    _import_eval_modules()
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "eval",
        help="reproduce the thesis's evaluations",
        description="Evaluations of the thesis (Chapter 5) for any model or method.",
    )
    parser.set_defaults(func=lambda args: _help(parser))
    group = parser.add_subparsers(dest="evaluation", metavar="EVALUATION")
    for name in sorted(_EVAL_COMMANDS):
        configure, help_text, description = _EVAL_COMMANDS[name]
        sub = group.add_parser(name, help=help_text, description=description)
        configure(sub)


def _help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


# --------------------------------------------------------------------------- eval decision


def _configure_decision(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--suite",
        action="append",
        metavar="SUITE",
        help="paraphrasing, adjustment, scalability or a JSON FILE (repeatable; "
        "default: the three built-in suites)",
    )
    parser.add_argument(
        "--decider",
        choices=("policy", "llm", "context"),
        default="policy",
        help="policy: compile once, evaluate exactly (default; offline unless --llm); "
        "llm: Prompt 3 at every state (needs --llm); context: Prompt 3's rules, no condition",
    )
    try:
        from gptally.llm.spec import add_llm_arguments
    except ImportError:  # pragma: no cover - the llm package ships with gptally
        parser.add_argument("--llm", metavar="SPEC", default="offline")
        parser.add_argument("--base-url", metavar="URL", default=None)
    else:
        add_llm_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run_decision)


def _llm(args: argparse.Namespace) -> Any:
    spec = getattr(args, "llm", "offline")
    if spec in (None, "offline"):
        return None
    from gptally.llm.spec import llm_from_args

    return llm_from_args(args)


def run_decision(args: argparse.Namespace) -> int:
    """Run the decision evaluation; returns the exit code."""
    from gptally.decision import (
        BUILTIN_SUITES,
        ContextRulesDecider,
        Decider,
        LLMDecider,
        PolicyDecider,
        evaluate_decider,
    )

    llm = _llm(args)
    decider: Decider
    if args.decider == "llm":
        if llm is None:
            raise ConfigError("--decider llm needs a model: --llm openai:MODEL or replay:FILE")
        decider = LLMDecider(llm)
    elif args.decider == "context":
        decider = ContextRulesDecider()
    else:
        decider = PolicyDecider(llm)
    suites = args.suite or list(BUILTIN_SUITES)
    report = evaluate_decider(decider, suites)
    for note in report.notes:  # e.g. a replay transcript without these requests
        print(f"gptally eval decision: warning: {note}", file=sys.stderr)
    if args.json:
        out = report.to_dict()
        out["llm"] = getattr(args, "llm", "offline")
        print(json.dumps(out, indent=None))
        return 0
    source = "offline" if llm is None else getattr(args, "llm", "")
    print(f"decider: {report.decider} ({source})")
    for suite in report.suites:
        print(
            f"\n{suite.name}: balanced accuracy {suite.balanced_accuracy:.3f} "
            f"(pooled {suite.pooled_balanced_accuracy:.3f}), median latency "
            f"{suite.median_latency_s * 1e6:.1f} us, {len(suite.conditions)} conditions"
        )
        for c in suite.conditions:
            flags = []
            if c.no_answer:
                flags.append(f"{c.no_answer} no answer")
            if c.contradictory_states:
                flags.append(f"{c.contradictory_states} contradictory")
            if c.uncovered_states:
                flags.append(f"{c.uncovered_states} uncovered")
            extra = f"  [{', '.join(flags)}]" if flags else ""
            text = c.condition if len(c.condition) <= 70 else c.condition[:67] + "..."
            print(
                f"  {c.id:>4}  acc {c.accuracy:.2f}  bal {c.balanced_accuracy:.2f}  {text}{extra}"
            )
    print(
        f"\noverall: balanced accuracy {report.balanced_accuracy:.3f} "
        f"(pooled {report.pooled_balanced_accuracy:.3f}), median latency "
        f"{report.median_latency_s * 1e6:.1f} us"
    )
    sys.stdout.flush()
    return 0


add_eval_command(
    "decision",
    _configure_decision,
    help="balanced accuracy of a decider on the Appendix 8.3 condition suites",
    description="Run a decider over the 24 decision states of Section 4.4 for every condition "
    "of the suites and report balanced accuracy (Table 5.5).",
)
