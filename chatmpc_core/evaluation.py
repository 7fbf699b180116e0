"""Score an intent extractor on labelled prompts: accuracy, confusion, rejection, latency.

A dataset has one ``intent<TAB>prompt`` per line; the intent ``none`` marks a prompt the
extractor must reject (zero marker, ``understood: false``). Blank lines and lines starting with
``#`` are ignored.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chatmpc_core.errors import ConfigError, Problem
from chatmpc_core.interfaces import IntentExtractor

NONE = "none"


@dataclass(frozen=True)
class Sample:
    line: int
    intent: str
    prompt: str


def read_dataset(path: Path, known: set[str] | None = None) -> list[Sample]:
    """The labelled prompts of ``path``; with ``known``, every label must be one of those or none."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(Problem("file not found", str(path))) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(Problem(f"cannot read: {exc}", str(path))) from None
    samples, problems = [], []
    for number, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        intent, tab, prompt = raw.partition("\t")
        intent, prompt = intent.strip(), prompt.strip()
        if not tab:
            problems.append(Problem("expected 'intent<TAB>prompt' (no tab found)", str(path), number))
        elif not intent or not prompt:
            problems.append(Problem(f"empty {'intent' if not intent else 'prompt'}", str(path), number))
        elif known is not None and intent != NONE and intent not in known:
            names = ", ".join([*sorted(known), NONE])
            problems.append(Problem(f"unknown intent {intent!r}; expected one of: {names}", str(path), number))
        else:
            samples.append(Sample(number, intent, prompt))
    if problems:
        raise ConfigError(problems)
    if not samples:
        raise ConfigError(Problem("no labelled prompts", str(path)))
    return samples


def known_intents(extractor: IntentExtractor) -> set[str] | None:
    """The intent names an extractor can answer, when it says (learned and regex ones do)."""
    intents = getattr(extractor, "intents", None)
    if not intents:
        return None
    return {getattr(i, "name", i) for i in intents}


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def evaluate_extractor(extractor: IntentExtractor, samples: list[Sample]) -> dict:
    """Run ``extractor`` on every sample; see :func:`evaluate` for the result's shape."""
    extractor.extract(samples[0].prompt)  # first call may pay one-off set-up; not a latency
    confusion: dict[str, dict[str, int]] = {}
    errors, latencies, cpu = [], [], []
    for s in samples:
        start, start_cpu = time.perf_counter(), time.thread_time()
        intent = extractor.extract(s.prompt)
        latencies.append((time.perf_counter() - start) * 1e3)
        cpu.append((time.thread_time() - start_cpu) * 1e3)
        got = intent.name if intent.understood and intent.name else NONE
        row = confusion.setdefault(s.intent, {})
        row[got] = row.get(got, 0) + 1
        if got != s.intent:
            errors.append({
                "line": s.line, "prompt": s.prompt, "expected": s.intent, "got": got,
                "confidence": round(float(intent.confidence), 4),
            })
    per_intent = {}
    for name in sorted(confusion, key=lambda n: (n == NONE, n)):
        n = sum(confusion[name].values())
        correct = confusion[name].get(name, 0)
        per_intent[name] = {"n": n, "correct": correct, "accuracy": correct / n}
    in_scope = [s for s in samples if s.intent != NONE]
    out_scope = len(samples) - len(in_scope)
    in_correct = sum(v["correct"] for k, v in per_intent.items() if k != NONE)
    in_rejected = sum(row.get(NONE, 0) for k, row in confusion.items() if k != NONE)
    lat, cpu_ms = np.asarray(latencies), np.asarray(cpu)
    return {
        "extractor": type(extractor).__name__,
        "counts": {"prompts": len(samples), "in_scope": len(in_scope), "out_of_scope": out_scope},
        "accuracy": _ratio(in_correct, len(in_scope)),
        "rejection_rate": _ratio(confusion.get(NONE, {}).get(NONE, 0), out_scope),
        "false_rejection_rate": _ratio(in_rejected, len(in_scope)),
        "per_intent": per_intent,
        "confusion": confusion,
        "errors": errors,
        "latency_ms": {
            "median": float(np.median(lat)),
            "p90": float(np.percentile(lat, 90)),
            "mean": float(lat.mean()),
            "max": float(lat.max()),
        },
        # This thread's processor time: what a prompt costs on an idle machine, even on a busy one.
        "cpu_ms": {"median": float(np.median(cpu_ms)), "p90": float(np.percentile(cpu_ms, 90))},
    }


