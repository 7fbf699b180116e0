"""``chatmpc chat``: a person at the terminal talks to the running experiment.

The run goes on its own thread through the runtime's ``run_session``, held before each trial.
Between trials every line is interpreted at once and its reply printed before the next line is
read; an empty line runs the next trial. With ``live`` the trials run in real time and lines
typed during a trial are said at once (the update applies at the next control step), as a driver
reports an obstacle while the car approaches it. Output goes through one queue drained by the
terminal's thread, so the control loop never waits for the terminal.
"""

from __future__ import annotations

import queue
import sys
import threading
from pathlib import Path
from typing import Callable

QUIT = {"quit", "exit", "q", ":q"}
NO_USER = "user={type: scripted}"
"""The override that makes the person the only user: a scripted user who says nothing."""
REPLY_WAIT_S = 120.0


def terminal_chat(exp, out: Path, *, live: bool = False, echo: Callable[[str], None] = print,
                  stdin=None) -> dict | None:
    from chatmpc_core.runtime.lines import trial_line
    from chatmpc_core.runtime.control import RunControl, RunListener
    from chatmpc_core.runtime.session import run_session

    stdin = stdin or sys.stdin
    inbox: queue.Queue = queue.Queue()

    class Terminal(RunListener):
        def on_trial_start(self, trial, theta, x0):
            inbox.put(("trial_start", trial))

        def on_interpretation(self, trial, step, result):
            inbox.put(("reply", result))

        def on_trial_end(self, stats):
            inbox.put(("trial_end", stats))

        def on_run_end(self, summary):
            inbox.put(("run_end", summary))

    control = RunControl(hold_between_trials=True)
    result: dict = {}

    def run():
        try:
            result["summary"] = run_session(exp, out, control=control, listener=Terminal(), figures=True)
        except BaseException as exc:  # re-raised on the terminal's thread
            result["error"] = exc
        finally:
            inbox.put(("done", None))

    def read():
        for line in iter(stdin.readline, ""):
            inbox.put(("line", line.strip()))
        inbox.put(("line", None))

    names = ", ".join(f"θ_{k} = {v:g}" for k, v in exp.interpreter.theta.items())
    echo(f"{exp.config.name}: {names}. Say what you would like it to do differently; record: {out}")
    runner = threading.Thread(target=run, name="chatmpc-chat-run", daemon=True)
    runner.start()
    threading.Thread(target=read, name="chatmpc-chat-read", daemon=True).start()

    trial, between, deferred, waiting_reply = 1, True, [], 0
    mode = "type while it runs; replies print as they come" if live else "Enter runs it"
    echo(f"\nBefore trial {trial}: tell the controller what you want ({mode}; 'undo', 'reset'; 'quit' stops).")
    try:
        while True:
            try:
                kind, data = _next(inbox, deferred, between and not waiting_reply,
                                   REPLY_WAIT_S if waiting_reply else None)
            except queue.Empty:  # a reply that never came: go on reading
                waiting_reply = 0
                continue
            if kind == "line":
                line = data
                if not between and not live:
                    deferred.append(line)  # said at the next pause between trials
                elif (line is None or line.lower() in QUIT) and waiting_reply:
                    deferred.append(line)  # typed or piped ahead of its replies: stop once they are in
                elif line is None or line.lower() in QUIT:
                    control.stop()
                    deferred.clear()
                elif line:
                    echo(f"> {line}")
                    control.say(line, source="console")
                    waiting_reply += 1
                else:
                    between = False
                    control.start()
            elif kind == "reply":
                waiting_reply = max(0, waiting_reply - 1)
                row = data.as_dict()
                echo(f"  {row['reply']}")
                if row.get("question") and row["question"] != row["reply"]:
                    echo(f"  ? {row['question']}")
                if row.get("question") and row.get("options"):
                    echo("    answer: " + " / ".join(str(o.get("label")) for o in row["options"]))
            elif kind == "trial_start":
                between = False
            elif kind == "trial_end":
                echo(trial_line(data if isinstance(data, dict) else data.as_dict()))
                trial = int((data if isinstance(data, dict) else data.as_dict())["index"]) + 1
                between = True
                echo(f"\nBefore trial {trial}: tell the controller what you want ({mode}; 'quit' stops).")
            elif kind == "done":
                break
    except KeyboardInterrupt:
        control.stop()
        runner.join()
        raise
    runner.join()
    if "error" in result:
        raise result["error"]
    echo(f"record: {out}")
    return result.get("summary")


def _next(inbox: queue.Queue, deferred: list, take_deferred: bool, timeout: float | None):
    if take_deferred and deferred:
        return "line", deferred.pop(0)
    return inbox.get(timeout=timeout)
