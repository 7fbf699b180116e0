"""Read run records back: :func:`load_record` gives one typed :class:`Record`, :func:`to_frames`
turns one or many into pandas data frames (trials, steps, prompts, events) for notebooks.

The format is documented in docs/record.md. Records of every format up to
:data:`chatmpc_core.records.writer.RECORD_FORMAT` load; a newer format or a broken file raises
:class:`RecordError` naming the file (and line), which the CLI reports with exit code 2.
An interrupted run's record loads as far as it goes; :attr:`Record.notes` says what is missing.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import yaml

from chatmpc_core.api.errors import ConfigError, Problem
from chatmpc_core.records.writer import RECORD_FORMAT


class RecordError(ConfigError):
    """A folder that is not a record, a file of it that cannot be read, or a format this
    version does not know."""


@dataclass(frozen=True)
class Trajectory:
    """One trial's ``trajectories/trial_NN.csv``: numbers as floats, empty cells as None."""

    trial: int
    columns: list[str]
    rows: list[list[Any]]

    def column(self, name: str) -> list[Any]:
        i = self.columns.index(name)
        return [row[i] for row in self.rows]

    def __len__(self) -> int:
        return len(self.rows)


@dataclass(frozen=True)
class RecordedPrompt:
    """Something the user said, when, and how it was understood."""

    text: str
    trial: int
    step: int | None
    """The control step of ``trial`` at which it was said; None: before the trial started."""
    time: float | None
    """Simulated time in the trial (s) when said during it, if known."""
    source: str | None
    """Who said it: the event's ``source`` if recorded, else the config's user type."""
    interpretation: dict | None
    """The ``interpretation`` event; None when the record ends before it was interpreted."""
    replayed_from: dict | None = None
    """For a replayed prompt: ``{record, trial, step}`` of the record it came from."""
    attempt: int = 0
    """Which run of ``trial`` it was said in: 0, or n after the trial was restarted n times."""

    @property
    def before_trial(self) -> bool:
        return self.step is None


@dataclass
class Record:
    """A run folder as written by :class:`chatmpc_core.records.writer.RunRecord` (any format)."""

    path: Path
    format: int
    config: dict | None
    versions: dict
    summary: dict | None
    events: list[dict]
    trajectories: dict[int, Trajectory] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    """What is missing or cut off (an interrupted run), in words."""

    @property
    def name(self) -> str:
        for source in (self.summary, self.config):
            if source and source.get("name"):
                return str(source["name"])
        return self.path.name

    @property
    def complete(self) -> bool:
        return bool(self.summary and self.summary.get("complete"))

    @property
    def truncated(self) -> bool:
        """The run did not finish (interrupted, killed) or its files were cut off."""
        return not self.complete

    @property
    def dt(self) -> float | None:
        plant = (self.config or {}).get("plant") or {}
        return plant.get("dt")

    @property
    def user_type(self) -> str | None:
        user = (self.config or {}).get("user") or {}
        return user.get("type")

    @property
    def parameters(self) -> list[str]:
        if self.summary and self.summary.get("parameters"):
            return [p["name"] for p in self.summary["parameters"]]
        for e in self.events:
            if e.get("event") == "trial_start" and isinstance(e.get("theta"), dict):
                return list(e["theta"])
        return []

    @property
    def started_trials(self) -> list[int]:
        """The trials that started, in order (a trial with a ``trial_start`` event)."""
        return [int(e["trial"]) for e in self.events if e.get("event") == "trial_start"]

    @property
    def trials(self) -> list[dict]:
        """Each started trial's summary entry (see docs/record.md); a trial the record ends
        inside gets what is known: ``index``, ``theta``, ``steps`` and ``complete: false``."""
        done: dict[int, dict] = {}
        for t in (self.summary or {}).get("trials", []):
            done[int(t["index"])] = t
        for e in self.events:
            if e.get("event") == "trial_end" and int(e["index"]) not in done:
                done[int(e["index"])] = {k: v for k, v in e.items() if k not in ("t", "event")}
        out = []
        for e in self.events:
            if e.get("event") != "trial_start":
                continue
            n = int(e["trial"])
            if n in done:
                out.append(done[n])
            else:
                traj = self.trajectories.get(n)
                out.append({
                    "index": n, "theta": e.get("theta"), "steps": len(traj) if traj else 0,
                    "prompts": [p.text for p in self.prompts() if p.trial == n and p.before_trial],
                    "prompts_during": [p.text for p in self.prompts() if p.trial == n and not p.before_trial],
                    "complete": False,
                })
        return out

    @property
    def restarts(self) -> list[dict]:
        """``{trial, attempt, step}`` for each time a trial was abandoned and run again."""
        out, seen = [], {}
        for e in self.events:
            if e.get("event") == "trial_start":
                seen[int(e["trial"])] = seen.get(int(e["trial"]), -1) + 1
            elif e.get("event") == "trial_restart":
                n = int(e["trial"])
                out.append({"trial": n, "attempt": seen.get(n, 0), "step": e.get("step")})
        return out

    @property
    def endings(self) -> list[dict]:
        """``{trial, step, by}`` for each trial a person ended early: ``by`` is ``user`` (next
        trial) or ``stop`` (the run stopped)."""
        return [{"trial": int(t["index"]), "step": t.get("steps"), "by": t["ended_by"]}
                for t in self.trials if t.get("ended_by") in ("user", "stop")]

    def prompts(self) -> list[RecordedPrompt]:
        """Every prompt in the order it was said, with the moment and its interpretation.

        A prompt said during a trial has a ``prompt`` event (its step) and later an
        ``interpretation`` event (the step its update applied at); a prompt before a trial has
        only the ``interpretation`` event (format 1) or a ``prompt`` event with no step. The
        interpreter answers in order, so a queue pairs them."""
        default_source = self.user_type
        out: list[RecordedPrompt] = []
        waiting: list[int] = []  # indices into out of prompts not yet interpreted
        attempts: dict[int, int] = {}
        running: int | None = None
        for e in self.events:
            kind = e.get("event")
            if kind == "trial_start":
                running = int(e["trial"])
                attempts[running] = attempts.get(running, -1) + 1
                continue
            if kind in ("trial_end", "trial_restart"):
                running = None
                continue
            trial = int(e.get("trial") or 0)
            attempt = attempts.get(trial, 0) if running == trial and e.get("step") is not None else 0
            if kind == "prompt":
                text = str(e.get("prompt", e.get("text", "")))
                out.append(RecordedPrompt(
                    text, trial, e.get("step"), e.get("time"),
                    _source(e, default_source), None, e.get("replayed_from"), attempt,
                ))
                waiting.append(len(out) - 1)
            elif kind == "interpretation":
                text = str(e.get("prompt", ""))
                if waiting and out[waiting[0]].text == text:
                    i = waiting.pop(0)
                    p = out[i]
                    out[i] = RecordedPrompt(
                        p.text, p.trial, p.step, p.time, p.source, e,
                        p.replayed_from or e.get("replayed_from"), p.attempt,
                    )
                else:
                    out.append(RecordedPrompt(
                        text, trial, e.get("step"), None,
                        _source(e, default_source), e, e.get("replayed_from"), attempt,
                    ))
        return out


