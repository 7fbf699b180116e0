"""The terminal chat: replies at once, typing during a real-time trial, unwrapped lines in pipes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"


def test_a_line_typed_during_a_live_trial_applies_in_that_trial(tmp_path):
    out = tmp_path / "live"
    proc = subprocess.Popen(
        [sys.executable, "-m", "chatmpc_core.cli.app", "chat", str(CONFIGS / "navigation_env_a_regex.yaml"),
         "--live", "--out", str(out), "--set", "output.figures=false", "--set", "runtime.max_steps=60"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )
    try:
        assert "Before trial 1" in _read_until(proc, "Before trial 1")
        proc.stdin.write("\n")
        proc.stdin.flush()
        time.sleep(1.0)  # trial 1 runs in real time (Δt = 0.2 s)
        proc.stdin.write("Separate from the vase.\n")
        proc.stdin.flush()
        said = _read_until(proc, "θ_vase 0.40 → 0.20")
        assert "> Separate from the vase." in said
        proc.stdin.close()  # end of input: stop, completing the record
        assert proc.wait(timeout=60) == 0, proc.stderr.read()
    finally:
        proc.kill()
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    during = [e for e in events if e.get("event", e.get("kind")) == "interpretation" and e.get("step") is not None]
    assert during and during[0]["trial"] == 1 and during[0]["theta_after"]["vase"] == 0.2


def _read_until(proc, text, timeout=120.0):
    seen = ""
    deadline = time.monotonic() + timeout
    while text not in seen:
        line = proc.stdout.readline()
        if not line or time.monotonic() > deadline:
            raise AssertionError(f"{text!r} not printed; got {seen!r}; stderr {proc.stderr.read()!r}")
        seen += line
    return seen


def test_trial_lines_are_not_wrapped_when_output_is_not_a_terminal(chatmpc, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    result = subprocess.run(
        [sys.executable, "-m", "chatmpc_core.cli.app", "run", str(CONFIGS / "navigation_env_a_regex.yaml"),
         "--out", str(tmp_path / "r"), "--set", "runtime.trials=1", "--set", "output.figures=false",
         "--set", "user.prompts=[]"],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=300,
    )
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("trial 1:")]
    assert len(lines) == 1 and len(lines[0]) > 80 and lines[0].endswith("ms median"), result.stderr
