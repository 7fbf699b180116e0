"""Reliability campaign: hostile inputs against ChatMPC, with a count of clean outcomes.

    python benchmarks/reliability.py                  # every part, default sizes
    python benchmarks/reliability.py --configs 500 --seed 3
    python benchmarks/reliability.py --json

Parts so far (each prints how many cases it tried and how many ended cleanly):

* ``configs``: seeded mutations of the bundled configs (values replaced by NaN, ±inf, huge or
  negative integers, wrong types, escaping names and paths; keys deleted or added; YAML tags,
  anchors, alias bombs, deep nesting, bytes that are not UTF-8 written into the text). Each is
  checked with ``chatmpc validate`` in-process. Clean: exit 0, or exit 2 with every problem
  naming its file (with line) or field; never a traceback, an exit 1, or a hang.
* ``files``: hostile files given where a config or a prompt file goes (devices, folders, links
  to secrets outside the config's folder, non-UTF-8) and a record folder with planted links.
* ``llm``: an OpenAI-compatible server that closes the connection, answers 500, answers
  garbage, is slow, or trickles its answer a byte at a time. Clean: a "not understood" answer
  within the request deadline (plus a small margin), and nothing written outside.

Further parts (hostile prompts per extractor, injected controller faults, interrupts) are to be
added here in the same form: a function returning ``{"cases": n, "clean": k, ...}``.
"""

from __future__ import annotations

import argparse
import copy
import http.server
import json
import os
import random
import re
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
os.environ.setdefault("OMP_NUM_THREADS", "1")

# Configs that validate without model weights (the learned extractors' are loaded once, slowly).
FUZZ_BASES = (
    "navigation_env_a_regex.yaml",
    "navigation_env_b_regex.yaml",
    "driving_case1_regex.yaml",
    "driving_case2_regex.yaml",
)

HOSTILE_VALUES: tuple[Any, ...] = (
    float("nan"), float("inf"), float("-inf"), -1, 0, -(2**63), 2**64, 10**30, 1e308, -1e308,
    "", " ", "../../../escape", "/etc/passwd", "/dev/zero", "x" * 5000, "\x00", "é\u2028",
    None, True, [], {}, [1, 2, 3], [float("nan"), 1], {"a": 1}, {"type": "nope"}, 0.5, -0.5, "1e999",
)

TEXT_ATTACKS = (
    "tag_list", "tag_map", "tag_scalar", "alias_cycle", "alias_bomb", "deep", "not_utf8",
    "truncate", "merge_key", "huge_int", "tab_indent", "duplicate",
)


# --- mutated configs ----------------------------------------------------------------------------------


def _paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(data, dict):
        for k, v in data.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += _paths(v, (*prefix, i))
    return out


def _set(data: Any, path: tuple, value: Any, delete: bool = False) -> None:
    target = data
    for part in path[:-1]:
        target = target[part]
    if delete:
        del target[path[-1]]
    else:
        target[path[-1]] = value


def _yaml_dump(data: Any) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=10**6)


