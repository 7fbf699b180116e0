"""``chatmpc replay``: say a recorded user's prompts again, at the moments they were said, to the
recorded setup or another one.

The recorded user (scripted, console, simulated, a served session) is replaced by the ``replay``
user (plugins/users/replay.py) built from the record's prompts. The new record says where each
prompt came from: its ``prompt`` and ``interpretation`` events carry ``source: "replay"`` and
``replayed_from: {record, trial, step, source}``; versions.json and summary.json name the record
replayed (``replayed_from``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

from chatmpc_core.config.loading import apply_overrides, load_raw, validate_top
from chatmpc_core.api.capabilities import ReplayingUser
from chatmpc_core.api.errors import ConfigError, Problem
from chatmpc_core.runtime.experiment import Experiment, build
from chatmpc_core.records.writer import RunRecord
from chatmpc_core.records.loader import Record, RecordError, load_record


@dataclass
class ReplayPlan:
    record: Record
    experiment: Experiment
    prompts: int
    trials: int
    at: str
    meta: dict
    messages: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        from chatmpc_core.runtime.control import RunControl

        self.control = RunControl()
        """The run's control; the replay user drives it (restarts, early ends, stop)."""
        self.experiment.user.control = self.control

    def record_for(self, out_dir: str | Path) -> "ReplayRecord":
        """The replay's record in ``out_dir``, naming its config files and the record replayed."""
        from chatmpc_core.runtime.session import plugin_distributions

        exp = self.experiment
        meta = {"config_files": [str(f) for f in exp.raw.files], **self.meta}
        return ReplayRecord(Path(out_dir), exp.raw.data, plugin_distributions(exp), meta,
                            user=exp.user, trials=exp.config.runtime.trials)

    def run(self, out_dir: str | Path, *, listener=None, progress=None, figures: bool = True) -> dict:
        """Run the replay into ``out_dir`` with :func:`chatmpc_core.runtime.session.run_session`."""
        from chatmpc_core.runtime.session import run_session

        return run_session(self.experiment, out_dir, control=self.control, listener=listener,
                           progress=progress, figures=figures, record=self.record_for(out_dir))


def _script(rec: Record, at: str) -> list[dict]:
    out = []
    for p in rec.prompts():
        if p.trial < 1:
            continue
        time = p.time
        if time is None and p.step is not None and rec.dt:
            time = round(p.step * float(rec.dt), 9)
        entry = {"text": p.text, "trial": p.trial}
        if p.attempt:
            entry["attempt"] = p.attempt
        if p.step is not None or p.time is not None:
            if at == "step":
                entry["step"] = p.step
            else:
                entry["time"] = time
        entry["replayed_from"] = {"record": str(rec.path), "trial": p.trial, "step": p.step,
                                  "source": p.source}
        out.append(entry)
    return out


def prepare(record: str | Path, config: str | Path | None = None,
            overrides: list[str] | None = None, registry=None) -> ReplayPlan:
    """Load ``record``, build the experiment that replays it (against ``config`` if given, else
    the record's own config.yaml) with ``overrides`` applied last."""
    rec = load_record(record)
    messages = []
    if config is None:
        cfg_file = rec.path / "config.yaml"
        if rec.config is None:
            raise RecordError(Problem("no config.yaml to replay against; give --config", file=str(rec.path)))
        raw = load_raw(cfg_file)
        # Relative paths in the recorded config (intents files, ...) were relative to the
        # config files it was composed from: look there after the record's folder.
        extra = [Path(f) for f in rec.versions.get("config_files", []) if isinstance(f, str)]
        raw.files = [raw.files[0], *[f for f in extra if f.parent.is_dir()]]
    else:
        raw = load_raw(config)
    started = rec.started_trials
    trials = max(started, default=0)
    prompts = rec.prompts()
    if rec.truncated:
        ended = rec.notes[0] if rec.notes else "it did not finish"
        messages.append(
            f"{rec.path} did not finish ({ended}); replaying as far as it goes: "
            f"{trials} trial(s) and the {len(prompts)} prompt(s) recorded")
    rec_dt = rec.dt
    plant = raw.data.get("plant") or {}
    at = "step"
    if rec_dt is not None and plant.get("dt") is not None and float(plant["dt"]) != float(rec_dt):
        at = "time"
        messages.append(f"Δt differs ({rec_dt} s recorded, {plant['dt']} s now): prompts said during "
                        "trials are placed at their recorded time")
    script = _script(rec, at)
    actions = [{"trial": r["trial"], "attempt": r["attempt"], "step": r["step"], "action": "restart"}
               for r in rec.restarts if r.get("step") is not None]
    actions += [{"trial": e["trial"], "attempt": sum(r["trial"] == e["trial"] for r in rec.restarts),
                 "step": e["step"], "action": "next_trial" if e["by"] == "user" else "stop"}
                for e in rec.endings if e.get("step") is not None]
    if at == "time":
        scale = float(rec_dt) / float(plant["dt"])
        actions = [{**a, "step": int(round(a["step"] * scale))} for a in actions]
    data = copy.deepcopy(raw.data)
    runtime = dict(data.get("runtime") or {})
    runtime["realtime"] = False
    wanted = max([trials, *[p["trial"] for p in script]], default=1)
    runtime["trials"] = max(wanted, 1)
    data["runtime"] = runtime
    data["user"] = {"type": "replay", "record": str(rec.path), "trials": trials, "at": at,
                    "prompts": script, "actions": actions}
    raw.data = data
    raw = apply_overrides(raw, list(overrides or []))
    try:
        exp = build(validate_top(raw), raw, registry)
    except ConfigError as exc:
        if config is None:
            exc.problems.append(Problem(
                "replaying against the recorded config.yaml; give --config CONFIG.yaml to use "
                "another (a format 1 record does not say where its config's relative paths pointed)"
                if rec.format < 2 else "replaying against the recorded config.yaml; give --config "
                "CONFIG.yaml to use another"))
        raise
    meta = {
        "replayed_from": {
            "record": str(rec.path),
            "record_format": rec.format,
            "complete": rec.complete,
            "config": str(config) if config is not None else "recorded",
            "overrides": list(overrides or []),
            "prompts": len(script),
            "trials": trials,
        }
    }
    return ReplayPlan(rec, exp, len(script), trials, at, meta, messages)


class ReplayRecord(RunRecord):
    """A run record whose prompt and interpretation events say which recorded prompt they
    replay, and which notes the prompts a shorter trial did not reach. ``trials`` is the
    number of trials the replay runs at most (runtime.trials)."""

    def __init__(self, *args, user=None, trials: int = 0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.user = user
        self.trials = trials

    def event(self, kind: str, **data) -> None:
        replaying = isinstance(self.user, ReplayingUser)
        if replaying and kind in ("prompt", "interpretation"):
            origin = self.user.claim(kind, data.get("prompt"))
            if origin is not None:
                data = {**data, "source": "replay", "replayed_from": origin}
        super().event(kind, **data)
        if kind == "trial_end" and replaying:
            trial = int(data.get("index", 0))
            last = trial >= self.trials
            for moved in self.user.missed(trial, last):
                super().event("replay_moved", **moved)
