"""Score an intent extractor on labelled prompts: accuracy, markers, confusion, questions, latency.

A dataset has one ``label<TAB>prompt`` per line, where the label is, line by line, either

* an intent name (``away_from_vase``): the prompt means that intent;
* a full marker (``vase=-1,toy=+1``; components not named are 0): what the prompt should do
  to every parameter, for prompts that speak of several;
* ``none``: a prompt the extractor must reject (zero marker, ``understood: false``).

Blank lines and lines starting with ``#`` are ignored. A corpus file (``configs/corpus/*.tsv``)
starts with the header ``writer<TAB>split<TAB>label<TAB>prompt`` instead; ``split`` then picks
the rows of one split (``train``, ``dev``, ``heldout``) or several (``train,dev``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chatmpc_core.api.errors import ConfigError, Problem
from chatmpc_core.api.interfaces import Intent, IntentExtractor
from chatmpc_core.language.intents import IntentSpec

NONE = "none"
QUESTION = "question"
"""What an extractor 'predicted' when it asked back instead of answering."""


@dataclass(frozen=True)
class Sample:
    line: int
    intent: str
    """The label as written: an intent name, ``none``, or the marker in canonical form."""
    prompt: str
    marker: dict[str, int] | None = None
    """The expected marker (non-zero components) when the line gives one (``none``: {})."""


def marker_label(marker: dict[str, int]) -> str:
    """A marker's canonical label: ``toy=+1,vase=-1`` (names sorted, zeros left out), or none."""
    parts = [f"{k}={v:+d}" for k, v in sorted(marker.items()) if v]
    return ",".join(parts) if parts else NONE


_SIGNS = {"-1": -1, "-": -1, "+1": 1, "1": 1, "+": 1, "0": 0, "+0": 0, "-0": 0}


def parse_marker(text: str, parameters: set[str] | None = None) -> dict[str, int]:
    """``vase=-1,toy=+1`` → {vase: -1, toy: 1}; ValueError with the reason otherwise."""
    marker: dict[str, int] = {}
    for part in text.split(","):
        name, eq, value = (x.strip() for x in part.partition("="))
        if not eq or not name:
            raise ValueError(f"bad marker component {part.strip()!r}; expected name=-1, name=0 or name=+1")
        if value not in _SIGNS:
            raise ValueError(f"bad marker value {part.strip()!r}; values are -1, 0 or +1")
        if parameters is not None and name not in parameters:
            raise ValueError(f"unknown parameter {name!r}; expected one of: {', '.join(sorted(parameters))}")
        if name in marker:
            raise ValueError(f"parameter {name!r} given twice")
        marker[name] = _SIGNS[value]
    return {k: v for k, v in marker.items() if v}


CORPUS_HEADER = ("writer", "split", "label", "prompt")