def evaluate(config: Path, dataset: Path, overrides: list[str] | None = None) -> dict:
    """Build the experiment of ``config`` and score its extractor on ``dataset``.

    Returns a JSON-ready dict: ``config``, ``dataset``, ``extractor`` (class name),
    ``counts`` {prompts, in_scope, out_of_scope}, ``accuracy`` (in-scope prompts given their
    intent), ``rejection_rate`` (out-of-scope prompts rejected), ``false_rejection_rate``
    (in-scope prompts rejected), ``per_intent`` {label: {n, correct, accuracy}},
    ``confusion`` {label: {predicted or "none": count}}, ``errors`` [{line, prompt, expected,
    got, confidence}], ``latency_ms`` {median, p90, mean, max} wall time per prompt after one
    warm-up call, ``cpu_ms`` {median, p90} the calling thread's processor time per prompt,
    ``build_seconds`` {experiment, extractor}. Ratios are null when their set is empty;
    ``build_seconds.extractor`` is null for an extractor that does not time itself.
    """
    from chatmpc_core.experiment import load_experiment

    start = time.perf_counter()
    experiment = load_experiment(config, overrides)
    built = time.perf_counter() - start
    extractor = experiment.extractor
    samples = read_dataset(dataset, known_intents(extractor))
    result = {"config": str(config), "dataset": str(dataset), **evaluate_extractor(extractor, samples)}
    own = getattr(extractor, "build_seconds", None)
    result["build_seconds"] = {"experiment": built, "extractor": own}
    return result


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{100 * value:.1f}%"


def format_report(result: dict) -> str:
    """A human-readable table of :func:`evaluate`'s result."""
    counts, lat = result["counts"], result["latency_ms"]
    lines = [
        f"{result.get('dataset', 'dataset')}: {result['extractor']}"
        + (f" ({result['config']})" if result.get("config") else ""),
        f"  in scope      {counts['in_scope']:4d} prompts   accuracy {_pct(result['accuracy'])}"
        f"   rejected by mistake {_pct(result['false_rejection_rate'])}",
        f"  out of scope  {counts['out_of_scope']:4d} prompts   rejected {_pct(result['rejection_rate'])}",
        f"  latency       median {lat['median']:.1f} ms   p90 {lat['p90']:.1f} ms   max {lat['max']:.1f} ms"
        + (f"   (processor median {result['cpu_ms']['median']:.1f} ms)" if result.get("cpu_ms") else ""),
    ]
    build = result.get("build_seconds") or {}
    if build:
        parts = [f"experiment {build['experiment']:.2f} s"] if build.get("experiment") is not None else []
        if build.get("extractor") is not None:
            parts.insert(0, f"extractor {build['extractor']:.2f} s")
        lines.append("  build         " + "   ".join(parts))
    width = max(len(k) for k in result["per_intent"])
    lines += ["", f"  {'intent':<{width}}    n  correct  predicted as"]
    for name, row in result["per_intent"].items():
        got = result["confusion"][name]
        spread = ", ".join(f"{k} {v}" for k, v in sorted(got.items(), key=lambda kv: -kv[1]))
        lines.append(f"  {name:<{width}} {row['n']:4d}  {_pct(row['accuracy']):>7}  {spread}")
    if result["errors"]:
        lines += ["", "  errors:"]
        for e in result["errors"]:
            lines.append(
                f"    line {e['line']}: expected {e['expected']}, got {e['got']} "
                f"({e['confidence']:.2f}): {e['prompt']}"
            )
    return "\n".join(lines)
