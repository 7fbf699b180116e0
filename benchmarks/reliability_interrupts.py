"""Reliability, part ``interrupts``: ``chatmpc run`` and ``chatmpc sweep`` sent signals at random
moments; records stay readable, sweeps resume without losing or doubling a row."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from reliability_common import CONFIGS, _no_constant


# --- interrupts ----------------------------------------------------------------------------------------

SIGNALS = ("SIGKILL", "SIGINT", "SIGTERM")


def _chatmpc() -> list[str]:
    return [sys.executable, "-m", "chatmpc_core.cli.app"]


def _children(pid: int) -> set[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _run_record_ok(out: Path, sig: str, code: int, figures: bool) -> str:
    """A killed run's record: every event line parses but perhaps a cut last one; summary.json
    strict JSON where it exists (always after SIGINT/SIGTERM); complete only with its figures."""
    if not out.exists():
        return ""  # stopped while starting: nothing written, nothing to read
    if sig != "SIGKILL" and code not in (0, 130) and not _complete(out):
        return f"exit {code} after {sig}"  # (after a complete record, the default handler may end it)
    events = out / "events.jsonl"
    if events.exists():
        lines = events.read_text(errors="replace").split("\n")
        if lines and lines[-1] == "":
            lines.pop()
        for i, line in enumerate(lines[:-1] if sig == "SIGKILL" else lines):
            try:
                json.loads(line, parse_constant=_no_constant)
            except ValueError as exc:
                return f"events.jsonl line {i + 1}: {exc}"
    summary_path = out / "summary.json"
    if not summary_path.exists():
        return "" if sig == "SIGKILL" else "no summary.json"
    try:
        summary = json.loads(summary_path.read_text(), parse_constant=_no_constant)
    except ValueError as exc:
        return f"summary.json: {exc}"
    if summary.get("complete") and figures and not list((out / "figures").glob("*.png")):
        return "complete: true without figures"
    if sig != "SIGKILL" and code == 130 and summary.get("complete"):
        return "complete: true after an interruption"
    return ""


def _complete(out: Path) -> bool:
    try:
        return bool(json.loads((out / "summary.json").read_text()).get("complete"))
    except (OSError, ValueError):
        return False


def interrupted_runs(n: int = 21, seed: int = 0, timeout_s: float = 60.0) -> dict:
    """``n`` ``chatmpc run`` subprocesses, each sent SIGKILL, SIGINT or SIGTERM (in turn) at a
    seeded random moment (start-up, trials, figures); the record must be readable."""
    rng = random.Random(seed)
    out = {"cases": 0, "clean": 0, "by_signal": {s: 0 for s in SIGNALS}, "finished_first": 0, "before_record": 0,
           "unclean": []}
    workdir = Path(tempfile.mkdtemp(prefix="chatmpc-interrupts-"))
    def args(folder: Path, figures: bool) -> list[str]:
        return [*_chatmpc(), "run", str(CONFIGS / "navigation_env_a_regex.yaml"), "--out", str(folder), "-q",
                "--set", "runtime.max_steps=100", "--set", f"output.figures={str(figures).lower()}"]

    try:
        t0 = time.perf_counter()  # an uninterrupted run (with figures) sets the range of moments
        subprocess.run(args(workdir / "whole", True), cwd=workdir, capture_output=True, timeout=timeout_s * 3)
        whole = time.perf_counter() - t0
        out["whole_run_s"] = round(whole, 2)
        for i in range(n):
            sig = SIGNALS[i % len(SIGNALS)]
            figures = i % 2 == 0
            folder = workdir / f"run{i}"
            proc = subprocess.Popen(args(folder, figures), cwd=workdir, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            moment = rng.uniform(0.1, whole)
            time.sleep(moment)
            finished = proc.poll() is not None
            if not finished:
                proc.send_signal(getattr(signal, sig))
            try:
                _, err = proc.communicate(timeout=timeout_s)
                problem = _run_record_ok(folder, "none" if finished else sig, proc.returncode, figures)
                out["before_record"] += not folder.exists()
                if b"Traceback" in err and folder.exists():
                    problem = problem or "traceback: " + err.decode(errors="replace")[-200:]
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
                problem = f"hang: no exit {timeout_s:g} s after {sig}"
            out["cases"] += 1
            out["finished_first"] += finished
            out["by_signal"][sig] += not problem
            out["clean"] += not problem
            if problem:
                out["unclean"].append({"case": i, "signal": sig, "problem": problem, "moment_s": round(moment, 2),
                                       "stderr": err.decode(errors="replace")[-400:] if err else ""})
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return out


SWEEP = """name: reliability
seed: 7
parameters: [vase, toy]
user: {type: tolerance, templates: chatmpc:users/navigation_templates.yaml}
theta0: {uniform: [-5, 5]}
theta_star: {uniform: [-5, 5]}
epsilon: {loguniform: [0.01, 0.5]}
eta0: {loguniform: [0.1, 5]}
gamma: {uniform: [0.1, 0.9]}
max_rounds: 400
draws: DRAWS
blocks:
  - name: tolerance
    grid:
      user.choose: [all, first, random, cycle]
      updater.flip_rule: [last_nonzero, previous]
  - name: oracle
    user: {type: gradient_oracle, p_missing: 0.1}
    max_rounds: 120
