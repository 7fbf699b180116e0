"""One served session at a time: an experiment run in real time on its own thread.

Switching configs stops the current run (its record is completed, figures included) and starts
a new one in a new record folder; the page's clients are told to reload their state.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import yaml

from chatmpc_core.runtime.chat import NO_USER
from chatmpc_core.api.errors import ConfigError
from chatmpc_core.api.capabilities import KinematicModelPlant
from chatmpc_core.language.intents import IntentSpec
from chatmpc_core.serve.hub import Hub

DEFAULT_TRIALS = 100


def sibling_configs(config: Path) -> list[dict]:
    """Experiment configs in the same folder as ``config`` (base files left out)."""
    out = []
    for path in sorted(config.parent.glob("*.yaml")):
        if path.stem.endswith("_base"):
            continue
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError):
            continue
        if isinstance(data, dict) and "name" in data and ("extends" in data or "plant" in data):
            out.append({"id": path.stem, "name": str(data["name"])})
    if not any(c["id"] == config.stem for c in out):
        out.insert(0, {"id": config.stem, "name": config.stem})
    return out


def example_sentences(exp) -> list[str]:
    """The first example sentence of each intent the extractor declares it answers."""
    return [i.examples[0] for i in exp.extractor.intents if isinstance(i, IntentSpec) and i.examples]


def scene_of(exp, config: Path) -> dict:
    env = exp.environment
    cfg = exp.config
    x0 = exp.plant.reset()
    start = [float(v) for v in exp.plant.position(x0)]
    return {
        "name": cfg.name,
        "config": config.stem,
        "dt": float(exp.plant.dt),
        "max_steps": cfg.runtime.max_steps,
        "trials": cfg.runtime.trials,
        "invert_y": bool(cfg.output.invert_y),
        "goal": [float(v) for v in env.goal],
        "goal_tolerance": float(env.goal_tolerance),
        "start": start,
        "obstacles": [
            {"name": o.name, "center": [float(c) for c in o.center], "radius": float(o.radius),
             "recognized": bool(o.recognized)}
            for o in env.obstacles
        ],
        "parameters": [
            {"name": s.name, "initial": s.initial,
             "lower": s.lower if s.lower is not None and abs(s.lower) < 1e300 else None,
             "upper": s.upper if s.upper is not None and abs(s.upper) < 1e300 else None}
            for s in exp.context.parameters
        ],
        "plant": cfg.plant.type,
        "car": isinstance(exp.plant, KinematicModelPlant),  # drawn as a car (bicycle, highway-env)
        "controller": cfg.controller.type,
        "extractor": cfg.extractor.type,
    }


def _can_predict_plan(config: Path, sets: list[str]) -> bool:
    """Whether the config's controller has a ``predict_plan`` switch (MPPI does; it costs a little)."""
    from chatmpc_core.config.loading import load_config
    from chatmpc_core.config.registry import load_registry

    cfg, _ = load_config(config, sets)
    try:
        cls = load_registry().get("controller", cfg.controller.type).cls
    except KeyError:
        return False  # the build reports the unknown type
    return "predict_plan" in cls.Params.model_fields


class SessionManager:
    """Loads a config, runs it with ``run_session`` on a thread, stops it, switches it."""

    def __init__(self, config: Path, overrides: list[str], out: Path | None, hub: Hub,
                 load=None) -> None:
        self.config = Path(config)
        self.folder = self.config.parent
        self.overrides = list(overrides)
        self.out = Path(out) if out else None
        self.hub = hub
        self._load = load
        self.control = None
        self.thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.records: list[Path] = []
        self._lock = threading.Lock()
        self.configs = sibling_configs(self.config)

    def _sets(self, config: Path) -> list[str]:
        # The person at the page is the user: the config's own (scripted, simulated) user is
        # replaced by one who says nothing by itself.
        sets = [NO_USER, *self.overrides]
        if not any(s.startswith("runtime.realtime=") for s in sets):
            sets.append("runtime.realtime=true")
        if not any(s.startswith("runtime.trials=") for s in sets):
            sets.append(f"runtime.trials={DEFAULT_TRIALS}")
        if not any(s.startswith("controller.predict_plan=") for s in sets) and _can_predict_plan(config, sets):
            sets.append("controller.predict_plan=true")  # the page draws the plan
        return sets

    def _out_dir(self, name: str) -> Path:
        if self.out is not None:
            return self.out if not self.records else self.out.with_name(f"{self.out.name}-{len(self.records) + 1}")
        return Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"

    def start(self, config: Path | None = None) -> Path:
        """Load ``config`` (default: the current one) and start its run, held before trial 1."""
        from chatmpc_core.runtime.experiment import load_experiment
        from chatmpc_core.runtime.control import RunControl
        from chatmpc_core.runtime.session import run_session

        with self._lock:
            config = Path(config) if config else self.config
            load = self._load or load_experiment
            exp = load(config, self._sets(config))
            self.config = config
            out = self._out_dir(exp.config.name)
            while out.exists() and any(out.iterdir()) and out in self.records:
                out = out.with_name(out.name + "-new")
            self.records.append(out)
            control = RunControl(hold_between_trials=True)
            examples = example_sentences(exp)
            scene = {**scene_of(exp, config), "examples": examples}
            self.hub.reset(scene, str(out), exp.interpreter.theta, examples)
            self.control = control

            def target():
                try:
                    run_session(exp, out, control=control, listener=self.hub, figures=True)
                except BaseException as exc:  # reported on the page; the server keeps serving
                    self.error = exc
                    self.hub.set_state("failed", message=f"{type(exc).__name__}: {exc}")

            self.thread = threading.Thread(target=target, name="chatmpc-session", daemon=True)
            self.thread.start()
            return out

    def stop(self, timeout: float = 120.0) -> None:
        """Stop the run and wait until its record is complete."""
        with self._lock:
            if self.control is not None:
                self.control.stop()
            if self.thread is not None:
                self.thread.join(timeout)

    def switch(self, config_id: str) -> Path:
        ids = {c["id"] for c in self.configs}
        if config_id not in ids:
            raise ConfigError(f"unknown config {config_id!r}; choose one of {', '.join(sorted(ids))}")
        path = self.folder / f"{config_id}.yaml"
        self.stop()
        return self.start(path)

    def status(self) -> dict:
        """The control's status: paused, speed, trial, step, state."""
        control = self.control
        if control is None:
            return {}
        return {k: getattr(control, k) for k in ("paused", "speed", "trial", "step", "state")}
