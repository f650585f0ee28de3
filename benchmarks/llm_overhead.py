"""What the HTTP backend adds over a model server's own latency (issue 4, "Speed").

A loopback server (a minimal asyncio HTTP/1.1 keep-alive server in its own process, so
that it neither shares this interpreter's GIL nor adds thread switching) answers every
``/v1/chat/completions`` request after a fixed artificial latency (default 20 ms). Measured
side by side in one run:

* ``raw``: a minimal keep-alive ``http.client`` POST of the same body (the floor: the
  server's own HTTP handling plus the sleep);
* ``httpx``: a bare ``httpx.Client.post``;
* ``llm``: :meth:`gptally.llm.OpenAICompatibleLLM.complete` (request building, retries
  loop, deadline checks, JSON decoding, response parsing).

``overhead_ms`` is median(llm) - latency (everything that is not the server's sleep,
the server's own Python HTTP handling included, so an upper bound of the client's share);
``overhead_vs_raw_ms`` is median(llm) - median(raw). Target: under 2 ms. ``client_cpu_ms``
is the CPU time this (client) process spends per request: the same quantity measured
independently of what else the machine is running.

Then an async batch: 100 requests through :meth:`acomplete` with an ``asyncio.Semaphore``
of 8, against the ideal ``ceil(100 / 8) * latency`` (the issue's "about 100/8 latencies")
and against the same batch through a bare ``httpx.AsyncClient``.

Usage: ``python benchmarks/llm_overhead.py [--latency-ms 20] [--n 200] [--json]``.
"""

from __future__ import annotations

import argparse
import asyncio
import http.client
import json
import math
import multiprocessing
import multiprocessing.process
import statistics
import time
from typing import Any

import httpx

from gptally.llm import ChatMessage, OpenAICompatibleLLM

MESSAGES = [
    ChatMessage("system", "You estimate how safe the user feels. Answer [x] with x in [0, 2]."),
    ChatMessage("user", "I am very afraid of robots, please be careful."),
]
ANSWER = json.dumps(
    {
        "id": "chatcmpl-bench",
        "object": "chat.completion",
        "model": "bench-model",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": "[1.5]"}}],
        "usage": {"prompt_tokens": 40, "completion_tokens": 3, "total_tokens": 43},
    }
).encode()


async def _handle(
    reader: asyncio.StreamReader, writer: asyncio.StreamWriter, latency_s: float
) -> None:
    """Minimal HTTP/1.1 keep-alive handler: read a request, wait, answer ANSWER."""
    head = (
        b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
        b"Content-Length: " + str(len(ANSWER)).encode() + b"\r\n\r\n"
    )
    try:
        while True:
            header = await reader.readuntil(b"\r\n\r\n")
            length = 0
            for line in header.split(b"\r\n"):
                if line.lower().startswith(b"content-length:"):
                    length = int(line.split(b":", 1)[1])
            if length:
                await reader.readexactly(length)
            if latency_s > 0:
                await asyncio.sleep(latency_s)
            writer.write(head + ANSWER)
            await writer.drain()
    except (asyncio.IncompleteReadError, ConnectionError):
        pass
    finally:
        writer.close()


def _serve(latency_s: float, ports: Any) -> None:
    async def main() -> None:
        server = await asyncio.start_server(
            lambda r, w: _handle(r, w, latency_s), "127.0.0.1", 0, backlog=128
        )
        ports.put(server.sockets[0].getsockname()[1])
        async with server:
            await server.serve_forever()

    asyncio.run(main())


def start_server(latency_s: float) -> tuple[int, multiprocessing.process.BaseProcess]:
    """Start the loopback server in its own process; returns its port and the process."""
    context = multiprocessing.get_context("spawn")
    ports = context.Queue()
    process = context.Process(target=_serve, args=(latency_s, ports), daemon=True)
    process.start()
    return int(ports.get(timeout=30)), process


def timed(fn: Any, n: int, warmup: int = 10) -> tuple[list[float], float]:
    """Wall time of each call [s], and the client process's CPU time per call [s]."""
    for _ in range(warmup):
        fn()
    samples = []
    cpu_start = time.process_time()
    for _ in range(n):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return samples, (time.process_time() - cpu_start) / n


def summary(samples: list[float], cpu_s: float) -> dict[str, float]:
    ordered = sorted(samples)
    return {
        "median_ms": 1e3 * statistics.median(ordered),
        "p95_ms": 1e3 * ordered[min(len(ordered) - 1, int(0.95 * len(ordered)))],
        "client_cpu_ms": 1e3 * cpu_s,
    }


