"""openai_compatible against real HTTP servers on 127.0.0.1, started and stopped here.

Most tests use a small OpenAI-style server written below (http.server) and backed by the tiny
local model, because it can be made to return log-probabilities, fail, stall or answer garbage
on demand. One test runs ``transformers serve`` on the same model folder, which ignores
``logprobs``/``echo``, so it checks that the backend falls back to constrained choice.
"""

from __future__ import annotations

import http.server
import importlib.util
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest
from test_llm_backends import _reference, needs_torch, tiny_model_dir

from chatmpc_core.api.interfaces import Context, ParameterSpec
from chatmpc_core.api.llm import LLMError, LLMTimeout

ROOT = Path(__file__).resolve().parents[2]
pytestmark = needs_torch


class TinyLM:
    """Token log-probabilities and greedy answers from the tiny model, for the server."""

    def __init__(self, folder: Path) -> None:
        import torch
        from transformers import AutoModelForCausalLM, AutoTokenizer

        self.torch = torch
        self.tok = AutoTokenizer.from_pretrained(folder)
        self.model = AutoModelForCausalLM.from_pretrained(folder).eval()
        self.lock = threading.Lock()

    def _logp(self, ids):
        with self.lock, self.torch.no_grad():
            return self.torch.log_softmax(self.model(self.torch.tensor([ids])).logits[0], dim=-1)

    def echo(self, text: str) -> dict:
        ids = self.tok(text)["input_ids"]
        logp = self._logp(ids)
        tokens = [self.tok.decode([i]) for i in ids]
        offsets, at = [], 0
        for t in tokens:
            offsets.append(at)
            at += len(t)
        values = [None] + [float(logp[k - 1, ids[k]]) for k in range(1, len(ids))]
        nxt = int(logp[-1].argmax())
        return {
            "tokens": tokens + [self.tok.decode([nxt])],
            "token_logprobs": values + [float(logp[-1, nxt])],
            "text_offset": offsets + [at],
        }

    def answer(self, prompt: str, max_tokens: int, top: int, forced: str | None) -> tuple[str, list]:
        """A greedy answer (or ``forced``, scored as if the model had said it) with per-token
        log-probabilities and the ``top`` best alternatives at each step."""
        ids = self.tok(prompt)["input_ids"]
        want = self.tok(forced, add_special_tokens=False)["input_ids"] if forced is not None else None
        steps, out = [], []
        for k in range(len(want) if want is not None else max_tokens):
            logp = self._logp(ids)[-1]
            nxt = want[k] if want is not None else int(logp.argmax())
            best = self.torch.topk(logp, top)
            steps.append({
                "token": self.tok.decode([nxt]),
                "logprob": float(logp[nxt]),
                "top_logprobs": [
                    {"token": self.tok.decode([int(i)]), "logprob": float(v)}
                    for v, i in zip(best.values, best.indices)
                ],
            })
            ids.append(nxt)
            out.append(nxt)
        return (forced if forced is not None else self.tok.decode(out)), steps


