"""The live state between the control thread and the page's clients.

The control thread calls the listener's callbacks; each does a few appends under a lock and
returns, so the loop never waits for the network. A broadcaster task on the server's event loop
reads the latest state ~25 times a second and sends one ``state`` message to every client, plus
the chat, trial and run messages queued since the last tick. A client that falls behind is
dropped (its page reconnects and catches up from ``hello``).
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import math
import threading
import time
from typing import Any

from chatmpc_core.runtime.control import RunListener

CHAT_LIMIT = 500
TRAIL_LIMIT = 5000


def jsonable(value: Any) -> Any:
    """Plain JSON values from numpy arrays, dataclasses and tuples; NaN and ±inf → None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if hasattr(value, "tolist"):
        return jsonable(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set)):
        return [jsonable(v) for v in value]
    if hasattr(value, "as_dict"):
        return jsonable(value.as_dict())
    return value


class Hub(RunListener):
    """A bounded latest-state buffer fed by the runner, read by the broadcaster."""

    frames_hz = 5.0
    """The simulator's frames (a plant that renders) a few times a second: the latest is kept,
    encoded off the control thread and sent as an ``image`` message."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.generation = 0
        self.scene: dict = {}
        self.chat: collections.deque = collections.deque(maxlen=CHAT_LIMIT)
        self.theta_history: list[dict] = []
        self.targets: dict = {}
        """The standing requests now, by parameter (shown beside θ)."""
        self.trials: list[dict] = []
        self.trails: list[dict] = []
        self.outbox: collections.deque = collections.deque(maxlen=1000)
        self.frame = None
        self.frame_seq = 0
        self.image = None
        self.image_seq = 0
        self.run_state = "loading"
        self.record_dir = ""
        self._ids = 0
        self._interval_ema = None
        self._solve_ema = None
        self._examples: list[str] = []
        self.wake = lambda: None
        """Set by the server: a thread-safe nudge so that chat replies go out at once."""

    # --- a new session --------------------------------------------------------------------

    def reset(self, scene: dict, record_dir: str, theta: dict, examples: list[str]) -> None:
        with self._lock:
            self.generation += 1
            self.scene = scene
            self.record_dir = record_dir
            self.chat.clear()
            self.trials = []
            self.trails = []
            self.theta_history = [{"theta": dict(theta), "prompt": None, "trial": None}]
            self.targets = {}
            self.outbox.clear()
            self.outbox.append({"type": "reload"})
            self.frame = None
            self.frame_seq += 1
            self.image = None
            self.image_seq += 1
            self.run_state = "waiting"
            self._interval_ema = self._solve_ema = None
            self._examples = list(examples)

    def set_state(self, state: str, **data) -> None:
        with self._lock:
            self.run_state = state
            self.outbox.append({"type": "run_state", "state": state, **jsonable(data)})

    def notice(self, text: str) -> None:
        with self._lock:
            self.outbox.append({"type": "notice", "text": text})

    def add_chat(self, entry: dict) -> dict:
        with self._lock:
            entry = self._chat(entry)
        self._nudge()
        return entry

    def _chat(self, entry: dict) -> dict:
        self._ids += 1
        entry = {"id": self._ids, "at": time.time(), **entry}
        self.chat.append(entry)
        self.outbox.append({"type": "chat", "entry": entry})
        return entry

    # --- the runner's callbacks (control thread: cheap, never blocking) ---------------------

    def on_trial_start(self, trial, theta, x0) -> None:
        with self._lock:
            self.trails.append({"trial": int(trial), "points": []})
            del self.trails[:-50]
            self.outbox.append({"type": "trial_start", "trial": int(trial), "theta": jsonable(theta)})
            self.run_state = "running"
            self._interval_ema = None  # the step rate is this trial's

    def on_step(self, frame) -> None:
        pos = frame.position
        with self._lock:
            self.frame = frame
            self.frame_seq += 1
            if self.trails:
                pts = self.trails[-1]["points"]
                if len(pts) < TRAIL_LIMIT:
                    pts.append((float(pos[0]), float(pos[1])))
            interval = getattr(frame, "interval_ms", None)
            if interval is not None and interval > 0:
                e = self._interval_ema
                self._interval_ema = interval if e is None else 0.9 * e + 0.1 * interval
            solve = getattr(frame, "solve_time_ms", None)
            if solve is not None:
                e = self._solve_ema
                self._solve_ema = solve if e is None else 0.9 * e + 0.1 * solve

    def on_image(self, trial, step, image) -> None:
        with self._lock:
            self.image = (int(trial), int(step), image)
            self.image_seq += 1

    def image_due(self, cursor: dict) -> bool:
        """Whether a frame has come since ``cursor`` last sent one (read on the event loop)."""
        return self.image is not None and cursor.get("image_seq") != self.image_seq

    def image_message(self, cursor: dict | None = None) -> dict | None:
        """The latest frame as an ``image`` message (encoding it: call off the event loop)."""
        from chatmpc_core.serve.images import data_url

        with self._lock:
            image, seq = self.image, self.image_seq
        if cursor is not None:
            cursor["image_seq"] = seq
        if image is None:
            return None
        trial, step, pixels = image
        return {"type": "image", "trial": trial, "step": step, "src": data_url(pixels),
                "width": int(pixels.shape[1]), "height": int(pixels.shape[0])}

    def on_interpretation(self, trial, step, result) -> None:
        data = result.as_dict() if hasattr(result, "as_dict") else dict(result)
        entry = {"role": "reply", "trial": trial, "step": step, **jsonable(data)}
        if not data.get("understood") and not data.get("command") and not data.get("question"):
            entry["examples"] = self._examples[:3]
        with self._lock:
            self._chat(entry)
            if data.get("theta_after") != data.get("theta_before"):
                self.theta_history.append(
                    {"theta": jsonable(data.get("theta_after")), "prompt": data.get("prompt"), "trial": trial}
                )
                self.outbox.append({"type": "theta", "history": list(self.theta_history)})
            if "targets" in data and jsonable(data["targets"]) != self.targets:
                self.targets = jsonable(data["targets"]) or {}
                self.outbox.append({"type": "targets", "targets": dict(self.targets)})
        self._nudge()

    def _nudge(self) -> None:
        try:
            self.wake()
        except RuntimeError:  # the server's loop has closed: nothing to nudge
            pass

    def on_trial_end(self, stats) -> None:
        stats = jsonable(stats)
        with self._lock:
            self.trials.append(stats)
            self.outbox.append({"type": "trial_end", "stats": stats})
            self.run_state = "between"

    def on_run_end(self, summary) -> None:
        with self._lock:
            self.run_state = "finished"
            self.outbox.append({"type": "run_state", "state": "finished", "record": self.record_dir})

    def on_event(self, kind, data) -> None:
        if kind in ("trial_start", "trial_end", "interpretation", "step"):
            return
        with self._lock:
            self.outbox.append({"type": "event", "kind": str(kind), "data": jsonable(data)})

    # --- the broadcaster's side (event loop thread) -----------------------------------------

    def hello(self, status: dict, configs: list[dict], current: str) -> dict:
        """Everything a (re)connecting client needs to draw the page as the others see it."""
        with self._lock:
            return {
                "type": "hello",
                "generation": self.generation,
                "scene": self.scene,
                "record": self.record_dir,
                "state": self.run_state,
                "status": status,
                "chat": list(self.chat),
                "theta_history": list(self.theta_history),
                "targets": dict(self.targets),
                "trials": list(self.trials),
                "trails": [{"trial": t["trial"], "points": list(t["points"])} for t in self.trails],
                "frame": self._frame_dict(),
                "image": self.image is not None,
                "configs": configs,
                "config": current,
                "rates": self._rates(),
            }

    def _rates(self) -> dict:
        i = self._interval_ema
        return {
            "step_interval_ms": i,
            "step_rate_hz": (1000.0 / i) if i else None,
            "solve_time_ms": self._solve_ema,
        }

    def _frame_dict(self):
        return jsonable(self.frame) if self.frame is not None else None

    def tick(self, cursor: dict, status: dict) -> list[dict]:
        """Messages since the last tick: queued events, then one state message if anything moved.
        ``cursor`` remembers (per broadcaster) what was sent."""
        with self._lock:
            out = list(self.outbox)
            self.outbox.clear()
            if cursor.get("generation") != self.generation:
                cursor.clear()
                cursor["generation"] = self.generation
            moved = cursor.get("frame_seq") != self.frame_seq
            cursor["frame_seq"] = self.frame_seq
            trail = None
            if self.trails:
                t = self.trails[-1]
                start = cursor.get("trail_len", 0) if cursor.get("trail") == t["trial"] else 0
                trail = {"trial": t["trial"], "from": start, "points": t["points"][start:]}
                cursor["trail"], cursor["trail_len"] = t["trial"], len(t["points"])
            frame = self._frame_dict() if moved else None
            rates = self._rates()
            state = self.run_state
        if moved or cursor.get("status") != status:
            cursor["status"] = status
            out.append({"type": "state", "frame": frame, "trail": trail, "status": status,
                        "rates": rates, "state": state})
        return out


class Client:
    """One connected page: a bounded queue drained by its own sender task."""

    def __init__(self, websocket, limit: int = 64) -> None:
        self.ws = websocket
        self.queue: asyncio.Queue = asyncio.Queue(maxsize=limit)
        self.lagging = False
        self.prompt_times: collections.deque = collections.deque()

    def push(self, message: str) -> None:
        try:
            self.queue.put_nowait(message)
        except asyncio.QueueFull:
            self.lagging = True
