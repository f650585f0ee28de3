"""03 -- Plug in an OpenAI-compatible server (OpenAI, Ollama, vLLM, llama.cpp ...).

To stay offline, this example starts its own tiny server on 127.0.0.1 that imitates
``POST /v1/chat/completions`` and answers like a model would: ``[1.5]`` to Prompt 2
(GPT_f) and ``[1]`` (wait) to Prompt 3 (decision). Point ``base_url`` at a real server
instead (``http://localhost:11434/v1`` for Ollama) and nothing else changes; on the
command line that is ``--llm openai:MODEL --base-url URL``.
Run: ``python examples/03_openai_compatible_server.py``.
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from gptally.decision import LLMDecider, decision_states
from gptally.language import estimate_gpt_factor_detailed
from gptally.llm import OpenAICompatibleLLM


class FakeModel(BaseHTTPRequestHandler):
    """Answers chat completions: '[1.5]' for the GPT_f prompt, '[1]' otherwise."""

    def do_POST(self) -> None:
        body: dict[str, Any] = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        prompt = "\n".join(m["content"] for m in body["messages"])
        answer = "[1.5]" if "suggest a safety index" in prompt else "[1]"
        reply = json.dumps(
            {
                "id": "chatcmpl-example",
                "object": "chat.completion",
                "model": body.get("model", "fake"),
                "choices": [{"index": 0, "message": {"role": "assistant", "content": answer}}],
                "usage": {"prompt_tokens": len(prompt) // 4, "completion_tokens": 3},
            }
        ).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(reply)))
        self.end_headers()
        self.wfile.write(reply)

    def log_message(self, format: str, *args: Any) -> None:  # keep the output clean
        pass


server = ThreadingHTTPServer(("127.0.0.1", 0), FakeModel)
threading.Thread(target=server.serve_forever, daemon=True).start()
base_url = f"http://127.0.0.1:{server.server_address[1]}/v1"

llm = OpenAICompatibleLLM(model="my-model", base_url=base_url, api_key="not-needed")
estimate = estimate_gpt_factor_detailed("I am heartbroken", llm)
print(f"GPT_f = {estimate.gpt_factor} ({estimate.source}, raw answer {estimate.raw_text!r})")

state = decision_states()[0]  # picking, < 0.2 m from the block, layout 1
outcome = LLMDecider(llm).decide(state.context)
print(f"decision in '{state.describe()}': {outcome.decision.label if outcome.decision else None}")

server.shutdown()
server.server_close()