def read_dataset(
    path: Path, known: set[str] | None = None, parameters: set[str] | None = None,
    split: str | None = None,
) -> list[Sample]:
    """The labelled prompts of ``path``; with ``known``, every intent label must be one of those
    or none; with ``parameters``, every marker label may name only those; with ``split``, only
    the rows of those splits of a corpus file (comma-separated names)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(Problem("file not found", str(path))) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(Problem(f"cannot read: {exc}", str(path))) from None
    samples, problems = [], []
    corpus, wanted = False, {s.strip() for s in split.split(",")} if split else None
    for number, raw in enumerate(text.split("\n"), start=1):
        raw = raw.removesuffix("\r")
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        if not samples and not problems and not corpus and tuple(raw.lower().split("\t")) == CORPUS_HEADER:
            corpus = True
            continue
        if corpus:
            cells = raw.split("\t", 3)
            if len(cells) < 4:
                problems.append(Problem("expected 'writer<TAB>split<TAB>label<TAB>prompt'", str(path), number))
                continue
            if wanted is not None and cells[1].strip() not in wanted:
                continue
            raw = f"{cells[2]}\t{cells[3]}"
        intent, tab, prompt = raw.partition("\t")
        intent, prompt = intent.strip(), prompt.strip()
        if not tab:
            problems.append(Problem("expected 'intent<TAB>prompt' (no tab found)", str(path), number))
        elif not intent or not prompt:
            problems.append(Problem(f"empty {'intent' if not intent else 'prompt'}", str(path), number))
        elif "=" in intent:
            try:
                marker = parse_marker(intent, parameters)
            except ValueError as exc:
                problems.append(Problem(str(exc), str(path), number))
            else:
                samples.append(Sample(number, marker_label(marker), prompt, marker))
        elif intent == NONE:
            samples.append(Sample(number, NONE, prompt, {}))
        elif known is not None and intent not in known:
            names = ", ".join([*sorted(known), NONE])
            problems.append(Problem(f"unknown intent {intent!r}; expected one of: {names}", str(path), number))
        else:
            samples.append(Sample(number, intent, prompt))
    if problems:
        raise ConfigError(problems)
    if wanted is not None and not corpus:
        raise ConfigError(Problem(f"a split ({split}) was asked for, but the file has no "
                                  f"'{chr(9).join(CORPUS_HEADER)}' header", str(path), 1))
    if not samples:
        raise ConfigError(Problem(f"no labelled prompts{f' in split {split}' if split else ''}", str(path)))
    return samples


def known_intents(extractor: IntentExtractor) -> set[str] | None:
    """The intent names an extractor can answer, when it says (learned and regex ones do)."""
    if not extractor.intents:
        return None
    return {_intent_name(i) for i in extractor.intents}


def _intent_name(intent) -> str:
    return intent if isinstance(intent, str) else intent.name


def intent_markers(extractor: IntentExtractor) -> dict[str, dict[str, int]]:
    """Intent name → its marker's non-zero components, for extractors whose intents carry one."""
    out = {}
    for i in extractor.intents:
        if isinstance(i, IntentSpec) and isinstance(i.marker, dict):
            out[i.name] = {k: v for k, v in i.marker.items() if v}
    return out


def parameter_names(extractor: IntentExtractor) -> list[str] | None:
    """The controller's parameter names the extractor was built for, when known."""
    specs = extractor.context.parameters if extractor.context is not None else None
    return [s.name for s in specs] if specs else None


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def _sign(v: int | None) -> str:
    return "?" if v is None else f"{v:+d}" if v else "0"