class Handler(http.server.BaseHTTPRequestHandler):
    def log_message(self, *args):  # keep test output clean
        pass

    def _send(self, code: int, payload) -> None:
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        self.send_response(code)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        try:
            self.wfile.write(data)
        except BrokenPipeError:  # the client gave up waiting, as the timeout tests make it
            pass

    def do_POST(self):
        srv = self.server
        body = json.loads(self.rfile.read(int(self.headers.get("Content-Length", 0))))
        srv.requests.append((self.path, dict(self.headers), body))
        if srv.delay_s:
            time.sleep(srv.delay_s)
        if srv.fail_next > 0:
            srv.fail_next -= 1
            return self._send(500, {"error": "overloaded"})
        if srv.garbage:
            return self._send(200, b"<html>not json</html>")
        if self.path == "/v1/completions":
            prompts = body["prompt"] if isinstance(body["prompt"], list) else [body["prompt"]]
            choices = []
            for i, prompt in enumerate(prompts):
                lp = srv.lm.echo(prompt)
                choice = {"index": i, "text": prompt + lp["tokens"][-1], "finish_reason": "length"}
                if srv.echo_logprobs and body.get("echo") and body.get("logprobs") is not None:
                    choice["logprobs"] = lp
                choices.append(choice)
            return self._send(200, {"object": "text_completion", "choices": choices})
        if self.path == "/v1/chat/completions":
            text = "".join(f"{m['role']}: {m['content']}\n" for m in body["messages"]) + "assistant:"
            content, steps = srv.lm.answer(
                text, int(body.get("max_tokens", 8)), int(body.get("top_logprobs") or 5), srv.forced
            )
            choice = {"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}
            if srv.chat_logprobs and body.get("logprobs"):
                choice["logprobs"] = {"content": steps}
            return self._send(200, {"object": "chat.completion", "choices": [choice]})
        return self._send(404, {"error": f"no route {self.path}"})


@pytest.fixture(scope="module")
def server():
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    srv.lm = TinyLM(tiny_model_dir())
    srv.daemon_threads = True
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()
    thread.join(timeout=5)


@pytest.fixture
def stub(server):
    """The server with default behaviour, its request log emptied."""
    server.requests = []
    server.delay_s, server.fail_next, server.garbage, server.forced = 0.0, 0, False, None
    server.echo_logprobs = server.chat_logprobs = True
    return server


def backend(srv, **params):
    from chatmpc_plugins.llm_backends.openai_compatible import OpenAICompatibleBackend as B

    base = f"http://127.0.0.1:{srv.server_address[1]}/v1" if srv is not None else params.pop("base_url")
    return B(B.Params(base_url=base, **{"model": "tiny", **params}), Context())


PROMPT = "Message: Too close to the vase.\nIntent:"
CONTS = [" away_from_vase", " closer_to_toy", " none"]


def test_completions_mode_scores_exactly(stub):
    got = backend(stub, mode="completions").score(PROMPT, CONTS)
    assert got == pytest.approx([_reference(tiny_model_dir(), PROMPT, c) for c in CONTS], abs=1e-4)
    ((path, _, body),) = stub.requests  # every continuation in one request
    assert path == "/v1/completions" and body["echo"] is True and len(body["prompt"]) == 3


def test_auto_mode_finds_what_the_server_offers(stub):
    b = backend(stub)
    b.score(PROMPT, CONTS)
    assert b.mode == "completions" and b.can_score
    stub.echo_logprobs = False
    b = backend(stub)
    assert len(b.score(PROMPT, CONTS)) == 3 and b.mode == "chat"
    stub.chat_logprobs = False
    b = backend(stub)
    assert not b.can_score and b.mode == "choice"
    with pytest.raises(LLMError, match="only choice"):
        b.score(PROMPT, CONTS)


def test_chat_mode_reads_the_answer_tokens(stub):
    stub.forced = "closer_to_toy"
    scores = backend(stub, mode="chat").score(PROMPT, CONTS)
    _, _, body = stub.requests[-1]
    assert body["logprobs"] is True and body["top_logprobs"] == 20
    assert "closer_to_toy" in body["messages"][0]["content"]
    # The answered label scores the sum of its tokens' log-probabilities.
    _, steps = stub.lm.answer(
        "".join(f"{m['role']}: {m['content']}\n" for m in body["messages"]) + "assistant:", 0, 20, "closer_to_toy"
    )
    assert scores[1] == pytest.approx(sum(s["logprob"] for s in steps), abs=1e-5)


def test_path_score():
    from chatmpc_plugins.llm_backends.openai_compatible import path_score

    steps = [
        (" away", -0.1, {" away": -0.1, " closer": -2.5, " none": -4.0}),
        ("_from", -0.01, {"_from": -0.01}),
        ("_vase", -0.2, {"_vase": -0.2, "_toy": -1.8}),
    ]
    assert path_score("away_from_vase", steps) == pytest.approx(-0.31)
    assert path_score("away_from_toy", steps) == pytest.approx(-0.1 - 0.01 - 1.8)
    assert path_score("closer_to_toy", steps) == pytest.approx(-2.5)
    assert path_score("none", steps) == pytest.approx(-4.0)
    assert path_score("stop", steps) == pytest.approx(-4.0 - 1.0)  # not listed: below them all
    assert path_score("away_from_vase", [(" away_from_vase.", -0.3, {})]) == pytest.approx(-0.3)


def test_choice_mode_accepts_only_a_label(stub):
    stub.forced = "closer_to_toy"
    b = backend(stub, mode="choice")
    assert not b.can_score
    assert b.choose(PROMPT, CONTS) == " closer_to_toy"
    stub.forced = "I would say the toy"
    with pytest.raises(LLMError, match="none of"):
        b.choose(PROMPT, CONTS)


def test_choice_mode_asks_the_server_to_constrain(stub):
    stub.forced = '{"label": "none"}'
    assert backend(stub, mode="choice", constrain="json_schema").choose(PROMPT, CONTS) == " none"
    _, _, body = stub.requests[-1]
    assert body["response_format"]["json_schema"]["schema"]["properties"]["label"]["enum"] == [
        "away_from_vase", "closer_to_toy", "none",
    ]
    stub.forced = "none"
    backend(stub, mode="choice", constrain="grammar").choose(PROMPT, CONTS)
    assert stub.requests[-1][2]["grammar"] == 'root ::= "away_from_vase" | "closer_to_toy" | "none"'
    backend(stub, mode="choice", constrain="guided_choice").choose(PROMPT, CONTS)
    assert stub.requests[-1][2]["guided_choice"] == ["away_from_vase", "closer_to_toy", "none"]


def test_a_stalled_server_times_out_within_the_bound(stub):
    stub.delay_s = 3.0
    b = backend(stub, mode="completions", timeout_s=0.3, retries=1, retry_backoff_s=0.05)
    start = time.perf_counter()
    with pytest.raises(LLMTimeout):
        b.score(PROMPT, CONTS, timeout_s=0.5)
    assert time.perf_counter() - start < 1.5
    assert len(stub.requests) <= 2


def test_server_errors_are_retried_a_bounded_number_of_times(stub):
    stub.fail_next = 1
    assert len(backend(stub, mode="completions", retries=1, retry_backoff_s=0.01).score(PROMPT, CONTS)) == 3
    assert len(stub.requests) == 2
    stub.requests.clear()
    stub.fail_next = 5
    with pytest.raises(LLMError, match="HTTP 500"):
        backend(stub, mode="completions", retries=2, retry_backoff_s=0.01).score(PROMPT, CONTS)
    assert len(stub.requests) == 3


def test_garbage_is_an_error(stub):
    stub.garbage = True
    with pytest.raises(LLMError, match="not JSON"):
        backend(stub, mode="completions").score(PROMPT, CONTS)


def test_nobody_listening_is_an_error_quickly():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    b = backend(None, base_url=f"http://127.0.0.1:{port}/v1", mode="completions", retries=1, retry_backoff_s=0.01)
    start = time.perf_counter()
    with pytest.raises(LLMError, match="cannot reach"):
        b.score(PROMPT, CONTS)
    assert time.perf_counter() - start < 2


def test_the_api_key_comes_from_the_named_variable(stub, monkeypatch):
    monkeypatch.setenv("CHATMPC_TEST_KEY", "sekrit")
    backend(stub, mode="completions", api_key_env="CHATMPC_TEST_KEY").score(PROMPT, CONTS)
    assert stub.requests[-1][1]["Authorization"] == "Bearer sekrit"
    monkeypatch.delenv("CHATMPC_TEST_KEY")
    backend(stub, mode="completions", api_key_env="CHATMPC_TEST_KEY").score(PROMPT, CONTS)
    assert "Authorization" not in stub.requests[-1][1]


def test_the_extractor_over_http_and_with_the_server_gone(stub):
    from chatmpc_core.language.interpreter import Interpreter
    from chatmpc_plugins.extractors.fewshot_llm import FewShotLLMExtractor as X
    from chatmpc_plugins.updaters.multiplicative import MultiplicativeUpdater as U

    theta = (ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0))
    ctx = Context(base_dirs=(ROOT / "configs",), parameters=theta)
    block = {"type": "openai_compatible", "base_url": f"http://127.0.0.1:{stub.server_address[1]}/v1",
             "model": "tiny", "mode": "completions", "timeout_s": 2, "retries": 0}
    params = X.Params.model_validate(
        {"intents": "intents/navigation.yaml", "backend": block, "retrieval": "lexical", "demonstrations": 4},
        context={"context": ctx},
    )
    interp = Interpreter(X(params, ctx), U(U.Params(eta0=2.0), ctx), theta)
    result = interp.interpret("Separate from the vase.")
    assert result.error is None and (result.intent in X(params, ctx).labels or not result.understood)
    stub.fail_next = 10
    result = interp.interpret("Separate from the vase.")
    assert not result.understood and not result.changed and "HTTP 500" in result.error


