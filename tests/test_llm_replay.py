"""Replay transcripts, the recorder and the built-in test models."""

from __future__ import annotations

import asyncio
import hashlib
import json
import time
from collections.abc import Sequence
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _server import LoopbackServer, Reply, chat_completion
from gptally.errors import ConfigError, LLMError, LLMTimeoutError, ReplayMissError
from gptally.llm import (
    LLM,
    ChatMessage,
    FunctionLLM,
    LLMResponse,
    OpenAICompatibleLLM,
    RecordingLLM,
    ReplayFileError,
    ReplayLLM,
    ScriptedLLM,
    ScriptExhaustedError,
    StructuredOutput,
    request_fingerprint,
)

ASK = [ChatMessage("system", "Rate safety."), ChatMessage("user", "I am very afraid")]
OTHER = [ChatMessage("system", "Rate safety."), ChatMessage("user", "I trust robots")]
SCHEMA = StructuredOutput("route", {"type": "object", "properties": {"topic": {"type": "string"}}})


def documented_fingerprint(
    messages: Sequence[ChatMessage], structured: StructuredOutput | None
) -> str:
    """The recipe written in gptally.llm.replay's docstring, reimplemented independently."""
    content = {
        "v": 1,
        "messages": [[m.role, m.content] for m in messages],
        "structured": None
        if structured is None
        else {
            "name": structured.name,
            "schema": dict(structured.schema),
            "strict": structured.strict,
        },
    }
    text = json.dumps(content, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode()).hexdigest()


# -- fingerprints ----------------------------------------------------------------------------

messages_strategy = st.lists(
    st.builds(ChatMessage, st.sampled_from(["system", "user", "assistant"]), st.text(max_size=40)),
    min_size=1,
    max_size=4,
)


@settings(max_examples=100, deadline=None)
@given(messages_strategy, st.booleans())
def test_fingerprint_follows_the_documented_recipe(
    messages: list[ChatMessage], structured: bool
) -> None:
    schema = SCHEMA if structured else None
    fingerprint = request_fingerprint(messages, schema)
    assert fingerprint == documented_fingerprint(messages, schema)
    assert len(fingerprint) == 64 and int(fingerprint, 16) >= 0


@settings(max_examples=100, deadline=None)
@given(messages_strategy, messages_strategy)
def test_different_requests_have_different_fingerprints(
    a: list[ChatMessage], b: list[ChatMessage]
) -> None:
    if a != b:
        assert request_fingerprint(a) != request_fingerprint(b)
    else:
        assert request_fingerprint(a) == request_fingerprint(b)


def test_fingerprint_depends_on_schema_not_on_the_model() -> None:
    assert request_fingerprint(ASK) != request_fingerprint(ASK, SCHEMA)
    strict_off = StructuredOutput(SCHEMA.name, SCHEMA.schema, strict=False)
    assert request_fingerprint(ASK, SCHEMA) != request_fingerprint(ASK, strict_off)


def test_fingerprint_does_not_depend_on_the_model(tmp_path: Path) -> None:
    transcript = tmp_path / "t.jsonl"
    RecordingLLM(ScriptedLLM(["a"], model="gpt-4"), transcript).complete(ASK)
    RecordingLLM(ScriptedLLM(["b"], model="llama3"), transcript).complete(ASK)
    first, second = (json.loads(line) for line in transcript.read_text().splitlines())
    assert first["fingerprint"] == second["fingerprint"] == request_fingerprint(ASK)
    assert (first["response"]["model"], second["response"]["model"]) == ("gpt-4", "llama3")


# -- recording and replay -------------------------------------------------------------------


def test_record_against_a_server_then_replay_offline(tmp_path: Path) -> None:
    transcript = tmp_path / "runs" / "gpt.jsonl"
    usage = {"prompt_tokens": 20, "completion_tokens": 2}
    with LoopbackServer(
        Reply(body=chat_completion("[1.5]", model="gpt-4-0613", usage=usage)),
        Reply(body=chat_completion('{"topic": "safety"}', model="gpt-4-0613")),
    ) as server:
        live = OpenAICompatibleLLM(model="gpt-4", base_url=server.url, timeout_s=1.0)
        recorder = RecordingLLM(live, transcript)
        assert isinstance(recorder, LLM)
        first = recorder.complete(ASK)
        second = recorder.complete(ASK, structured=SCHEMA)
        live.close()
    assert recorder.name == "openai:gpt-4"
    lines = transcript.read_text().splitlines()
    assert len(lines) == 2
    record = json.loads(lines[0])
    assert record["backend"] == "openai:gpt-4"
    assert record["fingerprint"] == documented_fingerprint(ASK, None)
    assert record["request"]["messages"][1] == {"role": "user", "content": "I am very afraid"}
    # the server is gone: replay answers from the file alone
    replay = ReplayLLM(transcript)
    assert isinstance(replay, LLM)
    assert len(replay) == 2
    again = replay.complete(ASK)
    assert (again.text, again.model) == (first.text, first.model)
    assert (again.prompt_tokens, again.completion_tokens) == (20, 2)
    assert again.latency_s == pytest.approx(first.latency_s, abs=1e-6)
    assert replay.complete(ASK, structured=SCHEMA).text == second.text
    assert replay.name == "replay:gpt.jsonl"