def run(latency_s: float, n: int, batch: int, concurrency: int) -> dict[str, Any]:
    port, process = start_server(latency_s)
    base_url = f"http://127.0.0.1:{port}/v1"
    llm = OpenAICompatibleLLM(model="bench-model", base_url=base_url, timeout_s=5.0)
    body = json.dumps(llm.request_body(MESSAGES)).encode()

    connection = http.client.HTTPConnection("127.0.0.1", port)

    def raw() -> None:
        connection.request(
            "POST", "/v1/chat/completions", body, {"Content-Type": "application/json"}
        )
        connection.getresponse().read()

    client = httpx.Client()

    def bare_httpx() -> None:
        client.post(f"{base_url}/chat/completions", content=body).read()

    def backend() -> None:
        llm.complete(MESSAGES)

    results: dict[str, Any] = {"latency_ms": 1e3 * latency_s, "n": n}
    for name, fn in (("raw", raw), ("httpx", bare_httpx), ("llm", backend)):
        results[name] = summary(*timed(fn, n))
    results["overhead_ms"] = results["llm"]["median_ms"] - 1e3 * latency_s
    results["overhead_vs_raw_ms"] = results["llm"]["median_ms"] - results["raw"]["median_ms"]
    connection.close()
    client.close()

    async def batch_run() -> float:
        semaphore = asyncio.Semaphore(concurrency)

        async def one() -> None:
            async with semaphore:
                await llm.acomplete(MESSAGES)

        await asyncio.gather(*(one() for _ in range(concurrency)))  # open the connections
        start, cpu_start = time.perf_counter(), time.process_time()
        await asyncio.gather(*(one() for _ in range(batch)))
        elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu_start
        await llm.aclose()
        return elapsed, cpu

    elapsed, cpu = asyncio.run(batch_run())

    async def bare_batch() -> float:
        semaphore = asyncio.Semaphore(concurrency)
        async with httpx.AsyncClient() as aclient:

            async def one() -> None:
                async with semaphore:
                    await aclient.post(f"{base_url}/chat/completions", content=body)

            await asyncio.gather(*(one() for _ in range(concurrency)))
            start = time.perf_counter()
            await asyncio.gather(*(one() for _ in range(batch)))
            return time.perf_counter() - start

    bare_elapsed = asyncio.run(bare_batch())
    ideal = math.ceil(batch / concurrency) * latency_s
    results["batch"] = {
        "requests": batch,
        "concurrency": concurrency,
        "elapsed_ms": 1e3 * elapsed,
        "ideal_ms": 1e3 * ideal,
        "issue_estimate_ms": 1e3 * batch / concurrency * latency_s,
        "ratio_to_ideal": elapsed / ideal if ideal > 0 else float("nan"),
        "client_cpu_ms_per_request": 1e3 * cpu / batch,
        "bare_httpx_elapsed_ms": 1e3 * bare_elapsed,
    }
    process.terminate()
    process.join(timeout=5)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--latency-ms", type=float, default=20.0, help="server latency [ms]")
    parser.add_argument("--n", type=int, default=200, help="sequential requests per client")
    parser.add_argument("--batch", type=int, default=100, help="async batch size")
    parser.add_argument("--concurrency", type=int, default=8, help="async concurrency limit")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    results = run(args.latency_ms / 1e3, args.n, args.batch, args.concurrency)
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print(f"server latency {results['latency_ms']:.1f} ms, {results['n']} sequential requests")
    for name in ("raw", "httpx", "llm"):
        r = results[name]
        print(
            f"  {name:6s} median {r['median_ms']:7.3f} ms   p95 {r['p95_ms']:7.3f} ms   "
            f"client CPU {r['client_cpu_ms']:6.3f} ms/request"
        )
    print(
        f"  backend overhead over the server latency: {results['overhead_ms']:.3f} ms "
        f"(over a raw http.client request: {results['overhead_vs_raw_ms']:.3f} ms; target < 2 ms)"
    )
    b = results["batch"]
    print(
        f"async batch of {b['requests']} with concurrency {b['concurrency']}: "
        f"{b['elapsed_ms']:.1f} ms vs ideal ceil(100/8) x latency = {b['ideal_ms']:.1f} ms "
        f"(100/8 x latency = {b['issue_estimate_ms']:.1f} ms; ratio {b['ratio_to_ideal']:.2f}); "
        f"client CPU {b['client_cpu_ms_per_request']:.3f} ms/request; "
        f"bare httpx.AsyncClient: {b['bare_httpx_elapsed_ms']:.1f} ms"
    )


if __name__ == "__main__":
    main()
