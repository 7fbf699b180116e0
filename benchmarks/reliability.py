"""Reliability campaign: hostile inputs against ChatMPC, with a count of clean outcomes.

    python benchmarks/reliability.py                  # every part, default sizes
    python benchmarks/reliability.py --configs 500 --seed 3
    python benchmarks/reliability.py --json
    python benchmarks/reliability.py --only prompts faults --llm-prompts 1000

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

* ``prompts``: seeded hostile prompts (very long, 50 kB, unicode/RTL/zero-width/control
  characters, NUL bytes, markup and script, SQL/shell/format strings, template injections,
  repeated words, contradictions, undo/reset spam, empty, unknown objects, ...) through each
  extractor's interpreter, θ accumulating. Clean: one answer with a reply, θ finite and within
  its bounds after it, strict JSON, the answer within the interpreter's time budget.
* ``faults``: faults injected in real runs (in-process): a controller that raises, returns NaN,
  a wrong-shaped input or a NaN solve time; the QP solver failing on 10 % of cbf_mpc's solves; an
  extractor that raises, names an unknown parameter, gives values outside {-1, 0, 1}, returns
  something else or hangs; the run's extractor talking to each broken LLM server. Clean: the run
  ends (under a timeout) with a complete strict-JSON record and an event for the fault.
* ``interrupts``: ``chatmpc run`` subprocesses sent SIGKILL/SIGINT/SIGTERM at random moments
  (record readable, summary strict JSON, ``complete`` only with figures); ``chatmpc sweep
  --workers 2`` killed at random moments and resumed (no orphan worker, the final rows equal an
  uninterrupted run's: none twice, none lost).

Each part is a function returning ``{"cases": n, "clean": k, ...}``; the script prints a table and
exits 1 when any case is not clean.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

# The parts, re-exported: tests and scripts use them as ``reliability.<name>``.
from reliability_common import CONFIGS, ROOT, Hang, _no_constant, time_limit  # noqa: E402, F401
from reliability_configs import classify, fuzz_configs, hostile_files, mutated_configs, validate_case  # noqa: E402, F401
from reliability_faults import FAULT_CASES, FAULT_RUN, _events, _fault_seen, _record_ok, injected_faults  # noqa: E402, F401
from reliability_interrupts import _alive, _children, _run_record_ok, interrupted_runs, interrupted_sweep  # noqa: E402, F401
from reliability_llm import (  # noqa: E402, F401
    EXTRACTOR_CONFIGS, LLM_BEHAVIOURS, broken_llm_servers, broken_server, hostile_prompts, hostile_prompts_for,
)

# --- the report -----------------------------------------------------------------------------------------


PARTS = ("configs", "files", "llm", "prompts", "faults", "interrupts")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", type=int, default=320, help="Mutated configs to validate.")
    ap.add_argument("--prompts", type=int, default=1010, help="Hostile prompts per extractor (regex, sbert_knn).")
    ap.add_argument("--llm-prompts", type=int, default=30,
                    help="Hostile prompts for fewshot_llm with SmolLM2 (slow on a CPU; 1000 takes about an hour).")
    ap.add_argument("--extractors", nargs="*", default=list(EXTRACTOR_CONFIGS), choices=list(EXTRACTOR_CONFIGS))
    ap.add_argument("--fault-repeats", type=int, default=1, help="Rounds of the injected-fault cases (other seeds).")
    ap.add_argument("--runs", type=int, default=21, help="chatmpc run subprocesses to interrupt.")
    ap.add_argument("--sweep-kills", type=int, default=4, help="Kills of the sweep before it may finish.")
    ap.add_argument("--sweep-draws", type=int, default=300, help="Draws per block of the interrupted sweep.")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", nargs="*", default=[], choices=PARTS, help="Run only these parts.")
    ap.add_argument("--skip", nargs="*", default=[], choices=PARTS)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    wanted = [p for p in PARTS if (not args.only or p in args.only) and p not in args.skip]
    report: dict[str, Any] = {}
    if "configs" in wanted:
        report["configs"] = fuzz_configs(args.configs, args.seed)
    if "files" in wanted:
        report["files"] = hostile_files()
    if "llm" in wanted:
        report["llm"] = broken_llm_servers()
    if "prompts" in wanted:
        for name in args.extractors:
            n = args.llm_prompts if name == "fewshot_llm" else args.prompts
            report[f"prompts:{name}"] = hostile_prompts(name, n, args.seed)
    if "faults" in wanted:
        report["faults"] = injected_faults(args.fault_repeats, args.seed)
    if "interrupts" in wanted:
        report["interrupts:run"] = interrupted_runs(args.runs, args.seed)
        report["interrupts:sweep"] = interrupted_sweep(args.sweep_kills, args.sweep_draws, args.seed)
    if args.json:
        print(json.dumps(report, indent=2, ensure_ascii=False))
    else:
        print(table(report))
    unclean = sum(part["cases"] - part["clean"] for part in report.values())
    return 1 if unclean else 0


def _detail(name: str, part: dict) -> str:
    if name == "configs":
        return (f"exit 0: {part['exit_0']}, exit 2 naming the place: {part['exit_2_located']}; "
                f"{part['seconds']} s")
    if name == "files":
        return f"contents leaked: {part['leaked']}"
    if name == "llm":
        return f"{', '.join(LLM_BEHAVIOURS)}; slowest answer {part['worst_s']} s"
    if name.startswith("prompts:"):
        return (f"latency p50 {part['p50_ms']} ms, p99 {part['p99_ms']} ms, max {part['max_ms']} ms "
                f"(budget {part['budget_ms']} ms); understood {part['understood']}, questions {part['questions']}, "
                f"over the length limit {part['refused_long']}; {part['seconds']} s")
    if name == "faults":
        return f"{len(FAULT_CASES)} kinds (controller, solver, extractor, LLM server); {part['seconds']} s"
    if name == "interrupts:run":
        by = ", ".join(f"{k} {v}" for k, v in part["by_signal"].items())
        return (f"clean by signal: {by}; finished before the signal: {part['finished_first']}, "
                f"stopped before the record began: {part['before_record']}; "
                f"moments in 0.1-{part.get('whole_run_s')} s (an uninterrupted run)")
    if name == "interrupts:sweep":
        return f"kills {part['kills']}, orphan workers {part['orphans']}, rows {part['rows']}"
    return ""


def table(report: dict) -> str:
    """The campaign's figures: one line per part, then what was not clean."""
    rows = [("part", "cases", "clean", "details")]
    rows += [(name, str(p["cases"]), str(p["clean"]), _detail(name, p)) for name, p in report.items()]
    width = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = [f"{r[0]:<{width[0]}}  {r[1]:>{width[1]}}  {r[2]:>{width[2]}}  {r[3]}" for r in rows]
    lines.insert(1, "-" * (sum(width) + 4 + 40))
    total = sum(p["cases"] for p in report.values()), sum(p["clean"] for p in report.values())
    lines.append(f"{'all':<{width[0]}}  {total[0]:>{width[1]}}  {total[1]:>{width[2]}}")
    for name, p in report.items():
        for e in (p.get("unclean") if isinstance(p.get("unclean"), list) else p.get("examples", []))[:10]:
            lines.append(f"NOT CLEAN {name}: {json.dumps(e, ensure_ascii=True)[:300]}")
        if name == "configs" and p["unclean"]:
            lines.append(f"NOT CLEAN configs: {p['unclean']}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
