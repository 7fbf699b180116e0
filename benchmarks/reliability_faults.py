"""Reliability, part ``faults``: faults injected in real runs (controllers, solver, extractors,
LLM servers); each run must end with a complete record and an event for the fault."""

from __future__ import annotations

import json
import random
import re
import shutil
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from reliability_common import CONFIGS, Hang, _no_constant, time_limit
from reliability_llm import LLM_BEHAVIOURS, broken_server


# --- injected faults in real runs -------------------------------------------------------------------------

FAULT_RUN = ["runtime.trials=2", "runtime.max_steps=25", "output.figures=false",
             "user.prompts=[{trial: 1, step: 3, text: 'Separate from the vase.'}, {trial: 2, text: 'further'}]"]


def _record_ok(out: Path, complete: bool = True) -> str:
    """'' when ``out`` holds a readable record (events parse, strict JSON summary), else what is wrong."""
    try:
        summary = json.loads((out / "summary.json").read_text(), parse_constant=_no_constant)
    except (OSError, ValueError) as exc:
        return f"summary.json: {exc}"
    if complete and not summary.get("complete"):
        return "summary not complete"
    lines = (out / "events.jsonl").read_text().split("\n") if (out / "events.jsonl").exists() else []
    if lines and lines[-1] == "":
        lines.pop()
    for i, line in enumerate(lines):
        try:
            json.loads(line, parse_constant=_no_constant)
        except ValueError as exc:
            if i < len(lines) - 1 or complete:
                return f"events.jsonl line {i + 1}: {exc}"
    return ""


def _events(out: Path) -> list[dict]:
    return [json.loads(l) for l in (out / "events.jsonl").read_text().splitlines() if l.strip()]


class _Nth:
    """Seeded 'does the fault fire at this call': every call with probability ``p``, or at given calls."""

    def __init__(self, p: float = 0.0, at: tuple = (), seed: int = 0):
        self.p, self.at, self.rng, self.calls = p, set(at), random.Random(seed), 0

    def __call__(self) -> bool:
        self.calls += 1
        return (self.calls - 1) in self.at or self.rng.random() < self.p


def _controller_fault(kind: str, seed: int):
    """Wrap the controller's ``act``: raise / NaN input / wrong shape on some steps."""
    import numpy as np

    from chatmpc_core.api.interfaces import Action

    fire = _Nth(p=0.15, at=(2, 7), seed=seed)

    def patch(exp):
        act = exp.controller.act

        def faulty(x):
            action = act(x)
            if not fire():
                return action
            if kind == "raise":
                raise RuntimeError("injected controller fault")
            if kind == "nan":
                return Action(np.full_like(np.asarray(action.u, float), np.nan), action.solve_time_ms)
            if kind == "nan_time":
                return Action(action.u, float("nan"))
            return Action(np.zeros(len(action.u) + 1), action.solve_time_ms)  # wrong shape

        exp.controller.act = faulty
    return patch


def _solver_fault(seed: int):
    """cbf_mpc's QP solver (whichever its ``solver`` field chooses) fails every solve of a step
    on 10 % of the steps."""
    fire = _Nth(p=0.10, at=(5,), seed=seed)
    failing = {"now": False, "steps": 0}

    def patch(exp):
        controller = exp.controller
        if controller.backend == "cvxpy":
            raise RuntimeError("cbf_mpc does not use a direct solver path")
        qp = controller._ensure_built()
        original = qp.solve

        def solve():
            status, U, E = original()
            return ("solver_error", None, None) if failing["now"] else (status, U, E)

        act = controller.act

        def stepped(x):
            failing["now"] = fire()
            failing["steps"] += failing["now"]
            try:
                return act(x)
            finally:
                failing["now"] = False

        controller.act = stepped
        qp.solve = solve
        return lambda: setattr(qp, "solve", original)
    return patch


def _extractor_fault(kind: str, seed: int):
    from chatmpc_core.api.interfaces import Intent

    def patch(exp):
        names = [s.name for s in exp.interpreter.specs]

        def extract(prompt):
            if kind == "raise":
                raise ValueError("injected extractor fault")
            if kind == "unknown_name":
                return Intent("x", prompt, {"sofa": 1}, 1.0, True)
            if kind == "bad_value":
                return Intent("x", prompt, {names[0]: 5}, 1.0, True)
            if kind == "nan_value":
                return Intent("x", prompt, {names[0]: float("nan")}, 1.0, True)
            if kind == "not_intent":
                return {"marker": {names[0]: 1}}
            time.sleep(60)  # stuck
        exp.extractor.extract = extract
        exp.interpreter.time_budget_s = 1.0
    return patch