def _source(event: dict, default: str | None) -> str | None:
    """Who said it: the event's ``source``; ``"user"`` (the runtime's word for the config's
    user) and no source mean the config's user type."""
    source = event.get("source")
    return default if source in (None, "user") else source


# --- loading ---------------------------------------------------------------------------------------


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RecordError(Problem(f"cannot read ({exc.strerror})", file=str(path))) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        line = getattr(exc, "lineno", None)
        raise RecordError(Problem(f"not valid JSON ({getattr(exc, 'msg', exc)})", str(path), line)) from None


def _read_events(path: Path, notes: list[str]) -> list[dict]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RecordError(Problem(f"cannot read ({exc.strerror})", file=str(path))) from None
    except UnicodeDecodeError:
        raise RecordError(Problem("not UTF-8 text", file=str(path))) from None
    lines = text.split("\n")
    last = max((i for i, line in enumerate(lines) if line.strip()), default=-1)
    events = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            if i == last:
                notes.append(f"{path}: line {i + 1} is cut off (the run stopped while writing it); "
                             f"read the {len(events)} events before it")
                break
            raise RecordError(Problem(f"not valid JSON ({exc.msg})", str(path), i + 1)) from None
        if not isinstance(row, dict) or not isinstance(row.get("event"), str):
            raise RecordError(Problem("not an event (a JSON object with an 'event' field)", str(path), i + 1))
        events.append(row)
    return events


def _cell(text: str) -> Any:
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text


def _read_trajectory(path: Path, trial: int, notes: list[str]) -> Trajectory | None:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RecordError(Problem(f"cannot read as CSV ({exc})", file=str(path))) from None
    if not rows:
        return None
    columns, body = rows[0], rows[1:]
    good = [r for r in body if len(r) == len(columns)]
    if len(good) < len(body):
        notes.append(f"{path}: {len(body) - len(good)} row(s) cut off")
    return Trajectory(trial, columns, [[_cell(c) for c in r] for r in good])


