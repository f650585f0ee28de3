"""``gptally eval decision`` through gptally.cli.main (offline, no network)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from gptally.cli import build_parser, main
from gptally.cli.eval_decision import add_eval_command
from gptally.errors import ConfigError


def test_eval_decision_json_offline(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "decision", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["decider"] == "policy" and out["llm"] == "offline"
    assert set(out["suites"]) == {"paraphrasing", "adjustment", "scalability"}
    adjustment = out["suites"]["adjustment"]
    assert adjustment["balanced_accuracy"] == 1.0
    assert len(adjustment["conditions"]) == 48
    first = adjustment["conditions"][0]
    assert {"accuracy", "balanced_accuracy", "contradictory_states", "uncovered_states"} <= set(
        first
    )
    assert first["policy"].startswith("change objective when 1 block left")
    assert any(f.startswith("infeasible:") for f in adjustment["conditions"][1]["findings"])
    assert 0.0 <= out["overall"]["balanced_accuracy"] <= 1.0
    assert 0.0 < out["overall"]["median_latency_s"] < 0.01


def test_eval_decision_text_and_context_baseline(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "decision", "--suite", "paraphrasing", "--decider", "context"]) == 0
    text = capsys.readouterr().out
    assert "paraphrasing: balanced accuracy" in text and "overall" in text
    assert "adjustment" not in text


def test_eval_decision_file_suite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "suite.json"
    path.write_text(
        json.dumps(
            [
                {
                    "condition": "Stay put when placing, otherwise withdraw.",
                    "reference": "Always wait when placing. Otherwise always withdraw.",
                },
                {"condition": "Wait if action is ongoing", "reference": "Otherwise always wait."},
            ]
        )
    )
    assert main(["eval", "decision", "--suite", str(path), "--json"]) == 0
    suite = json.loads(capsys.readouterr().out)["suites"]["suite"]
    first, second = suite["conditions"]
    assert first["accuracy"] == 1.0
    assert second["uncovered_states"] == 24  # not understood: said, and counted


def test_eval_decision_bad_input_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval", "decision", "--suite", str(tmp_path / "nope.json")]) == 2
    assert "error" in capsys.readouterr().err
    assert main(["eval", "decision", "--decider", "llm"]) == 2  # needs --llm
    assert "--llm" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text('[{"condition": "wait", "reference": "wait a bit"}]')
    assert main(["eval", "decision", "--suite", str(bad)]) == 2


def test_eval_without_subcommand_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval"]) == 2
    assert "decision" in capsys.readouterr().out


def test_other_eval_commands_can_attach(capsys: pytest.CaptureFixture[str]) -> None:
    def configure(parser: argparse.ArgumentParser) -> None:
        parser.set_defaults(func=lambda args: print("attached") or 0)

    add_eval_command("test-attached", configure, help="a test evaluation")
    try:
        assert main(["eval", "test-attached"]) == 0
        assert capsys.readouterr().out.strip() == "attached"
        with pytest.raises(ConfigError):
            add_eval_command("test-attached", lambda parser: None, help="a clash")
    finally:
        from gptally.cli import eval_decision

        eval_decision._EVAL_COMMANDS.pop("test-attached")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["eval", "test-attached"])


def test_eval_decision_says_why_a_replay_gives_no_answer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty.jsonl"
    empty.write_text("# no recorded answers\n")
    args = ["eval", "decision", "--suite", "paraphrasing", "--decider", "llm"]
    assert main([*args, "--llm", f"replay:{empty}", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    first = out["suites"]["paraphrasing"]["conditions"][0]
    assert first["no_answer"] == 24 and "ReplayMissError" in first["no_answer_reason"]
    assert "warning" in captured.err and "ReplayMissError" in captured.err
