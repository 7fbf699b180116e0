"""Reliability, parts ``configs`` and ``files``: mutated configs through ``chatmpc validate``;
hostile files where a config, a prompt file or a record goes."""

from __future__ import annotations

import copy
import random
import re
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator

from reliability_common import CONFIGS, FUZZ_BASES, HOSTILE_VALUES, TEXT_ATTACKS, Hang, time_limit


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
    from chatmpc_core.config.loading import load_raw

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

    from chatmpc_core.cli.app import app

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

    from chatmpc_core.runtime.experiment import load_experiment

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

    from chatmpc_core.cli.app import app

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
