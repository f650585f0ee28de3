"""The HTTP provider shared by the OpenAI-compatible backends.

An :class:`OpenAICompatibleProvider` owns the connection settings of one model server
(base URL, API key, timeout, retry policy) and the ``httpx`` clients that talk to it: an
``httpx.Client`` for blocking calls and an ``httpx.AsyncClient`` for ``asyncio``. Both are
created lazily and closed by :meth:`OpenAICompatibleProvider.close` /
:meth:`OpenAICompatibleProvider.aclose` (or by using the provider as a context manager).
:class:`~gptally.llm.openai.OpenAICompatibleLLM` and
:class:`~gptally.llm.transcriber.OpenAICompatibleTranscriber` build on it, so a chat model
and a speech recogniser on the same server can share one provider.

Retries (:class:`RetryPolicy`): a request is retried after HTTP 408, 429 and 5xx answers,
connection errors and timeouts, at most ``max_retries`` times after the first attempt. The
wait before retry ``n`` (0-based) is ``backoff_s * 2**n`` plus up to 10 % jitter, or the
server's ``Retry-After`` (``retry-after-ms``) when it sends one, and never more than
``max_backoff_s``. Other answers (4xx, malformed bodies) are not retried.

Time bound: every attempt is abandoned after ``timeout_s``. With ``asyncio`` this is a hard
deadline over the whole attempt. The blocking client applies ``timeout_s`` to connecting,
sending and to every network read, and checks the attempt's deadline between reads, so
only a server that trickles its answer byte by byte, or one that is slow both to accept the
connection and to answer, can hold a blocking attempt for up to about ``2 * timeout_s``
(use the ``async`` methods for a hard deadline). The whole call therefore ends within
:attr:`OpenAICompatibleProvider.max_elapsed_s` ``= (max_retries + 1) * (timeout_s +
ATTEMPT_OVERHEAD_S) + max_retries * max_backoff_s`` (plus that trickle allowance for
blocking calls). :data:`ATTEMPT_OVERHEAD_S` is the client's own allowance per attempt: the
time an attempt or a backoff sleep may overrun its nominal length because the client
encodes, decodes and is woken up late by a busy scheduler. It is an allowance, not a
measured worst case; ``benchmarks/llm_overhead.py`` measures the real overhead (about a
millisecond on loopback). The HTTP transport is loaded when the provider is built and
anyio's asyncio backend when the async client is created, so the first request does not
spend its timeout on those imports.

Secrets: the API key is sent as ``Authorization: Bearer ...``. It never appears in ``repr``,
logs or error messages; response bodies quoted in errors have it masked.
"""

from __future__ import annotations

import asyncio
import email.utils
import logging
import math
import os
import random
import ssl
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import httpx

from gptally.errors import (
    ConfigError,
    LLMConnectionError,
    LLMError,
    LLMResponseError,
    LLMStatusError,
    LLMTimeoutError,
    ParameterError,
)

__all__ = [
    "ATTEMPT_OVERHEAD_S",
    "DEFAULT_BASE_URL",
    "MAX_RESPONSE_BYTES",
    "HTTPResult",
    "OpenAICompatibleProvider",
    "RetryPolicy",
    "resolve_api_key",
    "resolve_base_url",
]

logger = logging.getLogger("gptally.llm")

DEFAULT_BASE_URL = "https://api.openai.com/v1"
"""Base URL used when neither the argument nor the environment names one."""

BASE_URL_ENV = ("GPTALLY_BASE_URL", "OPENAI_BASE_URL")
API_KEY_ENV = ("GPTALLY_API_KEY", "OPENAI_API_KEY")

RETRY_STATUS = frozenset({408, 429})
"""Status codes retried besides every 5xx."""