def _text_attack(rng: random.Random, text: str, kind: str) -> bytes:
    lines = text.splitlines()
    if kind == "tag_list":
        extra = "description: !!python/tuple [1, 2]\n"
    elif kind == "tag_map":
        extra = "description: !!python/object/apply:os.system {args: [echo hi]}\n"
    elif kind == "tag_scalar":
        extra = "description: !custom hello\n"
    elif kind == "alias_cycle":
        extra = "description: &a [*a]\n"
    elif kind == "alias_bomb":
        rows = ['l0: &l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
        rows += [f"l{i}: &l{i} [{','.join(['*l' + str(i - 1)] * 9)}]" for i in range(1, 9)]
        extra = "description:\n" + "\n".join("  " + r for r in rows) + "\n"
    elif kind == "deep":
        depth = rng.choice((70, 500, 5000))
        extra = "description: " + "[" * depth + "]" * depth + "\n"
    elif kind == "not_utf8":
        cut = rng.randrange(len(text) + 1)
        return text[:cut].encode() + b"\xff\xfe\xc3" + text[cut:].encode()
    elif kind == "truncate":
        return text[: rng.randrange(len(text) + 1)].encode()
    elif kind == "merge_key":
        extra = "base: &b {horizon: 3}\ncontroller2:\n  <<: *b\n"
    elif kind == "huge_int":
        extra = "seed: " + "9" * 5000 + "\n"
    elif kind == "tab_indent":
        extra = "runtime:\n\ttrials: 2\n"
    else:  # duplicate
        extra = "seed: 1\nseed: 2\n"
    # Duplicate top-level keys are refused too, so replace the config's own key where there is one.
    key = extra.split(":", 1)[0]
    lines = [l for l in lines if not l.startswith(key + ":")] if key in ("description", "seed") else lines
    return ("\n".join(lines) + "\n" + extra).encode()


def mutated_configs(n: int, seed: int = 0) -> Iterator[tuple[str, str, bytes]]:
    """``n`` mutated configs: (base name, what was done, file bytes). Deterministic in ``seed``."""
    from chatmpc_core.config import load_raw

    rng = random.Random(seed)
    bases = {name: load_raw(CONFIGS / name).data for name in FUZZ_BASES}
    for i in range(n):
        name = FUZZ_BASES[i % len(FUZZ_BASES)]
        data = copy.deepcopy(bases[name])
        if rng.random() < 0.2:
            kind = rng.choice(TEXT_ATTACKS)
            yield name, f"text:{kind}", _text_attack(rng, _yaml_dump(data), kind)
            continue
        steps = []
        for _ in range(rng.choice((1, 1, 1, 2, 3))):
            paths = _paths(data)
            path = rng.choice(paths)
            action = rng.random()
            if action < 0.7:
                value = copy.deepcopy(rng.choice(HOSTILE_VALUES))
                _set(data, path, value)
                steps.append(f"{'.'.join(map(str, path))}={value!r:.40}")
            elif action < 0.85 and isinstance(path[-1], str) and len(path) > 0:
                _set(data, path, None, delete=True)
                steps.append(f"del {'.'.join(map(str, path))}")
            else:
                parent = path[:-1]
                target = data
                for part in parent:
                    target = target[part]
                if isinstance(target, dict):
                    target["unexpected_" + str(rng.randrange(100))] = 1
                    steps.append(f"add key under {'.'.join(map(str, parent)) or 'top'}")
                else:
                    _set(data, path, {"nested": [path[-1]]})
                    steps.append(f"{'.'.join(map(str, path))}=mapping")
        yield name, "; ".join(steps), _yaml_dump(data).encode()


class Hang(Exception):
    pass


@contextmanager
def time_limit(seconds: int):
    """Raise Hang in the main thread after ``seconds`` (SIGALRM; POSIX)."""

    def fire(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


_LOCATED = re.compile(r"^  (\S+\.yaml(:\d+)?: |--set [^:]*: |\S+\.yaml: )")


def classify(exit_code: int, output: str, exception: BaseException | None) -> str:
    """'ok' (exit 0), 'located' (exit 2, every problem with its place), else what went wrong."""
    if exception is not None and not isinstance(exception, SystemExit):
        return f"escaped {type(exception).__name__}"
    if "Traceback" in output:
        return "traceback"
    if exit_code == 0:
        return "ok"
    if exit_code != 2:
        return f"exit {exit_code}"
    problems = [l for l in output.splitlines() if l.startswith("  ")]
    if not problems or not all(_LOCATED.match(l) for l in problems):
        return "exit 2 without a place"
    return "located"


def validate_case(folder: Path, name: str, data: bytes, timeout_s: int = 60) -> tuple[str, str]:
    """Write a mutated config next to the bundled ones and validate it in-process."""
    from typer.testing import CliRunner

    from chatmpc_core.cli import app

    path = folder / f"fuzz_{name}"
    path.write_bytes(data)
    try:
        with time_limit(timeout_s):
            result = CliRunner().invoke(app, ["validate", str(path)])
    except Hang as exc:
        return "hang", str(exc)
    outcome = classify(result.exit_code, result.output, result.exception)
    if outcome == "ok":
        where = non_finite_accepted(path)
        if where:
            return "non-finite number accepted", where
    return outcome, result.output


def non_finite_accepted(path: Path) -> str:
    """The first validated setting of the config at ``path`` that is NaN or ±inf, or ''."""
    import math

    from chatmpc_core.experiment import load_experiment

    exp = load_experiment(path)
    models = {"": exp.config}
    for kind in ("plant", "controller", "extractor", "updater", "user"):
        models[kind] = getattr(exp, kind).params

    def walk(value: Any, where: str) -> str:
        if isinstance(value, float) and not math.isfinite(value):
            return where
        items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, (list, tuple)) else ()
        for k, v in items:
            found = walk(v, f"{where}.{k}")
            if found:
                return found
        return ""

    for kind, model in models.items():
        found = walk(model.model_dump(), kind)
        if found:
            return found
    return ""


def fuzz_configs(n: int = 320, seed: int = 0, workdir: Path | None = None) -> dict:
    """Validate ``n`` mutated configs; counts of outcomes and the first few unclean ones."""
    own = workdir is None
    workdir = Path(tempfile.mkdtemp(prefix="chatmpc-fuzz-")) if own else workdir
    folder = workdir / "configs"
    shutil.copytree(CONFIGS, folder, dirs_exist_ok=True)
    counts: dict[str, int] = {}
    bad: list[dict] = []
    start = time.perf_counter()
    try:
        for i, (base, what, data) in enumerate(mutated_configs(n, seed)):
            outcome, output = validate_case(folder, base, data)
            counts[outcome] = counts.get(outcome, 0) + 1
            if outcome not in ("ok", "located") and len(bad) < 10:
                bad.append({"case": i, "base": base, "mutation": what, "outcome": outcome,
                            "output": output[-600:]})
    finally:
        if own:
            shutil.rmtree(workdir, ignore_errors=True)
    clean = counts.get("ok", 0) + counts.get("located", 0)
    return {"cases": n, "clean": clean, "exit_0": counts.get("ok", 0), "exit_2_located": counts.get("located", 0),
            "unclean": {k: v for k, v in counts.items() if k not in ("ok", "located")}, "examples": bad,
            "seconds": round(time.perf_counter() - start, 1)}


# --- hostile files ------------------------------------------------------------------------------------


def hostile_files(workdir: Path | None = None) -> dict:
    """Devices, folders, secrets outside the tree, non-UTF-8 and planted links: all exit 2."""
    from typer.testing import CliRunner

    from chatmpc_core.cli import app

    own = workdir is None
    workdir = Path(tempfile.mkdtemp(prefix="chatmpc-files-")) if own else workdir
    folder = workdir / "configs"
    shutil.copytree(CONFIGS, folder, dirs_exist_ok=True)
    secret = workdir / "secret.yaml"
    secret.write_text("api_token: s3cr3t-value\npassword: hunter2\n")
    base = "extends: navigation_env_a_regex.yaml\n"
    cases = {
        "config is /dev/zero": ["validate", "/dev/zero"],
        "config is a folder": ["validate", str(folder)],
        "intents: /dev/zero": ["validate", _write(folder / "i1.yaml", base + "extractor: {type: regex, intents: /dev/zero}\n")],
        "intents: ''": ["validate", _write(folder / "i2.yaml", base + "extractor: {type: regex, intents: ''}\n")],
        "intents outside": ["validate", _write(folder / "i3.yaml", base + f"extractor: {{type: regex, intents: {secret}}}\n")],
        "extends outside": ["validate", _write(folder / "i4.yaml", f"extends: {secret}\n")],
        "name escapes": ["validate", _write(folder / "i5.yaml", base + "name: ../../../x\n")],
        "absolute name": ["validate", _write(folder / "i6.yaml", base + "name: /tmp/x\n")],
        "non-UTF-8 config": ["validate", _write(folder / "i7.yaml", b"name: \xff\n")],
        "non-UTF-8 --file": ["interpret", str(folder / "navigation_env_a_regex.yaml"), "--file",
                             _write(workdir / "p.txt", b"Separate from the vase.\n\xff\n")],
    }
    out = {"cases": 0, "clean": 0, "leaked": 0, "unclean": []}
    for what, args in cases.items():
        result = CliRunner().invoke(app, args)
        text = result.output
        ok = result.exit_code == 2 and "Traceback" not in text
        leaked = "s3cr3t" in text or "hunter2" in text or "api_token" in text
        out["cases"] += 1
        out["clean"] += ok and not leaked
        out["leaked"] += leaked
        if not ok or leaked:
            out["unclean"].append({"case": what, "exit": result.exit_code, "output": text[-300:]})
    # A planted symbolic link in the output folder is refused, and its target left alone.
    victim = workdir / "victim.txt"
    victim.write_text("untouched\n")
    run_dir = workdir / "run"
    run_dir.mkdir()
    (run_dir / "events.jsonl").symlink_to(victim)
    result = CliRunner().invoke(app, ["run", str(folder / "navigation_env_a_regex.yaml"), "--out", str(run_dir),
                                      "-q", "--set", "runtime.max_steps=2", "--set", "output.figures=false"])
    ok = result.exit_code == 2 and victim.read_text() == "untouched\n"
    out["cases"] += 1
    out["clean"] += ok
    if not ok:
        out["unclean"].append({"case": "planted link", "exit": result.exit_code, "output": result.output[-300:]})
    if own:
        shutil.rmtree(workdir, ignore_errors=True)
    return out


def _write(path: Path, content: str | bytes) -> str:
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return str(path)


# --- broken LLM servers ---------------------------------------------------------------------------------

GOOD = json.dumps({"choices": [{"index": 0, "message": {"role": "assistant", "content": "none"}}]}).encode()


class BrokenHandler(http.server.BaseHTTPRequestHandler):
    """One way of failing per server: ``self.server.behaviour``."""

    def log_message(self, *args):
        pass

    def do_POST(self):
        self.rfile.read(int(self.headers.get("Content-Length", 0)))
        how = self.server.behaviour
        try:
            if how == "closed":
                self.connection.shutdown(socket.SHUT_RDWR)
                return
            if how == "500":
                return self._send(500, b'{"error": "overloaded"}')
            if how == "garbage":
                return self._send(200, b"\x00\xff<html>" + b"[" * 100000)
            if how == "slow":
                time.sleep(self.server.hold_s)
                return self._send(200, GOOD)
            if how == "trickle_body":
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(GOOD) * 100))
                self.end_headers()
                for _ in range(len(GOOD) * 100):
                    self.wfile.write(b" ")
                    self.wfile.flush()
                    time.sleep(0.05)
                return
            if how == "trickle_headers":
                for byte in b"HTTP/1.1 200 OK\r\n" + b"X-Slow: " + b"a" * 10000:
                    self.wfile.write(bytes([byte]))
                    self.wfile.flush()
                    time.sleep(0.05)
                return
            return self._send(200, GOOD)
        except (BrokenPipeError, ConnectionResetError, OSError):
            return

    def _send(self, code: int, data: bytes) -> None:
        self.send_response(code)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)


