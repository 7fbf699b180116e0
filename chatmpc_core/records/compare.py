"""``chatmpc compare``: records side by side, trial by trial, and two overlaid figures.

Per trial and record: θ at the start and end, whether it reached the goal, collisions, the
smallest distances, the steps, and each prompt with how it was understood (intent, marker,
reply, and whatever else the interpretation event carries, e.g. a clarification question).
``differs`` names what is not the same in all records; each prompt says whether all records
understood it the same way (``same``: the moment, intent, marker, command and any other
understanding field agree; the reply may still differ, since it states θ's change).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from chatmpc_core.records.loader import Record, RecordedPrompt

TRIAL_FIELDS = ("theta", "theta_final", "reached_goal", "collided", "collided_with", "min_distance",
                "min_path_distance", "min_clearance", "steps", "fallbacks", "ended_by", "complete")
# Interpretation fields that are bookkeeping, not understanding: never compared.
_NOT_UNDERSTANDING = {"t", "event", "trial", "step", "prompt", "theta_before", "theta_after",
                      "latency_ms", "confidence", "source", "replayed_from"}
UNDERSTANDING = ("intent", "marker", "understood", "command", "reply")


def _components(rec: Record) -> dict[str, str | None]:
    cfg = rec.config or {}
    return {k: (cfg.get(k) or {}).get("type") for k in ("plant", "controller", "extractor", "updater", "user")}


def _understood(p: RecordedPrompt) -> dict[str, Any]:
    i = p.interpretation or {}
    out: dict[str, Any] = {"text": p.text, "step": p.step, "source": p.source}
    if p.interpretation is None:
        out["interpreted"] = False
        return out
    for key in UNDERSTANDING:
        out[key] = i.get(key)
    # Fields other versions add (e.g. a clarification question, several components), where they
    # say something: an empty one (no question asked) is the same as a record without the field.
    for key, value in i.items():
        if key not in _NOT_UNDERSTANDING and key not in out and key != "error" and value not in (None, [], {}):
            out[key] = value
    if i.get("error"):
        out["error"] = i["error"]
    out["theta_after"] = i.get("theta_after")
    return out


def _norm(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 9)
    if isinstance(value, dict):
        return {k: _norm(v) for k, v in sorted(value.items())}
    if isinstance(value, list):
        return [_norm(v) for v in value]
    return value


def _prompt_key(p: dict, seen: dict) -> tuple:
    base = (p["text"], p["step"] is None)
    seen[base] = seen.get(base, 0) + 1
    return (*base, seen[base])


def compare(records: list[Record]) -> dict:
    """The comparison as a JSON-ready dict (what ``chatmpc compare --json`` prints)."""
    per_record = []
    for rec in records:
        trials = {int(t["index"]): t for t in rec.trials}
        prompts: dict[int, list[dict]] = {}
        for p in rec.prompts():
            prompts.setdefault(p.trial, []).append(_understood(p))
        per_record.append((trials, prompts))
    numbers = sorted({n for trials, prompts in per_record for n in (*trials, *prompts) if n >= 1})
    rows = []
    for n in numbers:
        entries = []
        for trials, prompts in per_record:
            t = trials.get(n)
            if t is None and n not in prompts:
                entries.append(None)
                continue
            # Only the fields the record has: older records lack some (e.g. ended_by).
            entry = {k: t[k] for k in TRIAL_FIELDS if k in t} if t else {"ran": False}
            entry["prompts"] = prompts.get(n, [])
            entries.append(entry)
        present = [e for e in entries if e is not None]
        differs = []
        if len(present) < len(entries):
            differs.append("ran")
        for key in TRIAL_FIELDS:
            if len({json.dumps(_norm(e[key]), sort_keys=True) for e in present if key in e}) > 1:
                differs.append(key)
        # Prompts: aligned by their text (and how often it was said so far in the trial).
        keyed = []
        for e in entries:
            seen: dict = {}
            keyed.append({_prompt_key(p, seen): p for p in (e or {}).get("prompts", [])})
        all_keys = list(dict.fromkeys(k for d in keyed for k in d))
        for k in all_keys:
            views = [d.get(k) for d in keyed]
            said = [v for v in views if v is not None]
            same_moment = len(said) == len(views) and len({v["step"] for v in said}) == 1
            # Understanding, not its consequences: the reply and θ after depend on θ before.
            ignore = ("step", "source", "theta_after", "reply", "same")
            sig = {json.dumps(_norm({f: v.get(f) for f in v if f not in ignore}), sort_keys=True)
                   for v in said}
            same = same_moment and len(sig) == 1
            for v in said:
                v["same"] = same
            if not same and "prompts" not in differs:
                differs.append("prompts")
        rows.append({"trial": n, "records": entries, "differs": differs})
    return {
        "records": [
            {"record": str(r.path), "name": r.name, "record_format": r.format, "complete": r.complete,
             "components": _components(r), "replayed_from": (r.summary or {}).get("replayed_from"),
             "notes": r.notes}
            for r in records
        ],
        "trials": rows,
    }


# --- text ------------------------------------------------------------------------------------------


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e-2 or abs(value) >= 1e3 else f"{value:.2f}"
    if isinstance(value, dict):
        return " ".join(f"{k} {_fmt(v)}" for k, v in value.items())
    if isinstance(value, list):
        return ", ".join(map(str, value)) or "-"
    return "-" if value is None else str(value)


def format_report(result: dict) -> str:
    lines = []
    for i, r in enumerate(result["records"], 1):
        c = r["components"]
        state = "complete" if r["complete"] else "INCOMPLETE"
        lines.append(f"[{i}] {r['record']}: {r['name']} ({c['controller']}, {c['extractor']}, "
                     f"{c['updater']}; user {c['user']}; format {r['record_format']}, {state})")
        for note in r["notes"]:
            lines.append(f"    note: {note}")
    for row in result["trials"]:
        mark = f"   differs: {', '.join(row['differs'])}" if row["differs"] else "   same in all"
        lines.append(f"\ntrial {row['trial']}{mark}")
        for i, e in enumerate(row["records"], 1):
            if e is None or e.get("ran") is False:
                lines.append(f"  [{i}] did not run")
                continue
            ended = e.get("ended_by")
            lines.append(
                f"  [{i}] θ {_fmt(e.get('theta'))} → {_fmt(e.get('theta_final'))}; goal {_fmt(e.get('reached_goal'))}; "
                f"collided {_fmt(e.get('collided'))}{' (' + _fmt(e.get('collided_with')) + ')' if e.get('collided') else ''}; "
                f"{_fmt(e.get('steps'))} steps; closest to the edge: {_fmt(e.get('min_clearance'))}"
                f"{'; ended by ' + ended if ended not in (None, 'goal') else ''}"
                f"{'' if e.get('complete', True) else '; INCOMPLETE'}"
            )
        keyed: dict = {}
        for i, e in enumerate(row["records"], 1):
            seen: dict = {}
            for p in (e or {}).get("prompts", []):
                keyed.setdefault(_prompt_key(p, seen), {})[i] = p
        for (text, before, _), views in keyed.items():
            any_view = next(iter(views.values()))
            when = "before the trial" if before else f"at step {any_view['step']}"
            same = all(v.get("same") for v in views.values()) and len(views) == len(row["records"])
            lines.append(f"  {'  ' if same else '≠ '}“{text}” ({when})")
            for i in range(1, len(row["records"]) + 1):
                v = views.get(i)
                if v is None:
                    lines.append(f"      [{i}] not said")
                elif v.get("interpreted") is False:
                    lines.append(f"      [{i}] not interpreted (the record ends first)")
                else:
                    head = v.get("command") or v.get("intent") or "not understood"
                    marker = " ".join(f"{k} {m:+d}" for k, m in (v.get("marker") or {}).items() if m)
                    at = "" if before else f" at step {v['step']}"
                    extra = "".join(f"; {k}: {_fmt(v[k])}" for k in v if k not in
                                    {*UNDERSTANDING, "text", "step", "source", "same", "theta_after",
                                     "interpreted"} and v[k] not in (None, [], {}, ""))
                    lines.append(f"      [{i}]{at} {head}{' [' + marker + ']' if marker else ''}: "
                                 f"{v.get('reply')}{extra}")
    return "\n".join(lines)


# --- figures ---------------------------------------------------------------------------------------


def draw(records: list[Record], out_dir: Path) -> list[Path]:
    """``out_dir/trajectories.png`` (one panel per trial, every record's path overlaid) and
    ``out_dir/theta.png`` (θ over the trials, every record overlaid)."""
    from chatmpc_core.records.figures import _pyplot

    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # The record's folder tells apart runs of one config (a replay has its source's name).
    labels = [f"[{i}] {r.path.name} ({r.name})" for i, r in enumerate(records, 1)]
    trials = sorted({n for r in records for n in r.trajectories})
    paths = []

    cols = min(3, max(1, len(trials)))
    rows = max(1, -(-len(trials) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.4 * rows + 0.6), squeeze=False)
    invert = bool(((records[0].config or {}).get("output") or {}).get("invert_y"))
    for ax, n in zip(axes.flat, trials):
        drawn = set()
        for j, rec in enumerate(records):
            env = (rec.config or {}).get("environment") or {}
            for o in env.get("obstacles", []):
                key = (o["name"], tuple(o["center"]), o["radius"])
                if key in drawn:
                    continue
                first = not drawn or j == 0
                drawn.add(key)
                style = (dict(color="0.3", fill=True, alpha=0.3) if first and o.get("recognized", True)
                         else dict(color=colors[j % len(colors)] if not first else "0.3", fill=False, ls="--"))
                ax.add_patch(plt.Circle(o["center"], o["radius"], **style))
                ax.annotate(o["name"], o["center"], ha="center", va="center", fontsize=7)
            if env.get("goal") is not None and j == 0:
                ax.plot(*env["goal"], "*", color="green", ms=11)
            traj = rec.trajectories.get(n)
            if traj is None or not len(traj):
                continue
            ax.plot(traj.column("px"), traj.column("py"), color=colors[j % len(colors)], lw=1.5,
                    alpha=0.85, ls="-" if j == 0 else ("--", ":", "-.")[(j - 1) % 3])
        ax.set_title(f"trial {n}", fontsize=10)
        ax.set_aspect("equal", adjustable="datalim")
        if invert:
            ax.invert_yaxis()
        ax.grid(alpha=0.3)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
    for ax in list(axes.flat)[len(trials):]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color=colors[j % len(colors)], ls="-" if j == 0 else ("--", ":", "-.")[(j - 1) % 3])
               for j in range(len(records))]
    fig.legend(handles, labels, loc="lower center", ncol=min(3, len(records)), fontsize=8, frameon=False)
    fig.suptitle("Trajectories by trial")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    path = out_dir / "trajectories.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    paths.append(path)

    names = list(dict.fromkeys(n for r in records for n in r.parameters))
    fig, axes = plt.subplots(len(names) or 1, 1, figsize=(7, 2.4 * max(1, len(names)) + 0.6),
                             squeeze=False, sharex=True)
    for ax, name in zip(axes.flat, names):
        for j, rec in enumerate(records):
            xs, ys = [], []
            for n in sorted(rec.trajectories):
                traj = rec.trajectories[n]
                col = f"theta_{name}"
                if col not in traj.columns or not len(traj):
                    continue
                values = traj.column(col)
                xs += [n - 1 + k / len(values) for k in range(len(values))] + [n]
                ys += values + [values[-1]]
                xs.append(float("nan"))
                ys.append(float("nan"))
            ax.step(xs, ys, where="post", color=colors[j % len(colors)], lw=1.5,
                    ls="-" if j == 0 else ("--", ":", "-.")[(j - 1) % 3], label=labels[j])
        for n in trials:
            ax.axvline(n - 1, color="0.6", lw=0.6, ls=":")
        ax.set_ylabel(f"θ_{name}")
        ax.grid(alpha=0.3)
    last = list(axes.flat)[-1]
    last.set_xticks([n - 0.5 for n in trials], [f"trial {n}" for n in trials])
    last.set_xlabel("control steps, each trial scaled to one unit")
    list(axes.flat)[0].legend(fontsize=8)
    fig.suptitle("θ during the trials")
    fig.tight_layout()
    path = out_dir / "theta.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    paths.append(path)
    return paths