_JITTER = 0.1  # fraction of the backoff added at random
ATTEMPT_OVERHEAD_S = 0.1
"""The client's own time allowance per attempt [s], included in ``max_elapsed_s``.

Covers what the nominal ``timeout_s`` and backoff waits do not: building and encoding the
request, decoding the answer, and a late wake-up of a timed-out read or a backoff sleep on
a loaded machine (CI runs on 2 shared cores). The overhead measured on loopback is about
1 ms per request (``benchmarks/llm_overhead.py``); the allowance is two orders larger so
that the documented bound holds under load, and it is small against real timeouts.
"""
MAX_RESPONSE_BYTES = 8 * 1024 * 1024
"""Default cap on a response body; a larger answer is an LLMResponseError (no retry)."""
_BODY_EXCERPT = 500  # characters of an error body kept in LLMStatusError


_SSL_LOCK = threading.Lock()
_SSL_CONTEXT: ssl.SSLContext | None = None


def _ssl_context() -> ssl.SSLContext:
    """One verifying TLS context for every client of the process.

    Building it loads the CA bundle (tens of milliseconds, more on a busy machine); sharing
    it makes creating a client cheap and keeps that cost out of the first request's time.
    """
    global _SSL_CONTEXT
    with _SSL_LOCK:
        if _SSL_CONTEXT is None:
            _SSL_CONTEXT = httpx.create_ssl_context()
        return _SSL_CONTEXT


_TRANSPORT_LOCK = threading.Lock()
_TRANSPORT_LOADED = False


def _load_transport() -> None:
    """Import httpx's HTTP transport once per process, outside any request's time.

    httpx loads its transport (httpcore, and with it any async backend that is installed)
    when the first client is created, which costs 0.1-0.25 s on a busy machine. Clients are
    created lazily at the first request, so without this the first request of a process
    would spend that time inside its own timeout budget.
    """
    global _TRANSPORT_LOADED
    if _TRANSPORT_LOADED:
        return
    context = _ssl_context()
    with _TRANSPORT_LOCK:
        if not _TRANSPORT_LOADED:
            httpx.HTTPTransport(verify=context).close()
            _TRANSPORT_LOADED = True


def _load_async_backend() -> None:
    """Load anyio's asyncio backend (httpx's async networking) outside any deadline.

    anyio imports it at the first network operation, which would otherwise spend 50-80 ms
    of a busy machine inside the first async attempt's hard deadline. Call from a running
    event loop.
    """
    if "anyio._backends._asyncio" in sys.modules:
        return
    try:
        import anyio

        anyio.current_time()  # resolves (imports) the running loop's backend
    except Exception:  # best effort: the request itself will load it
        logger.debug("could not preload anyio's asyncio backend", exc_info=True)


def resolve_base_url(base_url: str | None = None) -> str:
    """Return the server's base URL (``.../v1``), without a trailing slash.

    Order: the argument, ``$GPTALLY_BASE_URL``, ``$OPENAI_BASE_URL``, then
    :data:`DEFAULT_BASE_URL`. Empty values count as unset.

    Raises:
        ConfigError: the URL is not an absolute ``http(s)`` URL.
    """
    value = base_url or next((os.environ[k] for k in BASE_URL_ENV if os.environ.get(k)), None)
    value = (value or DEFAULT_BASE_URL).strip().rstrip("/")
    try:
        url = httpx.URL(value)
    except (httpx.InvalidURL, TypeError) as e:
        raise ConfigError(f"invalid base URL {_display_url(value)!r}: {e}") from e
    if url.scheme not in ("http", "https") or not url.host:
        raise ConfigError(
            f"invalid base URL {_display_url(value)!r}: expected http(s)://HOST[:PORT]/v1"
        )
    return value


def resolve_api_key(api_key: str | None = None) -> str | None:
    """Return the API key: the argument, ``$GPTALLY_API_KEY``, ``$OPENAI_API_KEY``, or None.

    Local servers (Ollama, vLLM, llama.cpp) usually need no key.
    """
    if api_key:
        return api_key
    return next((os.environ[k] for k in API_KEY_ENV if os.environ.get(k)), None)