def test_a_miss_raises_replay_miss_error(tmp_path: Path) -> None:
    transcript = tmp_path / "t.jsonl"
    RecordingLLM(ScriptedLLM(["[1]"]), transcript).complete(ASK)
    replay = ReplayLLM(transcript)
    with pytest.raises(ReplayMissError, match="I trust robots") as info:
        replay.complete(OTHER)
    assert isinstance(info.value, LLMError)
    with pytest.raises(ReplayMissError):
        replay.complete(ASK, structured=SCHEMA)  # same messages, other schema


def test_repeated_requests_replay_in_order_then_repeat_the_last(tmp_path: Path) -> None:
    transcript = tmp_path / "t.jsonl"
    recorder = RecordingLLM(ScriptedLLM(["[1]", "[2]", "[0]"]), transcript)
    recorder.complete(ASK)
    recorder.complete(OTHER)
    recorder.complete(ASK)
    replay = ReplayLLM(transcript)
    assert [replay.complete(ASK).text for _ in range(4)] == ["[1]", "[0]", "[0]", "[0]"]
    assert replay.complete(OTHER).text == "[2]"


def test_failures_are_not_recorded(tmp_path: Path) -> None:
    transcript = tmp_path / "t.jsonl"
    recorder = RecordingLLM(ScriptedLLM([LLMTimeoutError("slow"), "[1]"]), transcript)
    with pytest.raises(LLMTimeoutError):
        recorder.complete(ASK)
    recorder.complete(ASK)
    assert len(transcript.read_text().splitlines()) == 1


def test_async_record_and_replay(tmp_path: Path) -> None:
    transcript = tmp_path / "t.jsonl"

    async def main() -> tuple[LLMResponse, LLMResponse]:
        recorded = await RecordingLLM(ScriptedLLM(["[0.5]"]), transcript).acomplete(ASK)
        replayed = await ReplayLLM(transcript).acomplete(ASK)
        return recorded, replayed

    recorded, replayed = asyncio.run(main())
    assert recorded.text == replayed.text == "[0.5]"


def test_replay_latency_options(tmp_path: Path) -> None:
    transcript = tmp_path / "t.jsonl"
    RecordingLLM(ScriptedLLM(["[1]"], latency_s=0.05), transcript).complete(ASK)
    assert ReplayLLM(transcript).complete(ASK).latency_s >= 0.05
    own = ReplayLLM(transcript, use_recorded_latency=False).complete(ASK)
    assert own.latency_s < 0.05
    assert own.raw["replay"]["line"] == 1


def test_hand_written_transcript_with_request_only(tmp_path: Path) -> None:
    transcript = tmp_path / "hand.jsonl"
    request = {"messages": [{"role": "user", "content": "I am very afraid"}], "structured": None}
    transcript.write_text(
        "# a comment, then a blank line\n\n"
        + json.dumps({"request": request, "response": {"text": "[1.8]"}})
        + "\n"
    )
    replay = ReplayLLM(transcript)
    response = replay.complete([ChatMessage("user", "I am very afraid")])
    assert (response.text, response.model, response.prompt_tokens) == ("[1.8]", "replay", None)


def test_from_lines_names_its_source() -> None:
    line = json.dumps({"fingerprint": request_fingerprint(ASK), "response": {"text": "[1]"}})
    replay = ReplayLLM.from_lines([line], source="pkg/thesis.jsonl")
    assert replay.complete(ASK).text == "[1]"
    assert request_fingerprint(ASK) in replay
    with pytest.raises(ReplayFileError, match=r"pkg/thesis\.jsonl:2"):
        ReplayLLM.from_lines([line, "{"], source="pkg/thesis.jsonl")


GOOD = json.dumps({"fingerprint": "ab" * 32, "response": {"text": "[1]"}})
REQUEST = {"messages": [{"role": "user", "content": "x"}]}


