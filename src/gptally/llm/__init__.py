"""Language-model backends behind one protocol (:class:`LLM`).

* :class:`OpenAICompatibleLLM` — any ``/v1/chat/completions`` server (OpenAI, Ollama,
  vLLM, llama.cpp), with bounded retries and gptally's own errors.
* :class:`ReplayLLM` / :class:`RecordingLLM` — answer from, or record, a JSONL transcript.
* :class:`ScriptedLLM` / :class:`FunctionLLM` — built-in test models (no network).
* :class:`OpenAICompatibleTranscriber` — speech to text over ``/v1/audio/transcriptions``.
* :class:`LlamaCppLLM` — an in-process GGUF model (extra ``local``, optional).
* :func:`llm_from_spec` / :func:`add_llm_arguments` — the ``--llm SPEC`` of the CLI.
"""

from gptally.llm.base import LLM, ChatMessage, LLMResponse, StructuredOutput
from gptally.llm.local import LlamaCppLLM
from gptally.llm.openai import (
    OpenAICompatibleLLM,
    parse_chat_completion,
    structured_response_format,
)
from gptally.llm.provider import (
    DEFAULT_BASE_URL,
    HTTPResult,
    OpenAICompatibleProvider,
    RetryPolicy,
    resolve_api_key,
    resolve_base_url,
)
from gptally.llm.replay import (
    RecordingLLM,
    ReplayFileError,
    ReplayLLM,
    request_fingerprint,
    request_record,
)
from gptally.llm.spec import (
    OFFLINE,
    SpecFactory,
    add_llm_arguments,
    bundled_transcripts,
    llm_from_args,
    llm_from_spec,
    register_llm_spec,
)
from gptally.llm.testing import FunctionLLM, ScriptedCall, ScriptedLLM, ScriptExhaustedError
from gptally.llm.transcriber import (
    MAX_RECORDING_S,
    OpenAICompatibleTranscriber,
    PreparedAudio,
    SpeechConnectionError,
    SpeechError,
    SpeechResponseError,
    SpeechStatusError,
    SpeechTimeoutError,
    prepare_audio,
)

__all__ = [
    "DEFAULT_BASE_URL",
    "LLM",
    "MAX_RECORDING_S",
    "OFFLINE",
    "ChatMessage",
    "FunctionLLM",
    "HTTPResult",
    "LLMResponse",
    "LlamaCppLLM",
    "OpenAICompatibleLLM",
    "OpenAICompatibleProvider",
    "OpenAICompatibleTranscriber",
    "PreparedAudio",
    "RecordingLLM",
    "ReplayFileError",
    "ReplayLLM",
    "RetryPolicy",
    "ScriptExhaustedError",
    "ScriptedCall",
    "ScriptedLLM",
    "SpecFactory",
    "SpeechConnectionError",
    "SpeechError",
    "SpeechResponseError",
    "SpeechStatusError",
    "SpeechTimeoutError",
    "StructuredOutput",
    "add_llm_arguments",
    "bundled_transcripts",
    "llm_from_args",
    "llm_from_spec",
    "parse_chat_completion",
    "prepare_audio",
    "register_llm_spec",
    "request_fingerprint",
    "request_record",
    "resolve_api_key",
    "resolve_base_url",
    "structured_response_format",
]