"""


def interrupted_sweep(kills: int = 4, draws: int = 300, seed: int = 0, timeout_s: float = 120.0) -> dict:
    """``chatmpc sweep --workers 2`` (the slow per-run engine) killed ``kills`` times at seeded
    random moments (SIGKILL, SIGINT, SIGTERM in turn) and resumed each time, then run to the end.
    Clean: every worker gone within 10 s of each kill, and the final rows equal those of an
    uninterrupted run (the fast engine, in-process), no key twice, none missing."""
    from chatmpc_core.sweep import read_results, run_sweep

    rng = random.Random(seed)
    out = {"cases": 0, "clean": 0, "kills": 0, "orphans": 0, "rows": 0, "unclean": []}
    workdir = Path(tempfile.mkdtemp(prefix="chatmpc-sweep-"))
    try:
        fast = workdir / "fast.yaml"
        fast.write_text(SWEEP.replace("DRAWS", str(draws)))
        slow = workdir / "slow.yaml"
        slow.write_text(SWEEP.replace("DRAWS", str(draws)) + "engine: plugins\n")
        run_sweep(fast, workdir / "reference", plots=False)
        reference = read_results(workdir / "reference" / "results.jsonl")
        folder = workdir / "out"
        args = [*_chatmpc(), "sweep", str(slow), "--out", str(folder), "--workers", "2", "-q"]
        for k in range(kills + 1):
            proc = subprocess.Popen(args, cwd=workdir, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            if k == kills:  # the last one runs to the end
                try:
                    _, err = proc.communicate(timeout=timeout_s * 3)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.communicate()
                    out["unclean"].append({"case": "final run", "problem": "hang"})
                    break
                rows = read_results(folder / "results.jsonl")
                keys = [json.loads(l)["key"] for l in (folder / "results.jsonl").read_text().splitlines() if l.strip()]
                problem = ""
                if proc.returncode != 0:
                    problem = f"exit {proc.returncode}: {err.decode(errors='replace')[-200:]}"
                elif len(keys) != len(set(keys)):
                    problem = f"{len(keys) - len(set(keys))} duplicate rows"
                elif set(rows) != set(reference):
                    problem = f"{len(set(reference) - set(rows))} rows lost, {len(set(rows) - set(reference))} extra"
                elif rows != reference:
                    problem = "rows differ from the uninterrupted run's"
                out["rows"] = len(keys)
                out["cases"] += 1
                out["clean"] += not problem
                if problem:
                    out["unclean"].append({"case": "resumed sweep vs reference", "problem": problem})
                break
            sig = SIGNALS[k % len(SIGNALS)]
            results = folder / "results.jsonl"
            before = results.stat().st_size if results.exists() else 0
            deadline = time.time() + timeout_s
            while time.time() < deadline and proc.poll() is None and (
                    not results.exists() or results.stat().st_size <= before):
                time.sleep(0.05)  # workers have started and written a row of this round
            time.sleep(rng.uniform(0.0, 0.6))
            workers = _children(proc.pid)
            finished = proc.poll() is not None
            if not finished:
                proc.send_signal(getattr(signal, sig))
            try:
                proc.communicate(timeout=30)
                problem = ""
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                problem = f"hang after {sig}"
            deadline = time.time() + 10
            while time.time() < deadline and any(_alive(p) for p in workers):
                time.sleep(0.1)
            left = [p for p in workers if _alive(p)]
            for p in left:
                os.kill(p, signal.SIGKILL)
            if left:
                problem = problem or f"{len(left)} worker(s) alive 10 s after {sig}"
            out["orphans"] += len(left)
            out["kills"] += not finished
            out["cases"] += 1
            out["clean"] += not problem
            if problem:
                out["unclean"].append({"case": f"kill {k + 1} ({sig})", "problem": problem})
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return out
