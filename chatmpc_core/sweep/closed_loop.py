"""Closed-loop runs: an experiment (plant, controller, extractor) run trial after trial with a
simulated user who watches it, until the user is satisfied or ``max_trials``.

A worker builds each experiment once (its controller compiled once) and every run assembles its
own experiment from those parts and its own user, updater and interpreter. The run goes through
:func:`chatmpc_core.runtime.session.run_session` like any other, into a record that keeps only what a
row needs.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from chatmpc_core.api.interfaces import ExplainingUser, ThetaUser, VectorisableUser
from chatmpc_core.sweep.components import CACHE, build_user_and_updater
from chatmpc_core.sweep.rows import bound_values, law_of, theorem2_bounds
from chatmpc_core.sweep.runs import LoopRow, Run, TrialOutcome


class InterpretationsRecord:
    """A run record (the :class:`chatmpc_core.records.writer.Record` protocol) that keeps only the
    markers of the interpretations, in order; trajectories and summaries are not kept."""

    def __init__(self) -> None:
        self.markers: list[dict] = []

    def event(self, kind: str, **data: Any) -> None:
        if kind == "interpretation":
            self.markers.append(data.get("marker") or {})

    def start_trajectory(self, trial: int, columns: list[str]) -> None: ...
    def row(self, values: list[Any]) -> None: ...
    def end_trajectory(self) -> None: ...
    def summary(self, data: dict) -> None: ...
    def close(self) -> None: ...


def base_experiment(path: Path, overrides: list[str], max_trials: int):
    """The experiment as a sweep runs it (``max_trials`` trials, θ carried from trial to trial),
    built once per worker process and combination."""
    from chatmpc_core.runtime.experiment import load_experiment

    key = (str(path), tuple(overrides), max_trials)
    if key not in CACHE.experiments:
        runtime = [f"runtime.trials={max_trials}", "runtime.reset_theta_each_trial=false"]
        CACHE.experiments[key] = load_experiment(path, [*overrides, *runtime], registry=CACHE.registry)
    return CACHE.experiments[key]


def run_closed_loop(run: Run, base_dir: Path) -> LoopRow:
    from chatmpc_core.runtime.experiment import Experiment
    from chatmpc_core.language.interpreter import Interpreter
    from chatmpc_core.runtime.session import run_session

    inputs = run.inputs
    base = base_experiment((base_dir / inputs.experiment).resolve(), inputs.set, inputs.max_trials)
    specs = tuple(replace(s, initial=inputs.theta0[s.name]) for s in base.context.parameters)
    context = replace(
        base.context, seed=inputs.seed, parameters=specs, extras={},
        base_dirs=tuple(dict.fromkeys((base_dir, *base.context.base_dirs))),
    )
    user, updater = build_user_and_updater(inputs, context)
    own = dict(base.raw.data.get("extractor") or {"type": base.config.extractor.type})
    extractor = base.extractor if inputs.extractor == own else CACHE.extractor(inputs.extractor, specs, base_dir)
    interpreter = Interpreter(extractor, updater, specs)
    experiment = Experiment(base.config, base.raw, base.registry, context, base.plant, base.controller,
                            extractor, updater, user, interpreter)
    record = InterpretationsRecord()
    trials = run_session(experiment, None, record=record)["trials"]
    sentences = sum(len(t["prompts"]) + len(t["prompts_during"]) for t in trials)
    names = [s.name for s in specs]
    simulated = isinstance(user, ExplainingUser)
    misunderstood = 0
    if simulated:
        meant = [m for _, m in user.log]
        misunderstood = sum(
            got != {nm: want.get(nm, 0) for nm in names} for got, want in zip(record.markers, meant)
        )
    row = LoopRow(
        key=run.key,
        inputs=inputs,
        prompts=int(user.prompts if simulated else sentences),
        sentences=sentences,
        trials=len(trials),
        converged=user.satisfied() if isinstance(user, ThetaUser) else None,
        theta_final=dict(interpreter.theta),
        misunderstood=int(misunderstood),
        collided=any(t["collided"] for t in trials),
        per_trial=[
            TrialOutcome(t["theta"], t["min_distance"], t["collided"], t["reached_goal"], t["steps"], t["fallbacks"])
            for t in trials
        ],
    )
    rule = user.batch_rule(user.params) if isinstance(user, VectorisableUser) else None
    if rule is not None and rule.assumption == 2:  # it decides from θ alone: Theorem 2 holds
        law = law_of(CACHE.entry("updater", inputs.updater["type"]).cls)
        row.bounds = bound_values(theorem2_bounds([run], names, law, rule.choose), 0)
    return row
