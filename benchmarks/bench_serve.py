"""The live console under load: does the control loop keep its pace while pages watch it?

    python benchmarks/bench_serve.py                     # driving case 1: MPPI at Δt = 0.04 s, sbert_knn
    python benchmarks/bench_serve.py --steps 200 --prompts 12 --json out.json

One served session (``chatmpc serve``'s own code, on a free loopback port) runs trial 1 in real
time. Measured in the same run:

* the actual step interval (wall time between consecutive control steps, taken in the listener
  on the control thread): p50/p99 first with 0 clients connected (the reference), then with 3
  WebSocket clients; aim: p99 within 10 % of Δt with 3 clients;
* the state stream rate each client receives (state messages with a new frame per second);
  aim ≥ 20 Hz;
* prompt → reply shown: from a client sending a prompt to that client receiving the reply entry
  in the chat stream, p50/p95; aim ≤ 150 ms p95 with sbert_knn.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import socket  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from tempfile import TemporaryDirectory  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "driving_case1.yaml"
PROMPTS = ["obstacle on the right front!", "there is something on the left front", "obstacle in front!",
           "undo", "watch out, obstacle ahead on the right"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


class Watcher:
    """A WebSocket client on its own thread: counts state frames, times its prompts' replies."""

    def __init__(self, url: str) -> None:
        from websockets.sync.client import connect

        self.ws = connect(url, max_size=None)
        self.ws.recv(timeout=30)  # hello
        self.frames: list[float] = []
        self.sent: dict[str, float] = {}
        self.latency_ms: list[float] = []
        self.interpret_ms: list[float] = []
        self.errors: list[str] = []
        self._stop = False
        self._lock = threading.Lock()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        while not self._stop:
            try:
                msg = json.loads(self.ws.recv(timeout=0.5))
            except TimeoutError:
                continue
            except Exception:
                return
            now = time.perf_counter()
            if msg["type"] == "state" and msg.get("frame"):
                self.frames.append(now)
            elif msg["type"] == "chat" and msg["entry"].get("role") == "reply":
                with self._lock:
                    sent = self.sent.pop(msg["entry"]["prompt"], None)
                if sent is not None:
                    self.latency_ms.append((now - sent) * 1e3)
                    self.interpret_ms.append(float(msg["entry"].get("latency_ms") or 0.0))
            elif msg["type"] == "error":
                self.errors.append(msg["message"])

    def prompt(self, text: str) -> None:
        with self._lock:
            self.sent[text] = time.perf_counter()
        self.ws.send(json.dumps({"type": "prompt", "text": text}))

    def rate_hz(self, since: float, until: float) -> float:
        n = sum(since <= t <= until for t in self.frames)
        return n / (until - since)

    def close(self) -> None:
        self._stop = True
        self.thread.join(2)
        self.ws.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=CONFIG)
    ap.add_argument("--steps", type=int, default=240, help="Steps measured with and without clients, each.")
    ap.add_argument("--clients", type=int, default=3)
    ap.add_argument("--prompts", type=int, default=12, help="Prompts timed (one every 0.5 s).")
    ap.add_argument("--rounds", type=int, default=3, help="Alternating idle/watched chunks.")
    ap.add_argument("--json", type=Path, help="Also write the results here.")
    args = ap.parse_args()

    from chatmpc_core import serve
    from chatmpc_core.serve.hub import Hub

    stamps: list[float] = []
    trials: list[int] = []

    class TimedHub(Hub):
        def on_step(self, frame):
            stamps.append(time.perf_counter())
            trials.append(frame.trial)
            super().on_step(frame)

    def intervals(a: int, b: int) -> list[float]:
        """Step intervals (ms) between stamps a..b, within a trial (trial boundaries left out)."""
        return [(stamps[i + 1] - stamps[i]) * 1e3 for i in range(a, b - 1) if trials[i + 1] == trials[i]]


    with TemporaryDirectory() as tmp:
        t_load = time.perf_counter()
        served = serve.build(args.config, port=free_port(), out=Path(tmp) / "rec",
                             overrides=[f"runtime.max_steps={6 * args.steps + 400}"],
                             prompt_limit=1000, prompt_window_s=1.0)
        # Swap the hub's step callback for the timed one (same object, same state).
        served.manager.hub.__class__ = TimedHub
        served.thread = threading.Thread(target=served.server.run, daemon=True)
        served.thread.start()
        while not served.server.started:
            time.sleep(0.02)
        load_s = time.perf_counter() - t_load
        dt = served.manager.hub.scene["dt"]
        url = served.url.split("?")[0].replace("http://", "ws://") + "ws"
        try:
            served.manager.control.hold_between_trials = False  # trials follow one another
            served.manager.control.start()
            while len(stamps) < 20:  # warm up: the first steps compile and fill caches
                time.sleep(0.05)
            # Alternate idle and watched chunks so that a drifting machine load hits both alike.
            chunk = max(10, args.steps // args.rounds)
            idle, loaded, rates, latency, interpret, errors = [], [], [], [], [], []
            sent = 0
            per_round = -(-args.prompts // args.rounds)
            for _ in range(args.rounds):
                k0 = len(stamps)
                while len(stamps) < k0 + chunk + 1:
                    time.sleep(0.02)
                idle += intervals(k0, k0 + chunk + 1)
                watchers = [Watcher(url) for _ in range(args.clients)]
                k1, t1 = len(stamps), time.perf_counter()
                said = 0
                while len(stamps) < k1 + chunk + 1 or said < per_round:
                    if said < per_round and sent < args.prompts:
                        text = PROMPTS[sent % len(PROMPTS)]
                        watchers[sent % len(watchers)].prompt(text if text == "undo" else f"{text} ({sent})")
                        sent += 1
                    said += 1
                    time.sleep(0.5)
                t2 = time.perf_counter()
                loaded += intervals(k1, k1 + chunk + 1)
                time.sleep(1.0)  # the last replies
                rates += [w.rate_hz(t1 + 0.3, t2) for w in watchers]
                latency += [x for w in watchers for x in w.latency_ms]
                interpret += [x for w in watchers for x in w.interpret_ms]
                errors += [e for w in watchers for e in w.errors]
                for w in watchers:
                    w.close()
        finally:
            served.stop()
    res = {
        "config": str(args.config.relative_to(ROOT) if args.config.is_relative_to(ROOT) else args.config),
        "dt_ms": dt * 1e3,
        "load_s": round(load_s, 2),
        "steps_per_phase": args.steps,
        "rounds": args.rounds,
        "interval_ms_0_clients": {"n": len(idle), "p50": pct(idle, 50), "p99": pct(idle, 99), "max": float(max(idle))},
        f"interval_ms_{args.clients}_clients": {"n": len(loaded), "p50": pct(loaded, 50), "p99": pct(loaded, 99), "max": float(max(loaded))},
        "p99_over_dt_with_clients": pct(loaded, 99) / (dt * 1e3),
        "p99_ratio_clients_vs_none": pct(loaded, 99) / pct(idle, 99),
        "state_rate_hz_per_client": [round(r, 1) for r in rates],
        "prompt_to_reply_ms": {"n": len(latency), "p50": pct(latency, 50), "p95": pct(latency, 95)},
        "interpreter_ms": {"p50": pct(interpret, 50), "p95": pct(interpret, 95)},
        "errors": errors,
        "load_average": os.getloadavg(),
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count()},
    }
    print(json.dumps(res, indent=2))
    print(f"\nstep interval (Δt = {dt * 1e3:.0f} ms): 0 clients p50 {res['interval_ms_0_clients']['p50']:.1f} / "
          f"p99 {res['interval_ms_0_clients']['p99']:.1f} ms; {args.clients} clients p50 {pct(loaded, 50):.1f} / "
          f"p99 {pct(loaded, 99):.1f} ms ({res['p99_over_dt_with_clients']:.2f} Δt)")
    print(f"state stream: {', '.join(f'{r:.1f}' for r in rates)} Hz per client")
    print(f"prompt → reply shown: p50 {res['prompt_to_reply_ms']['p50']:.0f} ms, p95 {res['prompt_to_reply_ms']['p95']:.0f} ms "
          f"({len(latency)} prompts; of which the interpreter itself p50 {pct(interpret, 50):.0f} ms)")
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