@contextmanager
def broken_server(behaviour: str, hold_s: float = 30.0):
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), BrokenHandler)
    srv.behaviour, srv.hold_s, srv.daemon_threads = behaviour, hold_s, True
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}/v1"
    finally:
        srv.shutdown()
        srv.server_close()


LLM_BEHAVIOURS = ("closed", "500", "garbage", "slow", "trickle_body", "trickle_headers")


def broken_llm_servers(timeout_s: float = 1.0) -> dict:
    """The few-shot extractor against each broken server: a 'not understood' answer in time."""
    from chatmpc_core.interfaces import Context, ParameterSpec
    from chatmpc_core.interpreter import Interpreter
    from chatmpc_plugins.extractors.fewshot_llm import FewShotLLMExtractor as X
    from chatmpc_plugins.updaters.multiplicative import MultiplicativeUpdater as U

    theta = (ParameterSpec("vase", 0.4, 0.01, 1.0), ParameterSpec("toy", 0.4, 0.01, 1.0))
    ctx = Context(base_dirs=(CONFIGS,), parameters=theta)
    out = {"cases": 0, "clean": 0, "worst_s": 0.0, "unclean": []}
    for how in LLM_BEHAVIOURS:
        with broken_server(how) as url:
            block = {"type": "openai_compatible", "base_url": url, "model": "m", "mode": "choice",
                     "timeout_s": timeout_s, "retries": 1, "retry_backoff_s": 0.05}
            params = X.Params.model_validate(
                {"intents": "intents/navigation.yaml", "backend": block, "retrieval": "none",
                 "demonstrations": 0, "timeout_s": 3 * timeout_s},
                context={"context": ctx},
            )
            interp = Interpreter(X(params, ctx), U(U.Params(eta0=2.0), ctx), theta)
            start = time.perf_counter()
            result = interp.interpret("Separate from the vase.")
            took = time.perf_counter() - start
        ok = not result.understood and not result.changed and took < 3 * timeout_s + 0.5
        out["cases"] += 1
        out["clean"] += ok
        out["worst_s"] = round(max(out["worst_s"], took), 2)
        if not ok:
            out["unclean"].append({"server": how, "seconds": round(took, 2), "reply": result.reply})
    return out


