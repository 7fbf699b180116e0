"""Console user: a person at the terminal, speaking between trials (and, if asked, during them)."""

from __future__ import annotations

import queue
import sys
import threading

from pydantic import Field

from chatmpc_core import Observation, Params, User, hookimpl

QUIT = {"quit", "exit", "q", ":q"}


class ConsoleParams(Params):
    during_trials: bool = Field(
        False,
        description="Also read lines typed while a trial runs (use with runtime.realtime: true).",
    )


class ConsoleUser(User):
    Params = ConsoleParams

    def __init__(self, params: ConsoleParams, context, stdin=None, stdout=None) -> None:
        super().__init__(params, context)
        self.stdin = stdin or sys.stdin
        self.stdout = stdout or sys.stdout
        self._quit = False
        self._lines: queue.Queue[str] = queue.Queue()
        self._reader: threading.Thread | None = None

    def _say(self, text: str) -> None:
        print(text, file=self.stdout, flush=True)

    def _readline(self) -> str | None:
        line = self.stdin.readline()
        return None if line == "" else line.strip()

    def before_trial(self, trial: int) -> list[str]:
        if self._quit:
            return []
        self._say(f"\nBefore trial {trial}: tell the controller what you want "
                  "(Enter runs the trial; 'undo', 'reset'; 'quit' stops).")
        prompts = []
        while True:
            print("> ", end="", file=self.stdout, flush=True)
            line = self._readline()
            if line is None or line.lower() in QUIT:
                self._quit = True
                break
            if not line:
                break
            prompts.append(line)
        return prompts

    def observe(self, obs: Observation) -> list[str]:
        if not self.params.during_trials:
            return []
        if self._reader is None:
            self._reader = threading.Thread(target=self._read_forever, daemon=True)
            self._reader.start()
        out = []
        while True:
            try:
                out.append(self._lines.get_nowait())
            except queue.Empty:
                return out

    def _read_forever(self) -> None:
        while (line := self._readline()) is not None:
            if line:
                self._lines.put(line)

    def wants_more(self, trial: int) -> bool:
        return not self._quit

    def tell(self, reply: str) -> None:
        self._say(reply)


@hookimpl
def register_users(register):
    register("console", ConsoleUser)