@dataclass(frozen=True)
class RetryPolicy:
    """Bounded retries with exponential backoff.

    Attributes:
        max_retries: retries after the first attempt (0 = try once).
        backoff_s: wait before the first retry [s]; doubles with every retry.
        max_backoff_s: cap on any single wait, ``Retry-After`` included [s].
    """

    max_retries: int = 2
    backoff_s: float = 0.5
    max_backoff_s: float = 8.0

    def __post_init__(self) -> None:
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int):
            raise ParameterError("max_retries", self.max_retries, "must be an integer")
        if self.max_retries < 0:
            raise ParameterError("max_retries", self.max_retries, "must be >= 0")
        for name in ("backoff_s", "max_backoff_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ParameterError(name, value, "must be a finite number >= 0 [s]")

    def delay(self, retry: int, retry_after_s: float | None, rng: random.Random) -> float:
        """Wait before retry number ``retry`` (0-based) [s].

        Args:
            retry: how many retries were already made.
            retry_after_s: the server's ``Retry-After`` [s], if it sent one.
            rng: source of the jitter.
        """
        if retry_after_s is not None:
            return min(max(retry_after_s, 0.0), self.max_backoff_s)
        base = self.backoff_s * 2.0**retry
        return min(base * (1.0 + _JITTER * rng.random()), self.max_backoff_s)


@dataclass(frozen=True)
class HTTPResult:
    """A successful (2xx) HTTP answer.

    Attributes:
        status_code: the HTTP status code.
        headers: the response headers.
        content: the response body.
        latency_s: wall time of the call, retries and waits included [s].
        attempts: number of attempts made (1 = no retry).
    """

    status_code: int
    headers: httpx.Headers
    content: bytes
    latency_s: float
    attempts: int


class _Secret:
    """A string that never shows itself in ``repr`` or ``str``."""

    __slots__ = ("_value",)

    def __init__(self, value: str) -> None:
        self._value = value

    def get(self) -> str:
        return self._value

    def __repr__(self) -> str:
        return "'***'"

    __str__ = __repr__


class _RetryableError(Exception):
    """Internal: one attempt failed in a way worth retrying."""

    def __init__(self, error: LLMError, retry_after_s: float | None = None) -> None:
        super().__init__(str(error))
        self.error = error
        self.retry_after_s = retry_after_s


class OpenAICompatibleProvider:
    """Connection to one OpenAI-compatible server (OpenAI, Ollama ``/v1``, vLLM, llama.cpp).

    Args:
        base_url: server URL including the API prefix, e.g. ``http://localhost:11434/v1``;
            default from the environment (see :func:`resolve_base_url`).
        api_key: bearer token; default from the environment (see :func:`resolve_api_key`).
        timeout_s: time allowed for one attempt [s].
        max_retries: retries after the first attempt.
        backoff_s: wait before the first retry [s] (doubles each retry).
        max_backoff_s: cap on any single wait, ``Retry-After`` included [s].
        headers: extra HTTP headers sent with every request.
        seed: seed of the jitter generator (None = unpredictable).
        max_response_bytes: cap on a response body [bytes]; a server's answer is untrusted
            input, and a chat answer or transcript is a few kilobytes.

    Raises:
        ConfigError: invalid base URL.
        ParameterError: invalid timeout or retry settings.
    """

    def __init__(
        self,
        *,
        base_url: str | None = None,
        api_key: str | None = None,
        timeout_s: float = 30.0,
        max_retries: int = 2,
        backoff_s: float = 0.5,
        max_backoff_s: float = 8.0,
        headers: Mapping[str, str] | None = None,
        seed: int | None = None,
        max_response_bytes: int = MAX_RESPONSE_BYTES,
    ) -> None:
        if (
            isinstance(timeout_s, bool)
            or not isinstance(timeout_s, (int, float))
            or not math.isfinite(timeout_s)
            or timeout_s <= 0
        ):
            raise ParameterError("timeout_s", timeout_s, "must be a finite number > 0 [s]")
        self.base_url = resolve_base_url(base_url)
        key = resolve_api_key(api_key)
        self._api_key = _Secret(key) if key else None
        if isinstance(max_response_bytes, bool) or not isinstance(max_response_bytes, int):
            raise ParameterError("max_response_bytes", max_response_bytes, "must be an integer")
        if max_response_bytes <= 0:
            raise ParameterError("max_response_bytes", max_response_bytes, "must be > 0")
        self.max_response_bytes = max_response_bytes
        self.timeout_s = float(timeout_s)
        self.retry = RetryPolicy(max_retries, float(backoff_s), float(max_backoff_s))
        self._headers = {"User-Agent": "gptally", **dict(headers or {})}
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._client: httpx.Client | None = None
        self._aclient: httpx.AsyncClient | None = None
        self._aloop: asyncio.AbstractEventLoop | None = None
        self._closed = False
        self._ssl = _ssl_context()
        _load_transport()

    # -- properties -----------------------------------------------------------------------

    @property
    def max_retries(self) -> int:
        """Retries after the first attempt."""
        return self.retry.max_retries

    @property
    def has_api_key(self) -> bool:
        """Whether a key will be sent (the key itself is never exposed)."""
        return self._api_key is not None

    @property
    def max_elapsed_s(self) -> float:
        """Upper bound of one call when the server does not trickle its answer [s].

        ``(max_retries + 1) * (timeout_s + ATTEMPT_OVERHEAD_S) + max_retries *
        max_backoff_s``: every attempt may take its timeout plus the client's own
        allowance :data:`ATTEMPT_OVERHEAD_S`, and every retry waits at most
        ``max_backoff_s``.
        """
        r = self.retry
        per_attempt = self.timeout_s + ATTEMPT_OVERHEAD_S
        return (r.max_retries + 1) * per_attempt + r.max_retries * r.max_backoff_s

    def url(self, path: str) -> str:
        """Absolute URL of an endpoint path such as ``"/chat/completions"``."""
        return f"{self.base_url}/{path.lstrip('/')}"

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(base_url={_display_url(self.base_url)!r}, "
            f"api_key={'***' if self._api_key else None}, timeout_s={self.timeout_s}, "
            f"max_retries={self.retry.max_retries})"
        )

    # -- clients --------------------------------------------------------------------------

    def _request_headers(self) -> dict[str, str]:
        headers = dict(self._headers)
        if self._api_key is not None:
            headers["Authorization"] = f"Bearer {self._api_key.get()}"
        return headers

    def _timeout(self) -> httpx.Timeout:
        return httpx.Timeout(self.timeout_s)

    def _sync_client(self) -> httpx.Client:
        with self._lock:
            if self._closed:
                raise LLMError(f"{self!r} is closed")
            if self._client is None:
                self._client = httpx.Client(
                    timeout=self._timeout(), follow_redirects=False, verify=self._ssl
                )
            return self._client

    def _async_client(self) -> httpx.AsyncClient:
        loop = asyncio.get_running_loop()
        if self._closed:
            raise LLMError(f"{self!r} is closed")
        if self._aclient is None or self._aloop is not loop or self._aloop.is_closed():
            # An AsyncClient's connections belong to the loop that opened them: a new
            # event loop (e.g. a second asyncio.run) gets a fresh client.
            self._aclient = httpx.AsyncClient(
                timeout=self._timeout(), follow_redirects=False, verify=self._ssl
            )
            self._aloop = loop
            _load_async_backend()
        return self._aclient

    def close(self) -> None:
        """Close the blocking client (and forget the async one; see :meth:`aclose`)."""
        with self._lock:
            self._closed = True
            client, self._client = self._client, None
        if client is not None:
            client.close()
        self._aclient = None
        self._aloop = None

    async def aclose(self) -> None:
        """Close both clients (call it from the event loop that made the requests)."""
        aclient, self._aclient = self._aclient, None
        if aclient is not None and self._aloop is asyncio.get_running_loop():
            await aclient.aclose()
        self.close()

    def __enter__(self) -> OpenAICompatibleProvider:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    async def __aenter__(self) -> OpenAICompatibleProvider:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    # -- requests -------------------------------------------------------------------------

    def post(
        self,
        path: str,
        *,
        json: Any = None,
        data: Mapping[str, str] | None = None,
        files: Mapping[str, tuple[str, bytes, str]] | None = None,
    ) -> HTTPResult:
        """POST to ``{base_url}/{path}`` with retries (blocking).

        Returns:
            the first 2xx answer.

        Raises:
            LLMStatusError: a non-2xx answer that is not retried, or the last one.
            LLMTimeoutError: the last attempt timed out.
            LLMConnectionError: the last attempt could not reach the server.
        """
        client = self._sync_client()
        url = self.url(path)
        start = time.perf_counter()
        retry = 0
        while True:
            try:
                status, headers, content = self._attempt(client, url, json, data, files)
                return HTTPResult(status, headers, content, time.perf_counter() - start, retry + 1)
            except _RetryableError as failure:
                if retry >= self.retry.max_retries:
                    raise self._exhausted(failure, retry + 1) from failure.error.__cause__
                wait = self.retry.delay(retry, failure.retry_after_s, self._rng)
                logger.info("retrying %s in %.3f s after: %s", _display_url(url), wait, failure)
                time.sleep(wait)
                retry += 1

    async def apost(
        self,
        path: str,
        *,
        json: Any = None,
        data: Mapping[str, str] | None = None,
        files: Mapping[str, tuple[str, bytes, str]] | None = None,
    ) -> HTTPResult:
        """POST to ``{base_url}/{path}`` with retries (``asyncio``); see :meth:`post`."""
        client = self._async_client()
        url = self.url(path)
        start = time.perf_counter()
        retry = 0
        while True:
            try:
                status, headers, content = await self._aattempt(client, url, json, data, files)
                return HTTPResult(status, headers, content, time.perf_counter() - start, retry + 1)
            except _RetryableError as failure:
                if retry >= self.retry.max_retries:
                    raise self._exhausted(failure, retry + 1) from failure.error.__cause__
                wait = self.retry.delay(retry, failure.retry_after_s, self._rng)
                logger.info("retrying %s in %.3f s after: %s", _display_url(url), wait, failure)
                await asyncio.sleep(wait)
                retry += 1

    def _attempt(
        self,
        client: httpx.Client,
        url: str,
        json: Any,
        data: Mapping[str, str] | None,
        files: Mapping[str, tuple[str, bytes, str]] | None,
    ) -> tuple[int, httpx.Headers, bytes]:
        deadline = time.monotonic() + self.timeout_s
        try:
            with client.stream(
                "POST", url, json=json, data=data, files=files, headers=self._request_headers()
            ) as response:
                chunks: list[bytes] = []
                size = 0
                for chunk in response.iter_bytes():
                    size += len(chunk)
                    if size > self.max_response_bytes:
                        raise self._too_large(url)
                    chunks.append(chunk)
                    if time.monotonic() > deadline:
                        raise _RetryableError(self._timed_out(url))
                return self._check(response.status_code, response.headers, b"".join(chunks))
        except httpx.HTTPError as e:
            raise self._translate(e, url) from e

    async def _aattempt(
        self,
        client: httpx.AsyncClient,
        url: str,
        json: Any,
        data: Mapping[str, str] | None,
        files: Mapping[str, tuple[str, bytes, str]] | None,
    ) -> tuple[int, httpx.Headers, bytes]:
        async def once() -> tuple[int, httpx.Headers, bytes]:
            async with client.stream(
                "POST", url, json=json, data=data, files=files, headers=self._request_headers()
            ) as response:
                chunks: list[bytes] = []
                size = 0
                async for chunk in response.aiter_bytes():
                    size += len(chunk)
                    if size > self.max_response_bytes:
                        raise self._too_large(url)
                    chunks.append(chunk)
                return response.status_code, response.headers, b"".join(chunks)

        try:
            status, headers, content = await asyncio.wait_for(once(), self.timeout_s)
        except asyncio.TimeoutError as e:
            error = self._timed_out(url)
            error.__cause__ = e
            raise _RetryableError(error) from e
        except httpx.HTTPError as e:
            raise self._translate(e, url) from e
        return self._check(status, headers, content)

    def _check(
        self, status: int, headers: httpx.Headers, content: bytes
    ) -> tuple[int, httpx.Headers, bytes]:
        if 200 <= status < 300:
            return status, headers, content
        body = self.redact(content.decode("utf-8", errors="replace"))[:_BODY_EXCERPT]
        error = LLMStatusError(status, body, f"HTTP {status}: {_error_message(body)}")
        if status in RETRY_STATUS or status >= 500:
            raise _RetryableError(error, _retry_after_s(headers))
        raise error

    def _too_large(self, url: str) -> LLMResponseError:
        return LLMResponseError(
            f"POST {_display_url(url)}: response body exceeds {self.max_response_bytes} bytes"
        )

    def _timed_out(self, url: str) -> LLMTimeoutError:
        return LLMTimeoutError(f"POST {_display_url(url)} timed out after {self.timeout_s:g} s")

    def _translate(self, e: httpx.HTTPError, url: str) -> Exception:
        where = f"POST {_display_url(url)}"
        error: LLMError
        if isinstance(e, httpx.TimeoutException):
            error = self._timed_out(url)
        elif isinstance(e, httpx.TransportError):
            detail = self.redact(str(e))[:200] or type(e).__name__
            error = LLMConnectionError(f"{where} failed: {detail}")
        else:
            return LLMError(f"{where} failed: {self.redact(str(e))[:200]}")
        error.__cause__ = e
        return _RetryableError(error)

    def _exhausted(self, failure: _RetryableError, attempts: int) -> LLMError:
        error = failure.error
        suffix = f" (gave up after {attempts} attempt{'s' if attempts > 1 else ''})"
        if isinstance(error, LLMStatusError):
            return LLMStatusError(error.status_code, error.body, str(error) + suffix)
        return type(error)(str(error) + suffix)

    def redact(self, text: str) -> str:
        """``text`` with the API key masked (for error messages quoting server output)."""
        if self._api_key is not None and self._api_key.get():
            text = text.replace(self._api_key.get(), "***")
        return text


def _display_url(url: str) -> str:
    """The URL without any ``user:password@`` part."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        return url
    netloc, slash, path = rest.partition("/")
    return f"{scheme}://{netloc.rpartition('@')[2]}{slash}{path}"


def _error_message(body: str) -> str:
    """The ``error.message`` of an OpenAI-style error body, else the body's start."""
    import json

    try:
        decoded = json.loads(body)
    except ValueError:
        return body[:200]
    if isinstance(decoded, dict):
        err = decoded.get("error")
        if isinstance(err, dict) and isinstance(err.get("message"), str):
            return str(err["message"])[:200]
        if isinstance(err, str):
            return err[:200]
        if isinstance(decoded.get("detail"), str):  # FastAPI-based servers (vLLM)
            return str(decoded["detail"])[:200]
    return body[:200]


def _retry_after_s(headers: httpx.Headers) -> float | None:
    """The server's requested wait [s] from ``retry-after-ms`` or ``Retry-After``."""
    ms = headers.get("retry-after-ms")
    if ms is not None:
        try:
            value = float(ms) / 1000.0
            if math.isfinite(value):
                return max(value, 0.0)
        except ValueError:
            pass
    text = headers.get("retry-after")
    if text is None:
        return None
    try:
        value = float(text)
        return max(value, 0.0) if math.isfinite(value) else None
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(text)
    except (TypeError, ValueError):
        return None
    return max(when.timestamp() - time.time(), 0.0)
