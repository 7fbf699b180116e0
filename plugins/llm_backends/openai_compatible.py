"""``openai_compatible`` backend: a model behind an OpenAI-style HTTP API (Ollama, vLLM,
llama.cpp's server, ``transformers serve``, a hosted service).

Standard library only. Three ways to use a server, tried in this order by ``mode: auto`` and
remembered once one works:

* ``completions``: ``/completions`` with ``echo`` and ``logprobs`` returns the log-probability
  of every prompt token, so each continuation is scored exactly;
* ``chat``: ``/chat/completions`` with ``logprobs``/``top_logprobs``: the model answers, and each
  label is scored along the answer's tokens (a label that leaves the answer is scored by the
  token where it leaves, an optimistic bound, so abstention errs on the safe side);
* ``choice``: no log-probabilities at all: the model's answer must be one of the labels exactly
  (optionally enforced by the server: JSON schema, vLLM's choice, llama.cpp's grammar);
  anything else is an error, never interpreted.
"""

from __future__ import annotations

import http.client
import json
import os
import socket
import threading
import time
import urllib.parse
from typing import Any, Literal, Sequence

from pydantic import Field, field_validator

from chatmpc_core import Params, hookimpl
from chatmpc_core.api.llm import Deadline, LLMBackend, LLMError, LLMTimeout, match_label

Mode = Literal["completions", "chat", "choice"]


class OpenAIParams(Params):
    base_url: str = Field(description="The API root, e.g. http://127.0.0.1:11434/v1 for Ollama.")
    model: str = Field(description="The model name the server knows.")
    api_key_env: str | None = Field(
        "OPENAI_API_KEY",
        description="Environment variable holding the API key (sent only when it is set).",
    )
    mode: Literal["auto", "completions", "chat", "choice"] = Field(
        "auto", description="How labels are scored; auto tries completions, chat, then choice."
    )
    constrain: Literal["none", "json_schema", "guided_choice", "grammar"] = Field(
        "none",
        description="How the server is told to answer with a label in choice mode: an OpenAI "
        "JSON schema, vLLM's guided_choice, or a llama.cpp grammar.",
    )
    top_logprobs: int = Field(20, ge=1, le=20, description="Alternatives per token in chat mode.")
    max_answer_tokens: int = Field(16, ge=1, le=4096, description="Longest answer in chat and choice modes.")
    timeout_s: float = Field(10.0, gt=0, description="Longest wait for one HTTP request.")
    retries: int = Field(1, ge=0, le=5, description="Retries after a connection error or 5xx/429.")
    retry_backoff_s: float = Field(0.2, ge=0, description="Wait before the first retry; doubles.")
    headers: dict[str, str] = Field(default_factory=dict, description="Extra HTTP headers.")

    @field_validator("base_url")
    @classmethod
    def _url(cls, url: str) -> str:
        if not url.startswith(("http://", "https://")):
            raise ValueError("base_url must start with http:// or https://")
        return url.rstrip("/")


class _Unsupported(LLMError):
    """The server refused a request shape (4xx) or left out what was asked for."""