# --- transformers serve -----------------------------------------------------------------------------


def _serve_available() -> bool:
    return shutil.which("transformers") is not None and all(
        importlib.util.find_spec(m) is not None for m in ("fastapi", "uvicorn")
    )


@pytest.mark.skipif(not _serve_available(), reason="transformers serve needs: pip install 'transformers[serving]'")
def test_transformers_serve_is_used_through_constrained_choice(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    folder = tiny_model_dir(chat_template=True)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    log = open(tmp_path / "serve.log", "w")
    proc = subprocess.Popen(
        [shutil.which("transformers"), "serve", "--host", "127.0.0.1", "--port", str(port),
         "--device", "cpu", "--log-level", "warning", str(folder)],
        stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=1).read()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    log.flush()
                    pytest.fail("transformers serve did not start:\n" + (tmp_path / "serve.log").read_text()[-2000:])
                time.sleep(0.5)
        b = backend(None, base_url=f"http://127.0.0.1:{port}/v1", model=str(folder), timeout_s=60)
        assert not b.can_score and b.mode == "choice"  # it ignores logprobs and echo
        labels = ["away_from_vase", "closer_to_toy", "none"]
        try:
            assert b.choose("Too close to the vase. Intent:", labels) in labels
        except LLMError as exc:  # a random model's answer is rarely a label, and never read as one
            assert "none of" in str(exc)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        log.close()