def load_record(path: str | Path) -> Record:
    """Read a record folder. Raises :class:`RecordError` for a folder that is not a record,
    a broken file (named, with its line) or a format newer than :data:`RECORD_FORMAT`."""
    root = Path(path)
    if not root.is_dir():
        raise RecordError(Problem("not a record folder (no such directory)", file=str(root)))
    events_file, summary_file = root / "events.jsonl", root / "summary.json"
    if not events_file.exists() and not summary_file.exists():
        raise RecordError(Problem("not a record folder (it has neither events.jsonl nor summary.json)",
                                  file=str(root)))
    notes: list[str] = []
    versions = _read_json(root / "versions.json") if (root / "versions.json").exists() else {}
    summary = _read_json(summary_file) if summary_file.exists() else None
    for name, data in (("versions.json", versions), ("summary.json", summary)):
        if data is not None and not isinstance(data, dict):
            raise RecordError(Problem("must be a JSON object", file=str(root / name)))
    fmt = 1
    for name, data in (("versions.json", versions), ("summary.json", summary)):
        if data and "record_format" in data:
            value = data["record_format"]
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise RecordError(Problem(f"record_format must be a positive integer, not {value!r}",
                                          file=str(root / name), field="record_format"))
            if value > RECORD_FORMAT:
                raise RecordError(Problem(
                    f"record format {value} is newer than this chatmpc reads (formats 1 to "
                    f"{RECORD_FORMAT}); upgrade chatmpc to read it", file=str(root / name),
                    field="record_format"))
            fmt = max(fmt, value)
    config = None
    if (root / "config.yaml").exists():
        try:
            config = yaml.safe_load((root / "config.yaml").read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise RecordError(Problem(f"cannot read as YAML ({exc})", file=str(root / "config.yaml"))) from None
        if not isinstance(config, dict):
            raise RecordError(Problem("must be a mapping of fields", file=str(root / "config.yaml")))
    else:
        notes.append(f"{root}: no config.yaml")
    events = _read_events(events_file, notes) if events_file.exists() else []
    if summary is None:
        notes.append(f"{root}: no summary.json (the run stopped before its first trial ended)")
    elif not summary.get("complete"):
        notes.append(f"{summary_file}: complete is false (the run was interrupted or is still running)")
    trajectories = {}
    for csv_path in sorted((root / "trajectories").glob("trial_*.csv")):
        try:
            trial = int(csv_path.stem.split("_", 1)[1])
        except ValueError:
            continue
        traj = _read_trajectory(csv_path, trial, notes)
        if traj is not None:
            trajectories[trial] = traj
    return Record(root, fmt, config, versions, summary, events, trajectories, notes)


# --- data frames -----------------------------------------------------------------------------------


def to_frames(records: Iterable[str | Path | Record] | str | Path | Record) -> dict[str, Any]:
    """Data frames of one or many records, each with a ``record`` column (the folder):

    * ``trials``: one row per trial (the summary's fields; nested ones flattened with dots,
      e.g. ``theta.vase``, ``min_clearance.toy``, ``solve_time_ms.median``);
    * ``steps``: every trajectory row (``step``, ``time``, ``x0``…, ``px``, ``py``, ``u0``…,
      ``theta_<name>``, ``solve_time_ms``, ``fallback``) with ``trial``;
    * ``prompts``: one row per prompt: ``trial``, ``step`` (NaN = before the trial), ``time``,
      ``source``, ``text``, ``intent``, ``understood``, ``reply``, ``marker.<name>``…;
    * ``events``: every event, flattened the same way.

    Needs pandas (``pip install 'chatmpc[analysis]'``)."""
    try:
        import pandas as pd
    except ImportError as exc:
        raise ImportError("to_frames needs pandas: pip install 'chatmpc[analysis]'") from exc

    if isinstance(records, (str, Path, Record)):
        records = [records]
    loaded = [r if isinstance(r, Record) else load_record(r) for r in records]
    trials, steps, prompts, events = [], [], [], []
    for rec in loaded:
        key = str(rec.path)
        for t in rec.trials:
            trials.append({"record": key, "name": rec.name, "trial": t["index"], **t})
        for n, traj in sorted(rec.trajectories.items()):
            frame = pd.DataFrame(traj.rows, columns=traj.columns)
            frame.insert(0, "trial", n)
            frame.insert(0, "record", key)
            steps.append(frame)
        for p in rec.prompts():
            i = p.interpretation or {}
            prompts.append({
                "record": key, "trial": p.trial, "step": p.step, "time": p.time, "source": p.source,
                "text": p.text, "intent": i.get("intent"), "understood": i.get("understood"),
                "command": i.get("command"), "reply": i.get("reply"), "marker": i.get("marker") or {},
                "theta_after": i.get("theta_after") or {},
            })
        for e in rec.events:
            events.append({"record": key, **e})
    frames = {
        "trials": pd.json_normalize(trials) if trials else pd.DataFrame(columns=["record", "name", "trial"]),
        "steps": pd.concat(steps, ignore_index=True) if steps else pd.DataFrame(columns=["record", "trial"]),
        "prompts": pd.json_normalize(prompts) if prompts else pd.DataFrame(columns=["record", "trial", "text"]),
        "events": pd.json_normalize(events) if events else pd.DataFrame(columns=["record", "t", "event"]),
    }
    if len(frames["trials"]):
        frames["trials"] = frames["trials"].drop(columns=["index"], errors="ignore")
    return frames