class OpenAICompatibleBackend(LLMBackend):
    Params = OpenAIParams

    def __init__(self, params: OpenAIParams, context) -> None:
        super().__init__(params, context)
        self.mode: Mode | None = None if params.mode == "auto" else params.mode

    # --- HTTP ------------------------------------------------------------------------------------

    def _post(self, path: str, body: dict, deadline: Deadline) -> dict:
        p = self.params
        headers = {"Content-Type": "application/json", "Accept": "application/json", **p.headers}
        key = os.environ.get(p.api_key_env) if p.api_key_env else None
        if key:
            headers["Authorization"] = f"Bearer {key}"
        data = json.dumps(body).encode()
        wait = p.retry_backoff_s
        for attempt in range(p.retries + 1):
            left = min(p.timeout_s, deadline.left())
            if left <= 0:
                raise LLMTimeout(f"{p.base_url} did not answer in time")
            try:
                status, raw = _http_post(p.base_url + path, data, headers, left)
                if status < 400:
                    break
                detail = raw[:300].decode(errors="replace")
                if status == 429 or status >= 500:
                    error: LLMError = LLMError(f"{p.base_url}{path}: HTTP {status}: {detail}")
                else:
                    raise _Unsupported(f"{p.base_url}{path}: HTTP {status}: {detail}")
            except TimeoutError:
                error = LLMTimeout(f"{p.base_url}{path} did not answer within {left:.3g} s")
            except _TooLarge as exc:
                raise LLMError(f"{p.base_url}{path}: {exc}") from None
            except (http.client.HTTPException, ConnectionError, OSError, ValueError) as exc:
                error = LLMError(f"cannot reach {p.base_url}{path}: {exc or type(exc).__name__}")
            if attempt == p.retries or deadline.left() <= wait:
                raise error
            time.sleep(wait)
            wait *= 2
        try:
            answer = json.loads(raw)
        except (ValueError, RecursionError):
            raise LLMError(f"{p.base_url}{path} answered with something that is not JSON") from None
        choices = answer.get("choices") if isinstance(answer, dict) else None
        if not isinstance(choices, list) or not choices:
            raise LLMError(f"{p.base_url}{path} answered without choices")
        return answer

    # --- the three modes ---------------------------------------------------------------------------

    def _resolve(self, deadline: Deadline) -> Mode:
        """The mode in use; in auto mode, found by trying each with a one-word probe."""
        if self.mode is not None:
            return self.mode
        probe = "Say yes"
        for mode, attempt in (
            ("completions", lambda: self._completions(probe, ["."], deadline)),
            ("chat", lambda: self._chat(probe, ["yes"], deadline)),
        ):
            try:
                attempt()
            except _Unsupported:
                continue
            self.mode = mode
            return mode
        self.mode = "choice"
        return "choice"

    @property
    def can_score(self) -> bool:  # type: ignore[override]
        return self._resolve(Deadline(self.params.timeout_s)) != "choice"

    def score(self, prompt: str, continuations: Sequence[str], timeout_s: float | None = None) -> list[float]:
        return _checked(self._score, prompt, continuations, timeout_s)

    def _score(self, prompt: str, continuations: Sequence[str], timeout_s: float | None) -> list[float]:
        deadline = Deadline(timeout_s)
        mode = self._resolve(deadline)
        if mode == "completions":
            return self._completions(prompt, continuations, deadline)
        if mode == "chat":
            return self._chat(prompt, continuations, deadline)
        raise LLMError(f"{self.params.base_url} gives no log-probabilities; only choice works")

    def choose(self, prompt: str, labels: Sequence[str], timeout_s: float | None = None) -> str:
        return _checked(self._choose, prompt, labels, timeout_s)

    def _choose(self, prompt: str, labels: Sequence[str], timeout_s: float | None) -> str:
        deadline = Deadline(timeout_s)
        if self._resolve(deadline) != "choice":
            return super().choose(prompt, labels, deadline.left())
        return self._choice(prompt, labels, deadline)

    def _completions(self, prompt: str, continuations: Sequence[str], deadline: Deadline) -> list[float]:
        texts = [prompt + c for c in continuations]
        body = {
            "model": self.params.model,
            "prompt": texts,
            "max_tokens": 1,  # some servers refuse 0; the generated token is left out below
            "echo": True,
            "logprobs": 1,
            "temperature": 0,
        }
        answer = self._post("/completions", body, deadline)
        choices = sorted(answer["choices"], key=lambda c: c.get("index", 0) if isinstance(c, dict) else 0)
        if len(choices) != len(texts):
            raise LLMError(f"asked to score {len(texts)} texts, got {len(choices)} answers")
        scores = []
        for text, choice in zip(texts, choices):
            lp = choice.get("logprobs") if isinstance(choice, dict) else None
            if not isinstance(lp, dict) or not lp.get("token_logprobs") or not lp.get("text_offset"):
                raise _Unsupported("the server does not echo log-probabilities")
            tokens, values, offsets = lp.get("tokens") or [], lp["token_logprobs"], lp["text_offset"]
            if not (len(tokens) == len(values) == len(offsets)):
                raise LLMError("the server's log-probabilities are malformed")
            total, counted = 0.0, 0
            for token, value, offset in zip(tokens, values, offsets):
                # Tokens reaching into the continuation count, generated ones do not.
                if offset >= len(text) or offset + len(token) <= len(prompt):
                    continue
                if value is None:
                    raise LLMError("the server left out a continuation token's log-probability")
                total += float(value)
                counted += 1
            if counted == 0:
                raise LLMError("no token of the continuation was scored")
            scores.append(total)
        return scores

    def _messages(self, prompt: str, labels: Sequence[str]) -> list[dict]:
        rule = "Answer with exactly one of these labels and nothing else: " + ", ".join(
            l.strip() for l in labels
        ) + "."
        return [{"role": "system", "content": rule}, {"role": "user", "content": prompt}]

    def _chat(self, prompt: str, continuations: Sequence[str], deadline: Deadline) -> list[float]:
        p = self.params
        labels = [c.strip() for c in continuations]
        body = {
            "model": p.model,
            "messages": self._messages(prompt, labels),
            "max_tokens": p.max_answer_tokens,
            "temperature": 0,
            "logprobs": True,
            "top_logprobs": p.top_logprobs,
        }
        answer = self._post("/chat/completions", body, deadline)
        choice = answer["choices"][0]
        content = (choice.get("logprobs") or {}).get("content") if isinstance(choice, dict) else None
        if not isinstance(content, list) or not content:
            raise _Unsupported("the server gives no chat log-probabilities")
        steps = []
        for item in content:
            if not isinstance(item, dict) or "token" not in item or "logprob" not in item:
                raise LLMError("the server's chat log-probabilities are malformed")
            alternatives = {str(a["token"]): float(a["logprob"]) for a in item.get("top_logprobs") or []
                            if isinstance(a, dict) and "token" in a and "logprob" in a}
            alternatives.setdefault(str(item["token"]), float(item["logprob"]))
            steps.append((str(item["token"]), float(item["logprob"]), alternatives))
        return [path_score(label, steps) for label in labels]

    def _choice(self, prompt: str, labels: Sequence[str], deadline: Deadline) -> str:
        p = self.params
        names = [l.strip() for l in labels]
        body: dict[str, Any] = {
            "model": p.model,
            "messages": self._messages(prompt, names),
            "max_tokens": p.max_answer_tokens,
            "temperature": 0,
        }
        if p.constrain == "json_schema":
            schema = {"type": "object", "properties": {"label": {"type": "string", "enum": names}},
                      "required": ["label"], "additionalProperties": False}
            body["response_format"] = {"type": "json_schema",
                                       "json_schema": {"name": "label", "schema": schema, "strict": True}}
        elif p.constrain == "guided_choice":
            body["guided_choice"] = names
        elif p.constrain == "grammar":
            body["grammar"] = "root ::= " + " | ".join(json.dumps(n) for n in names)
        else:
            body["stop"] = ["\n"]
        answer = self._post("/chat/completions", body, deadline)
        message = answer["choices"][0].get("message") if isinstance(answer["choices"][0], dict) else None
        text = message.get("content") if isinstance(message, dict) else None
        if not isinstance(text, str):
            raise LLMError("the server's answer has no message content")
        if p.constrain == "json_schema":
            try:
                text = json.loads(text)["label"]
            except (ValueError, KeyError, TypeError):
                raise LLMError(f"the answer {text[:80]!r} does not follow the JSON schema") from None
            if not isinstance(text, str):
                raise LLMError("the answer's label is not a string")
        chosen = match_label(text, names)
        return labels[names.index(chosen)]