@pytest.mark.parametrize(
    ("bad", "needle"),
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        (json.dumps({"fingerprint": "x"}), '"response"'),
        (json.dumps({"fingerprint": "x", "response": {"text": 3}}), '"response"'),
        (json.dumps({"response": {"text": "a"}}), '"fingerprint"'),
        (json.dumps({"fingerprint": "x", "request": REQUEST, "response": {"text": "a"}}), "match"),
        (
            json.dumps(
                {
                    "request": {"messages": [{"role": "robot", "content": "x"}]},
                    "response": {"text": "a"},
                }
            ),
            "malformed message",
        ),
        (json.dumps({"request": {"messages": "x"}, "response": {"text": "a"}}), "messages"),
        (
            json.dumps(
                {"request": {**REQUEST, "structured": {"name": 1}}, "response": {"text": "a"}}
            ),
            "structured",
        ),
        (
            json.dumps({"fingerprint": "x", "response": {"text": "a", "prompt_tokens": -1}}),
            "prompt",
        ),
        (
            json.dumps({"fingerprint": "x", "response": {"text": "a", "latency_s": "slow"}}),
            "latency",
        ),
        (json.dumps({"fingerprint": "x", "response": {"text": "a", "model": 4}}), "model"),
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path: Path, bad: str, needle: str) -> None:
    transcript = tmp_path / "broken.jsonl"
    transcript.write_text(f"{GOOD}\n\n{bad}\n{GOOD}\n")
    with pytest.raises(ReplayFileError, match=needle) as info:
        ReplayLLM(transcript)
    error = info.value
    assert isinstance(error, ConfigError)
    assert error.line == 3
    assert f"{transcript}:3" in str(error)


def test_missing_transcript_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ReplayFileError, match="not found") as info:
        ReplayLLM(tmp_path / "nope.jsonl")
    assert info.value.line is None


TRANSCRIPT_KEYS = (
    *("fingerprint", "request", "response", "text", "messages", "role", "content"),
    *("structured", "latency_s", "model", "prompt_tokens", "raw", "name", "schema"),
)
json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 5) | st.floats() | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=3)
        | st.dictionaries(
            st.sampled_from(TRANSCRIPT_KEYS),
            children,
            max_size=4,
        )
    ),
    max_leaves=12,
)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.text(max_size=60) | st.builds(json.dumps, json_like), max_size=5))
def test_arbitrary_files_load_or_raise_replay_file_error(lines: list[str]) -> None:
    try:
        replay = ReplayLLM.from_lines(lines)
    except ReplayFileError:
        return
    assert len(replay) <= len(lines)


@settings(max_examples=60, deadline=None)
@given(messages_strategy, st.text(max_size=80))
def test_any_recorded_answer_replays_exactly(messages: list[ChatMessage], answer: str) -> None:
    record = {
        "fingerprint": request_fingerprint(messages),
        "request": {"messages": [{"role": m.role, "content": m.content} for m in messages]},
        "response": {"text": answer},
    }
    assert ReplayLLM.from_lines([json.dumps(record)]).complete(messages).text == answer


def test_recorder_round_trips_unicode(tmp_path: Path) -> None:
    transcript = tmp_path / "u.jsonl"
    question = [ChatMessage("user", 'J\'ai très peur 🤖 — "vraiment"\n')]
    RecordingLLM(ScriptedLLM(["[1.9] ✓"]), transcript).complete(question)
    assert ReplayLLM(transcript).complete(question).text == "[1.9] ✓"


# -- built-in test models ---------------------------------------------------------------------


def test_scripted_llm_answers_in_order_and_records_calls() -> None:
    canned = LLMResponse(text="[2]", model="canned", prompt_tokens=1, completion_tokens=1)
    llm = ScriptedLLM(["[1]", LLMTimeoutError("model down"), canned])
    assert isinstance(llm, LLM)
    assert llm.complete(ASK).text == "[1]"
    with pytest.raises(LLMTimeoutError):
        llm.complete(ASK, structured=SCHEMA)
    assert llm.complete(OTHER) is canned
    with pytest.raises(ScriptExhaustedError, match="3 answers"):
        llm.complete(ASK)
    assert [call.structured for call in llm.calls] == [None, SCHEMA, None, None]
    assert llm.calls[2].messages == tuple(OTHER)


def test_scripted_llm_repeat_last_and_latency() -> None:
    llm = ScriptedLLM(["[0]"], repeat_last=True, latency_s=0.03)
    start = time.perf_counter()
    texts = [llm.complete(ASK).text for _ in range(3)]
    assert texts == ["[0]"] * 3
    assert time.perf_counter() - start >= 0.09
    assert asyncio.run(llm.acomplete(ASK)).latency_s >= 0.03


def test_function_llm_sees_messages_and_schema() -> None:
    def answer(messages: Sequence[ChatMessage], structured: StructuredOutput | None) -> str:
        return json.dumps({"topic": "safety"}) if structured else messages[-1].content.upper()

    llm = FunctionLLM(answer)
    assert isinstance(llm, LLM)
    assert llm.complete(ASK).text == "I AM VERY AFRAID"
    assert json.loads(asyncio.run(llm.acomplete(ASK, structured=SCHEMA)).text) == {
        "topic": "safety"
    }
    assert len(llm.calls) == 2
    assert llm.name == "test:function"
