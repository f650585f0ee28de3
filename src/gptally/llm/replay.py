"""Recorded model answers: rerun an experiment with a paid model offline and in CI.

A *transcript* is a JSON-lines file. Each line is one object::

    {"fingerprint": "<64 hex digits>",
     "request": {"messages": [{"role": "user", "content": "..."}], "structured": null},
     "response": {"text": "[1.5]", "model": "gpt-4-0613", "prompt_tokens": 312,
                  "completion_tokens": 3, "latency_s": 0.84},
     "backend": "openai:gpt-4", "recorded_at": "2026-12-13T05:00:00Z"}

Only ``response.text`` and one of ``fingerprint`` / ``request`` are required; a line with
a ``request`` but no ``fingerprint`` gets it computed (handy for hand-written
transcripts), and a line with both must agree. Blank lines and lines starting with ``#``
are ignored.

The request fingerprint (:func:`request_fingerprint`) is the SHA-256 of the canonical JSON
(sorted keys, no whitespace, UTF-8) of::

    {"v": 1, "messages": [[role, content], ...], "structured": null | {"name", "schema", "strict"}}

It depends only on what is asked — the messages, verbatim, and the structured-output schema
— not on the model name, temperature, seed, server or time, so a transcript recorded with
one model can be replayed by any code that asks the same questions.

When one request was recorded several times (a prompt asked again later in a run), replay
gives the recorded answers in order and then keeps repeating the last one.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gptally.errors import ConfigError, ReplayMissError
from gptally.llm._util import plain
from gptally.llm.base import LLM, ChatMessage, LLMResponse, StructuredOutput

__all__ = [
    "FINGERPRINT_VERSION",
    "RecordingLLM",
    "ReplayFileError",
    "ReplayLLM",
    "request_fingerprint",
    "request_record",
]

FINGERPRINT_VERSION = 1
"""Version of the fingerprint recipe; part of the hashed content."""

_ROLES = ("system", "user", "assistant")


class ReplayFileError(ConfigError):
    """A transcript file is missing or malformed.

    Attributes:
        source: the file (or resource) name.
        line: the 1-based line number, or None for the whole file.
    """

    def __init__(self, source: str, line: int | None, reason: str) -> None:
        self.source = source
        self.line = line
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"replay transcript {where}: {reason}")


def request_record(
    messages: Sequence[ChatMessage], structured: StructuredOutput | None = None
) -> dict[str, Any]:
    """The model-independent request content that is fingerprinted (and stored)."""
    return {
        "messages": [{"role": m.role, "content": m.content} for m in messages],
        "structured": None
        if structured is None
        else {
            "name": structured.name,
            "schema": plain(structured.schema),
            "strict": structured.strict,
        },
    }


def request_fingerprint(
    messages: Sequence[ChatMessage], structured: StructuredOutput | None = None
) -> str:
    """SHA-256 hex digest identifying a request independently of the model (see module doc)."""
    return _fingerprint_of(request_record(messages, structured))


def _fingerprint_of(record: Mapping[str, Any]) -> str:
    structured = record.get("structured")
    canonical = {
        "v": FINGERPRINT_VERSION,
        "messages": [[m["role"], m["content"]] for m in record["messages"]],
        "structured": structured,
    }
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class _Entry:
    response: LLMResponse
    line: int


class ReplayLLM:
    """A model that answers from a transcript (implements :class:`~gptally.llm.LLM`).

    Args:
        path: the JSONL transcript.
        use_recorded_latency: report the recorded ``latency_s`` (so that evaluations rerun
            offline report the original model's latency) instead of the replay's own.

    Raises:
        ReplayFileError: the file is missing or a line is malformed (names file and line).
    """

    def __init__(self, path: str | os.PathLike[str], *, use_recorded_latency: bool = True) -> None:
        self.path = Path(path)
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError as e:
            raise ReplayFileError(str(self.path), None, "file not found") from e
        except (OSError, UnicodeDecodeError) as e:
            raise ReplayFileError(str(self.path), None, f"cannot read: {e}") from e
        self._init(text.splitlines(), str(self.path), use_recorded_latency)

    @classmethod
    def from_lines(
        cls,
        lines: Iterable[str],
        *,
        source: str = "<lines>",
        use_recorded_latency: bool = True,
    ) -> ReplayLLM:
        """A replay model from transcript lines (e.g. a resource shipped in a package)."""
        self = cls.__new__(cls)
        self.path = Path(source)
        self._init(list(lines), source, use_recorded_latency)
        return self

    def _init(self, lines: Sequence[str], source: str, use_recorded_latency: bool) -> None:
        self.source = source
        self.use_recorded_latency = use_recorded_latency
        self._entries: dict[str, list[_Entry]] = {}
        self._served: dict[str, int] = {}
        self._lock = threading.Lock()
        for number, line in enumerate(lines, start=1):
            stripped = line.strip()
            if not stripped or stripped.startswith("#"):
                continue
            fingerprint, response = _parse_line(stripped, source, number)
            self._entries.setdefault(fingerprint, []).append(_Entry(response, number))

    @property
    def name(self) -> str:
        """``"replay:FILE"``."""
        return f"replay:{self.path.name}"

    def __len__(self) -> int:
        """Number of recorded answers."""
        return sum(len(v) for v in self._entries.values())

    def __contains__(self, fingerprint: object) -> bool:
        return fingerprint in self._entries

    def __repr__(self) -> str:
        return f"ReplayLLM({self.source!r}, {len(self)} answers)"

    def complete(
        self, messages: Sequence[ChatMessage], *, structured: StructuredOutput | None = None
    ) -> LLMResponse:
        """The recorded answer to this request.

        Raises:
            ReplayMissError: the transcript holds no answer for this request.
        """
        start = time.perf_counter()
        fingerprint = request_fingerprint(messages, structured)
        with self._lock:
            entries = self._entries.get(fingerprint)
            if not entries:
                last = next((m.content for m in reversed(messages) if m.role == "user"), "")
                raise ReplayMissError(
                    f"{self.source} has no answer for request {fingerprint[:12]} "
                    f"(last user message {last[:80]!r})"
                )
            served = self._served.get(fingerprint, 0)
            entry = entries[min(served, len(entries) - 1)]
            self._served[fingerprint] = served + 1
        recorded = entry.response
        latency = recorded.latency_s if self.use_recorded_latency else time.perf_counter() - start
        raw = {**recorded.raw, "replay": {"source": self.source, "line": entry.line}}
        return LLMResponse(
            text=recorded.text,
            model=recorded.model,
            prompt_tokens=recorded.prompt_tokens,
            completion_tokens=recorded.completion_tokens,
            latency_s=latency,
            raw=raw,
        )

    async def acomplete(
        self, messages: Sequence[ChatMessage], *, structured: StructuredOutput | None = None
    ) -> LLMResponse:
        """The recorded answer to this request (``asyncio``); see :meth:`complete`."""
        return self.complete(messages, structured=structured)


def _parse_line(line: str, source: str, number: int) -> tuple[str, LLMResponse]:
    def fail(reason: str) -> ReplayFileError:
        return ReplayFileError(source, number, reason)

    try:
        record = json.loads(line)
    except ValueError as e:
        raise fail(f"not valid JSON ({e})") from e
    if not isinstance(record, dict):
        raise fail("expected a JSON object")
    response = record.get("response")
    if not isinstance(response, dict) or not isinstance(response.get("text"), str):
        raise fail('missing "response": {"text": ...}')
    fingerprint = record.get("fingerprint")
    request = record.get("request")
    if request is not None:
        _check_request(request, fail)
        computed = _fingerprint_of(request)
        if fingerprint is not None and fingerprint != computed:
            raise fail(f'"fingerprint" {fingerprint!r} does not match its "request"')
        fingerprint = computed
    if not isinstance(fingerprint, str) or not fingerprint:
        raise fail('needs a "fingerprint" string or a "request" object')

    def count(key: str) -> int | None:
        value = response.get(key)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise fail(f'"response.{key}" must be a non-negative integer, got {value!r}')
        return value

    latency = response.get("latency_s", 0.0)
    if (
        isinstance(latency, bool)
        or not isinstance(latency, (int, float))
        or not math.isfinite(latency)
        or latency < 0
    ):
        raise fail(f'"response.latency_s" must be a finite number >= 0, got {latency!r}')
    model = response.get("model", "replay")
    if not isinstance(model, str):
        raise fail(f'"response.model" must be a string, got {model!r}')
    raw = response.get("raw", {})
    return fingerprint, LLMResponse(
        text=response["text"],
        model=model,
        prompt_tokens=count("prompt_tokens"),
        completion_tokens=count("completion_tokens"),
        latency_s=float(latency),
        raw=raw if isinstance(raw, dict) else {},
    )


def _check_request(request: Any, fail: Any) -> None:
    if not isinstance(request, dict) or not isinstance(request.get("messages"), list):
        raise fail('"request" must be an object with a "messages" list')
    for message in request["messages"]:
        if (
            not isinstance(message, dict)
            or message.get("role") not in _ROLES
            or not isinstance(message.get("content"), str)
        ):
            raise fail(f'malformed message in "request": {str(message)[:80]}')
    structured = request.get("structured")
    if structured is not None and not (
        isinstance(structured, dict)
        and isinstance(structured.get("name"), str)
        and isinstance(structured.get("schema"), dict)
        and isinstance(structured.get("strict"), bool)
    ):
        raise fail('"request.structured" must be null or {"name", "schema", "strict"}')


class RecordingLLM:
    """Wraps any backend and appends every answered request to a transcript.

    Failed requests (the inner backend raised) are not recorded. Lines are appended and
    flushed one by one, so a run that crashes keeps what it recorded. Thread-safe.

    Args:
        inner: the backend that really answers.
        path: the JSONL transcript to append to (created with its directories).
        include_raw: also store the server's decoded response body.
    """

    def __init__(
        self, inner: LLM, path: str | os.PathLike[str], *, include_raw: bool = False
    ) -> None:
        self.inner = inner
        self.path = Path(path)
        self.include_raw = include_raw
        self._lock = threading.Lock()

    @property
    def name(self) -> str:
        """The inner backend's name (the recorder is transparent)."""
        return self.inner.name

    def __repr__(self) -> str:
        return f"RecordingLLM({self.inner!r}, {str(self.path)!r})"

    def complete(
        self, messages: Sequence[ChatMessage], *, structured: StructuredOutput | None = None
    ) -> LLMResponse:
        """Ask the inner backend and record its answer."""
        response = self.inner.complete(messages, structured=structured)
        self._write(messages, structured, response)
        return response

    async def acomplete(
        self, messages: Sequence[ChatMessage], *, structured: StructuredOutput | None = None
    ) -> LLMResponse:
        """Ask the inner backend (``asyncio``) and record its answer."""
        response = await self.inner.acomplete(messages, structured=structured)
        self._write(messages, structured, response)
        return response

    def _write(
        self,
        messages: Sequence[ChatMessage],
        structured: StructuredOutput | None,
        response: LLMResponse,
    ) -> None:
        request = request_record(messages, structured)
        answer: dict[str, Any] = {
            "text": response.text,
            "model": response.model,
            "prompt_tokens": response.prompt_tokens,
            "completion_tokens": response.completion_tokens,
            "latency_s": round(response.latency_s, 6),
        }
        if self.include_raw:
            answer["raw"] = plain(response.raw)
        record = {
            "fingerprint": _fingerprint_of(request),
            "request": request,
            "response": answer,
            "backend": self.inner.name,
            "recorded_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }
        line = json.dumps(record, ensure_ascii=False, default=str) + "\n"
        with self._lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a", encoding="utf-8") as handle:
                handle.write(line)
                handle.flush()
