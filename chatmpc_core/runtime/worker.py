"""The interpreter's worker thread: prompts go in through a queue, interpretations come out; the
control loop never waits for it, and a stuck or failing extractor is recorded, not raised."""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from typing import Any, Callable



# --- the interpreter's thread ----------------------------------------------------------------


@dataclass(frozen=True)
class WorkerFault:
    """What the worker hands back for a prompt whose interpretation raised."""

    prompt: str
    error: str


class InterpreterWorker:
    """Interprets prompts one at a time, in order, on a daemon thread.

    Whatever ``interpret`` raises, the thread goes on: that prompt's result is a
    :class:`WorkerFault` and the next prompt is served."""

    def __init__(self, interpret: Callable[[str], Any]) -> None:
        self._interpret = interpret
        self._inbox: queue.Queue = queue.Queue()
        self._done: dict[int, Any] = {}
        self._order: list[int] = []
        self._lock = threading.Condition()
        self._next = 0
        self._thread = threading.Thread(target=self._serve, name="chatmpc-interpreter", daemon=True)
        self._thread.start()

    def submit(self, prompt: str) -> int:
        with self._lock:
            ticket = self._next
            self._next += 1
            self._order.append(ticket)
        self._inbox.put((ticket, prompt))
        return ticket

    def _serve(self) -> None:
        while True:
            item = self._inbox.get()
            if item is None:
                return
            ticket, prompt = item
            try:
                result = self._interpret(prompt)
            except BaseException as exc:  # noqa: BLE001 - the worker must outlive any component
                result = WorkerFault(prompt, f"{type(exc).__name__}: {exc}")
            with self._lock:
                self._done[ticket] = result
                self._lock.notify_all()

    def take_ready(self) -> list:
        """Finished interpretations in submission order, without waiting."""
        with self._lock:
            return self._pop_ready()

    def take(self, tickets: list[int]) -> list:
        """Wait for ``tickets`` (and everything before them), then return what is finished."""
        with self._lock:
            if tickets:
                last = max(tickets)
                self._lock.wait_for(
                    lambda: all(t in self._done for t in self._order if t <= last)
                    or not self._thread.is_alive()
                )
            return self._pop_ready()

    def _pop_ready(self) -> list:
        out = []
        while self._order and self._order[0] in self._done:
            out.append(self._done.pop(self._order.pop(0)))
        return out

    def close(self) -> None:
        self._inbox.put(None)
        self._thread.join(timeout=5)