def evaluate_extractor(
    extractor: IntentExtractor, samples: list[Sample], parameters: list[str] | None = None
) -> dict:
    """Run ``extractor`` on every sample; see :func:`evaluate` for the result's shape."""
    try:
        extractor.extract(samples[0].prompt)  # first call may pay one-off set-up; not a latency
    except Exception:
        pass  # counted below, where the same prompt is asked again
    markers_of = intent_markers(extractor)
    parameters = parameters or parameter_names(extractor)
    confusion: dict[str, dict[str, int]] = {}
    components: dict[str, dict[str, dict[str, int]]] = {}
    errors, latencies, cpu = [], [], []
    scored = exact = wrong = spurious = questions = 0
    groups = {"single": [0, 0, 0], "multi": [0, 0, 0]}  # n, exact, wrong sign
    failures = 0
    for s in samples:
        start, start_cpu = time.perf_counter(), time.thread_time()
        try:
            intent = extractor.extract(s.prompt)
            failed = None
        except Exception as exc:  # one failing prompt is a wrong answer, not the end of the run
            intent, failed = Intent.not_understood(s.prompt), f"{type(exc).__name__}: {exc}"
            failures += 1
        latencies.append((time.perf_counter() - start) * 1e3)
        cpu.append((time.thread_time() - start_cpu) * 1e3)
        asked = isinstance(intent, Intent) and intent.clarification is not None
        questions += asked
        predicted = {k: int(v) for k, v in intent.marker.items() if v} if intent.understood else {}
        if s.marker is not None and s.intent != NONE:  # a marker label: compare markers
            got = marker_label(predicted) if predicted else (QUESTION if asked else NONE)
        else:
            got = intent.name if intent.understood and intent.name else (QUESTION if asked else NONE)
        row = confusion.setdefault(s.intent, {})
        row[got] = row.get(got, 0) + 1
        expected = s.marker if s.marker is not None else markers_of.get(s.intent)
        wrong_here = False
        if expected is not None:
            scored += 1
            hit = predicted == expected and not asked
            wrong_here = any(predicted.get(k, 0) == -v for k, v in expected.items() if v)
            exact += hit
            wrong += wrong_here
            spurious += any(v and not expected.get(k) for k, v in predicted.items())
            if expected:
                g = groups["multi" if len(expected) > 1 else "single"]
                g[0] += 1
                g[1] += hit
                g[2] += wrong_here
            for name in parameters or sorted({*expected, *predicted}):
                cell = components.setdefault(name, {}).setdefault(_sign(expected.get(name, 0)), {})
                key = _sign(None if asked else predicted.get(name, 0))
                cell[key] = cell.get(key, 0) + 1
        if got != s.intent:
            errors.append({
                "line": s.line, "prompt": s.prompt, "expected": s.intent, "got": got,
                "confidence": round(float(intent.confidence), 4), "wrong_sign": wrong_here,
                **({"error": failed} if failed else {}),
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
        "question_rate": _ratio(questions, len(samples)),
        "failures": failures,
        "markers": {
            "n": scored,
            "exact_match": _ratio(exact, scored),
            "wrong_sign": _ratio(wrong, scored),
            "spurious": _ratio(spurious, scored),
            "single": {"n": groups["single"][0], "exact_match": _ratio(groups["single"][1], groups["single"][0]),
                       "wrong_sign": _ratio(groups["single"][2], groups["single"][0])},
            "multi": {"n": groups["multi"][0], "exact_match": _ratio(groups["multi"][1], groups["multi"][0]),
                      "wrong_sign": _ratio(groups["multi"][2], groups["multi"][0])},
        },
        "component_confusion": components,
        "per_intent": per_intent,
        "confusion": confusion,
        "errors": errors,
        "latency_ms": {
            "median": float(np.median(lat)),
            "p50": float(np.percentile(lat, 50)),
            "p90": float(np.percentile(lat, 90)),
            "p95": float(np.percentile(lat, 95)),
            "mean": float(lat.mean()),
            "max": float(lat.max()),
        },
        # This thread's processor time: what a prompt costs on an idle machine, even on a busy one.
        "cpu_ms": {"median": float(np.median(cpu_ms)), "p90": float(np.percentile(cpu_ms, 90))},
    }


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
        f"  latency       p50 {lat.get('p50', lat['median']):.1f} ms   p95 {lat.get('p95', lat['p90']):.1f} ms"
        f"   max {lat['max']:.1f} ms"
        + (f"   (processor median {result['cpu_ms']['median']:.1f} ms)" if result.get("cpu_ms") else ""),
    ]
    m = result.get("markers")
    if m and m["n"]:
        lines.insert(3, (
            f"  markers       {m['n']:4d} prompts   exact {_pct(m['exact_match'])}   any wrong sign "
            f"{_pct(m['wrong_sign'])}   moved unasked {_pct(m['spurious'])}   asked back "
            f"{_pct(result.get('question_rate'))}"
        ))
        for group, title in (("single", "one component"), ("multi", "several")):
            g = m[group]
            if g["n"]:
                lines.insert(4 if group == "single" else 5, (
                    f"    {title:<13} {g['n']:4d} prompts   exact {_pct(g['exact_match'])}   "
                    f"any wrong sign {_pct(g['wrong_sign'])}"
                ))
    if result.get("failures"):
        lines.append(f"  failures      {result['failures']:4d} prompts raised (counted as not understood)")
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
    comps = result.get("component_confusion") or {}
    if comps:
        signs = ["-1", "0", "+1", "?"]
        lines += ["", "  component  expected   predicted  -1     0    +1     ?"]
        for name, rows in comps.items():
            for exp in signs[:3]:
                if exp in rows:
                    cells = "".join(f"{rows[exp].get(g, 0):6d}" for g in signs)
                    lines.append(f"  {name:<10} {exp:>8}            {cells}")
    if result["errors"]:
        lines += ["", "  errors:"]
        for e in result["errors"]:
            lines.append(
                f"    line {e['line']}: expected {e['expected']}, got {e['got']} "
                f"({e['confidence']:.2f}): {e['prompt']}"
            )
    return "\n".join(lines)