def _checked(method, *args):
    """A malformed answer (wrong types or shapes anywhere in it) is an LLMError, never a crash."""
    try:
        return method(*args)
    except LLMError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError, IndexError, RecursionError) as exc:
        raise LLMError(f"the server's answer is malformed ({type(exc).__name__}: {exc})") from None


MAX_RESPONSE_BYTES = 8 << 20
"""Largest answer read from a server; a longer one is an error (a server flooding garbage)."""


class _TooLarge(Exception):
    pass


def _http_post(url: str, data: bytes, headers: dict, timeout_s: float) -> tuple[int, bytes]:
    """POST and read the whole answer within ``timeout_s`` in total: (status, body).

    A watchdog closes the socket at the deadline, so neither a server that never answers nor
    one that trickles its headers or body a byte at a time holds the caller past it (a per-read
    timeout alone would). Raises TimeoutError at the deadline."""
    parts = urllib.parse.urlsplit(url)
    cls = http.client.HTTPSConnection if parts.scheme == "https" else http.client.HTTPConnection
    conn = cls(parts.hostname, parts.port, timeout=timeout_s)
    end = time.monotonic() + timeout_s
    fired = threading.Event()

    def abort() -> None:
        fired.set()
        sock = conn.sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    timer = threading.Timer(timeout_s, abort)
    timer.daemon = True  # never keeps the process alive
    timer.start()
    try:
        target = parts.path + (f"?{parts.query}" if parts.query else "")
        conn.request("POST", target or "/", body=data, headers=headers)
        response = conn.getresponse()
        chunks, size = [], 0
        while True:
            if time.monotonic() >= end:
                raise TimeoutError("the answer took too long")
            chunk = response.read1(65536)
            if not chunk:
                break
            size += len(chunk)
            if size > MAX_RESPONSE_BYTES:
                raise _TooLarge(f"the answer is longer than {MAX_RESPONSE_BYTES} bytes")
            chunks.append(chunk)
        if fired.is_set():
            raise TimeoutError("the answer took too long")
        return response.status, b"".join(chunks)
    except (OSError, http.client.HTTPException, ValueError):
        if fired.is_set() or time.monotonic() >= end:
            raise TimeoutError("the answer took too long") from None
        raise
    finally:
        timer.cancel()
        conn.close()


def path_score(label: str, steps: Sequence[tuple[str, float, dict[str, float]]]) -> float:
    """log P(label) read off a generated answer.

    ``steps`` are the answer's tokens with their log-probabilities and listed alternatives. While
    the answer spells the label its tokens count; where it leaves the label, the best listed
    alternative that goes on spelling it counts and the rest of the label is taken as certain
    (so a label the model did not answer is never underrated), or, when none is listed, a value
    below every listed alternative.
    """
    total, done = 0.0, ""
    for token, logprob, alternatives in steps:
        rest = label[len(done):]
        if not rest:
            return total

        def fits(t: str) -> str | None:
            piece = t if done else t.lstrip()  # the answer may start with a space
            if piece and rest.startswith(piece):
                return piece
            if piece.startswith(rest) and not piece[len(rest):].strip(" .!\n"):
                return rest
            return None

        piece = fits(token)
        if piece is not None:
            total += logprob
            done += piece
            continue
        listed = [lp for t, lp in alternatives.items() if fits(t) is not None]
        return total + (max(listed) if listed else min(alternatives.values()) - 1.0)
    return total


@hookimpl
def register_llm_backends(register):
    register("openai_compatible", OpenAICompatibleBackend)