# --- the report -----------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", type=int, default=320, help="Mutated configs to validate.")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip", nargs="*", default=[], choices=["configs", "files", "llm"])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    report: dict[str, Any] = {}
    if "configs" not in args.skip:
        report["configs"] = fuzz_configs(args.configs, args.seed)
    if "files" not in args.skip:
        report["files"] = hostile_files()
    if "llm" not in args.skip:
        report["llm"] = broken_llm_servers()
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        if "configs" in report:
            c = report["configs"]
            print(f"configs fuzzed: {c['cases']}; clean {c['clean']} (exit 0: {c['exit_0']}, exit 2 with the "
                  f"place named: {c['exit_2_located']}); unclean: {c['unclean'] or 0}; {c['seconds']} s")
            for e in c["examples"]:
                print(f"  case {e['case']} ({e['base']}: {e['mutation']}): {e['outcome']}")
        if "files" in report:
            f = report["files"]
            print(f"hostile files and folders: {f['cases']}; clean {f['clean']}; contents leaked: {f['leaked']}")
        if "llm" in report:
            l = report["llm"]
            print(f"broken LLM servers: {l['cases']} ({', '.join(LLM_BEHAVIOURS)}); clean {l['clean']}; "
                  f"slowest answer {l['worst_s']} s")
    unclean = sum(part["cases"] - part["clean"] for part in report.values())
    return 1 if unclean else 0


if __name__ == "__main__":
    sys.exit(main())