def _llm_fault(behaviour: str):
    """The run's extractor becomes fewshot_llm against a broken OpenAI-compatible server."""

    def overrides(url: str) -> list[str]:
        backend = (f"{{type: openai_compatible, base_url: '{url}', model: m, mode: choice, timeout_s: 1.0, "
                   "retries: 1, retry_backoff_s: 0.05}")
        return [f"extractor={{type: fewshot_llm, intents: intents/navigation.yaml, retrieval: none, "
                f"demonstrations: 0, timeout_s: 3.0, backend: {backend}}}"]
    return overrides


FAULT_CASES: dict[str, tuple[str, Any]] = {
    **{f"controller {k}": ("navigation_env_a_regex.yaml", lambda s, k=k: _controller_fault(k, s))
       for k in ("raise", "nan", "wrong_shape", "nan_time")},
    **{f"controller {k} (driving)": ("driving_case1_regex.yaml", lambda s, k=k: _controller_fault(k, s))
       for k in ("raise", "nan", "wrong_shape")},
    "solver fails on 10 % of steps (A)": ("navigation_env_a_regex.yaml", lambda s: _solver_fault(s)),
    "solver fails on 10 % of steps (B)": ("navigation_env_b_regex.yaml", lambda s: _solver_fault(s)),
    **{f"extractor {k}": ("navigation_env_a_regex.yaml", lambda s, k=k: _extractor_fault(k, s))
       for k in ("raise", "unknown_name", "bad_value", "nan_value", "not_intent", "stuck")},
    **{f"LLM server {b}": ("navigation_env_a_regex.yaml", lambda s, b=b: _llm_fault(b)) for b in LLM_BEHAVIOURS},
}


def injected_faults(repeat: int = 1, seed: int = 0, timeout_s: int = 120, only: list[str] | None = None) -> dict:
    """Each fault case in a real run (``repeat`` times, other seeds). Clean: the run ends within
    ``timeout_s`` with a complete strict-JSON record, and the fault left an event."""
    from chatmpc_core.runtime.experiment import load_experiment
    from chatmpc_core.runtime.session import run_session

    out = {"cases": 0, "clean": 0, "unclean": [], "seconds": 0.0}
    start = time.perf_counter()
    workdir = Path(tempfile.mkdtemp(prefix="chatmpc-faults-"))
    try:
        for r in range(repeat):
            for name, (config, make) in FAULT_CASES.items():
                if only and not any(o in name for o in only):
                    continue
                case_seed = seed * 1000 + r
                folder = workdir / f"{re.sub(r'[^a-z0-9]+', '_', name.lower())}_{r}"
                problem, undo = "", None
                try:
                    with time_limit(timeout_s), contextmanager(_server_for(name))() as url:
                        extra = make(case_seed)(url) if name.startswith("LLM") else []
                        exp = load_experiment(CONFIGS / config, [*FAULT_RUN, *extra])
                        if not name.startswith("LLM"):
                            undo = make(case_seed)(exp)
                        summary = run_session(exp, folder, figures=False)
                    problem = _record_ok(folder) or _fault_seen(name, folder, summary)
                except Hang as exc:
                    problem = f"hang: {exc}"
                except BaseException as exc:  # noqa: BLE001
                    problem = f"raised {type(exc).__name__}: {exc}"
                finally:
                    if undo:
                        undo()
                out["cases"] += 1
                out["clean"] += not problem
                if problem:
                    out["unclean"].append({"case": name, "repeat": r, "problem": problem[:300]})
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    out["seconds"] = round(time.perf_counter() - start, 1)
    return out


def _server_for(name: str):
    def gen():
        if name.startswith("LLM server "):
            with broken_server(name[len("LLM server "):], hold_s=5.0) as url:
                yield url
        else:
            yield None
    return gen


def _fault_seen(name: str, folder: Path, summary: dict) -> str:
    """'' when the record shows the injected fault (an event naming it), else what is missing."""
    events = _events(folder)
    kinds = {e.get("event") or e.get("kind") for e in events}
    if name.startswith("controller nan_time"):
        if summary.get("errors") or "controller_fault" in kinds:
            return "a NaN solve time was taken for a fault"
    elif name.startswith("controller"):
        if "controller_fault" not in kinds:
            return "no controller_fault event"
    elif name.startswith("solver"):
        if "solver_fallback" not in kinds:
            return "no solver_fallback event"
        if any(t.get("collided") for t in summary.get("trials", [])):
            return "an obstacle was entered after the solver failures"
    else:
        said = [e for e in events if (e.get("event") or e.get("kind")) in ("prompt", "interpretation", "reply")]
        if not said:
            return f"no prompt event (kinds: {sorted(map(str, kinds))})"
        if any(e.get("understood") for e in said):
            return "a broken component's answer was understood"
    if len(summary.get("trials", [])) != 2:
        return f"{len(summary.get('trials', []))} trials in the summary, not 2"
    return ""
