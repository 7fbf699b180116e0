"""The two time scales: the control loop every Δt, the interpreter on its own thread.

Prompts go through a queue to a worker thread; the control loop never calls the extractor. A θ
update applies at the next control step after it is ready. In simulated time (the default) the
plant does not move while the computer thinks, so for reproducibility an update computed from a
prompt said at step k applies at step k+1 exactly; with ``runtime.realtime`` the loop is paced at
one step per Δt (divided by the speed factor of a :class:`RunControl`) of wall time and never
waits: the update applies at the first step after the worker finishes, however many steps that
takes.

A :class:`RunControl` steers a run from other threads (pause, speed, next or restart trial, stop,
prompts said now); a :class:`RunListener` watches it (every step's :class:`StepFrame`, every
interpretation and record event); both live in :mod:`chatmpc_core.runtime.control` and are importable
from here. Trial accounting and the trajectory columns are in :mod:`chatmpc_core.runtime.trials`. Every controller output is checked (finite, the plant's
``input_dim``): a fault applies ``Plant.safe_input`` for that step, is recorded as a
``controller_fault`` and counted in the fallbacks; :data:`MAX_CONTROLLER_FAULTS` in a row end the
trial with an ``error`` event, as does a plant state that is not finite.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from chatmpc_core.runtime.control import RunControl, RunListener, StepFrame
from chatmpc_core.runtime.experiment import Experiment
from chatmpc_core.api.interfaces import Action, Observation
from chatmpc_core.language.interpreter import Interpretation
from chatmpc_core.records.writer import RECORD_FORMAT, Record
from chatmpc_core.runtime.worker import InterpreterWorker, WorkerFault
from chatmpc_core.runtime.frames import FrameTap
from chatmpc_core.runtime.trials import _describe, _finite, _plan_points
from chatmpc_core.runtime.trials import ObstacleField, TrajectorySchema, TrialStats, obstacle_dicts

__all__ = ["InterpreterWorker", "MAX_CONTROLLER_FAULTS", "RunControl", "RunListener", "Runner",
           "StepFrame", "TrialStats"]

MAX_CONTROLLER_FAULTS = 3
"""Consecutive controller faults (raise, non-finite or wrong-shaped u) that end a trial."""
SUMMARY_EVERY_S = 1.0
"""The summary is rewritten at least this often (wall time) while a trial runs."""


# --- the run ----------------------------------------------------------------------------------


@dataclass
class _Trial:
    """The loop's state for one trial."""

    stats: TrialStats
    x: np.ndarray
    theta: dict[str, float]
    schema: TrajectorySchema
    pending: list[int] = field(default_factory=list)
    faults: int = 0
    at_goal: bool = False
    ended_by: str | None = None
    last_frame: float | None = None
    deadline: float = 0.0


class Runner:
    def __init__(
        self,
        experiment: Experiment,
        record: Record,
        *,
        control: RunControl | None = None,
        listener: RunListener | None = None,
        progress: Callable[[int, int, int], None] | None = None,
    ) -> None:
        self.exp = experiment
        self.record = record
        self.control = control or RunControl()
        self.listener = listener or RunListener()
        self.watched = listener is not None
        self.progress = progress
        self.trials: list[TrialStats] = []
        self.theta_history: list[dict] = [dict(experiment.interpreter.theta)]
        self.errors: list[dict] = []
        self.worker = InterpreterWorker(experiment.interpreter.interpret)
        self.field = ObstacleField(experiment.environment.obstacles)
        self._interrupted = False
        self._listener_failed: set[str] = set()
        self._summary_at = 0.0
        self.frames = FrameTap(experiment.plant, experiment.config.output, self.listener.frames_hz
                               if self.watched else 0, record, lambda e: self._event("render_error", error=e))

    # --- the run -------------------------------------------------------------------------------

    def run(self, *, final: bool = True) -> dict:
        """Run every trial; return the summary. ``final``: write it with ``complete: true``
        (a session that draws figures afterwards passes False and completes it itself)."""
        rt, exp, control = self.exp.config.runtime, self.exp, self.control
        try:
            trial = 1
            while trial <= rt.trials and not control.stopping:
                if rt.reset_theta_each_trial and trial > 1:
                    exp.interpreter.reset()
                    self._event("theta_reset", trial=trial, theta=exp.interpreter.theta)
                exp.user.set_theta(exp.interpreter.theta)
                prompts = list(exp.user.before_trial(trial))
                self._between(trial, prompts, [(p, None) for p in prompts])
                if not exp.user.wants_more(trial):
                    break
                if not control._hold(lambda said: self._between(trial, prompts, said, True)):
                    break
                self._between(trial, prompts, control._take_said(), True)
                while self._episode(trial, prompts) == "restart":
                    pass
                trial += 1
            control._enter("finished")
            summary = self.summary(complete=True)
            self.record.summary(summary if final else self.summary(complete=False))
            if final:
                self._notify(self.listener.on_run_end, summary)
            return summary
        except KeyboardInterrupt:
            self._interrupted = True
            self._event("interrupted")
            self._write_summary(complete=False)
            raise
        except Exception as exc:
            self._event("error", trial=control.trial, step=control.step, error=_describe(exc))
            self._write_summary(complete=False)
            raise
        finally:
            control._enter("finished")
            self.worker.close()
            self.record.close()

    def _between(self, trial: int, prompts: list[str], said: list[tuple[str, str | None]],
                 record: bool = False) -> None:
        """Interpret prompts said before ``trial`` at once, in order."""
        for text, source in said:
            if record:
                prompts.append(text)
                self._event("prompt", trial=trial, step=None, time=None, prompt=text, source=source or "user")
        tickets = [self.worker.submit(text) for text, _ in said]
        for result in self.worker.take(tickets):
            self._interpreted(result, trial=trial, step=None)
        if record and said:
            self._write_summary(complete=False)

    def _episode(self, trial: int, prompts: list[str]) -> str | None:
        """One trial; returns how it ended."""
        t = self._start_trial(trial, prompts)
        k = 0
        while t.ended_by is None:
            if self.control._wait_paused(lambda said: self._prompts(t, k, said)):
                t.deadline = time.perf_counter()  # real-time pacing starts afresh after a pause
            ready = self.worker.take_ready() if self.exp.config.runtime.realtime else self.worker.take(t.pending)
            t.pending = []
            for result in ready:
                t.theta = self._interpreted(result, trial, k, t.x)
            pos = self.exp.plant.position(t.x)
            dist = self.field.distances(pos)
            if k < self.exp.config.runtime.max_steps:
                self._prompts(t, k, self._heard(t, k, pos, dist))
            t.at_goal = self._sample(t, pos, dist)
            t.ended_by = self._ending(t, k)
            if t.ended_by is None:
                self._control_step(t, k, pos)
                k += 1
        return self._end_trial(t)

    def _start_trial(self, trial: int, prompts: list[str]) -> _Trial:
        exp = self.exp
        theta = exp.interpreter.theta
        x = exp.plant.reset()
        t = _Trial(TrialStats.start(trial, prompts, theta, exp.environment), x, theta,
                   TrajectorySchema(len(x), exp.plant.input_dim, list(theta)))
        self.trials.append(t.stats)
        self.control._enter("running", trial=trial, step=0)
        self._event("trial_start", trial=trial, theta=theta, x0=x)
        self.record.start_trajectory(trial, t.schema.columns)
        self.frames.start()
        self._notify(self.listener.on_trial_start, trial, dict(theta), np.asarray(x, dtype=float).tolist())
        if not _finite(x):
            self._trial_error(t, 0, f"the plant's initial state is not finite: {x.tolist()}")
            return t
        exp.controller.reset(x)
        exp.controller.set_theta(theta, x)
        t.deadline = time.perf_counter()
        return t

    def _heard(self, t: _Trial, k: int, pos: np.ndarray, dist: np.ndarray) -> list[tuple[str, str | None]]:
        """Prompts of the experiment's user at this step, then those said to the control."""
        obs = Observation(t.stats.index, k, k * self.exp.plant.dt, t.x.copy(), pos,
                          dict(zip(self.field.names, dist.tolist())))
        return [(p, None) for p in self.exp.user.observe(obs)] + self.control._take_said()

    def _prompts(self, t: _Trial, k: int, said: list[tuple[str, str | None]]) -> None:
        for text, source in said:
            t.stats.prompts_during.append(text)
            self._event("prompt", trial=t.stats.index, step=k, time=round(k * self.exp.plant.dt, 6),
                        prompt=text, source=source or "user")
            t.pending.append(self.worker.submit(text))

    def _sample(self, t: _Trial, pos: np.ndarray, dist: np.ndarray) -> bool:
        """Account the position at this step; whether it is in the goal region."""
        t.stats.sample(pos, dist)
        env = self.exp.environment
        return bool(np.linalg.norm(pos - np.asarray(env.goal)) <= env.goal_tolerance)

    def _ending(self, t: _Trial, k: int) -> str | None:
        """How the trial ends at step k (after its sample), or None to go on."""
        rt = self.exp.config.runtime
        request = self.control._take_request()
        if request is None and t.at_goal and rt.stop_at_goal:
            request = "goal"
        if request is None and k >= rt.max_steps:
            request = "max_steps"
        if request is not None and request != "restart":
            self._frame(t, k, None, None)
        return request

    def _control_step(self, t: _Trial, k: int, pos: np.ndarray) -> None:
        exp, rt = self.exp, self.exp.config.runtime
        action, u = self._checked_action(t, k)
        t.stats.stepped(action.solve_time_ms, action.fallback)
        try:
            x_next = np.asarray(exp.plant.step(u), dtype=float)
        except Exception as exc:
            return self._trial_error(t, k, f"{exp.who('plant')} failed to step: {_describe(exc)}", exc)
        self.record.row(t.schema.row(k, k * exp.plant.dt, t.x, pos, u, t.theta,
                                     action.solve_time_ms, action.fallback))
        self._frame(t, k, u, action)
        if not _finite(x_next):
            return self._trial_error(t, k + 1, f"the plant's state is not finite after step {k}: {x_next.tolist()}")
        t.stats.path(self.field.path_distances(exp.plant.path(t.x, u, x_next, rt.path_samples)))
        try:  # the simulator's own collisions and objects (Plant.events), then its frame if wanted
            t.stats.simulator(exp.plant.events())
        except Exception as exc:
            return self._trial_error(t, k + 1, f"{exp.who('plant')} reported bad events: {_describe(exc)}", exc)
        if (image := self.frames.step(k + 1)) is not None:
            self._notify(self.listener.on_image, t.stats.index, k + 1, image)
        t.x = x_next
        self.control._at_step(k + 1)
        if self.progress:
            self.progress(t.stats.index, k + 1, rt.max_steps)
        if time.perf_counter() - self._summary_at >= SUMMARY_EVERY_S:
            self._write_summary(complete=False)
        if rt.realtime:
            t.deadline += exp.plant.dt / self.control.speed
            delay = t.deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    def _checked_action(self, t: _Trial, k: int) -> tuple[Action, np.ndarray]:
        """The controller's action for x(k) if it is a finite input of the plant's shape; else
        ``Plant.safe_input`` as a ``controller_fault`` fallback."""
        plant = self.exp.plant
        start = time.perf_counter()
        try:
            action = self.exp.controller.act(t.x)
            u = np.asarray(action.u, dtype=float)
            if u.shape != (plant.input_dim,):
                raise ValueError(f"u has shape {u.shape}, the plant takes ({plant.input_dim},)")
            if not _finite(u):
                raise ValueError(f"u is not finite: {u.tolist()}")
            if not math.isfinite(action.solve_time_ms):
                action = replace(action, solve_time_ms=(time.perf_counter() - start) * 1e3)
            if action.fallback:
                self._event("solver_fallback", trial=t.stats.index, step=k, fallback=action.fallback,
                            status=action.status)
            t.faults = 0
            return action, u
        except Exception as exc:
            error, fault = _describe(exc), exc
        t.faults += 1
        u = np.asarray(plant.safe_input(t.x), dtype=float).reshape(plant.input_dim)
        self._event("controller_fault", trial=t.stats.index, step=k, error=error, fallback="safe_input",
                    consecutive=t.faults)
        if t.faults >= MAX_CONTROLLER_FAULTS:
            self._trial_error(t, k, f"{self.exp.who('controller')} faulted {t.faults} steps in a row; "
                                    f"last: {error}", fault)
        elapsed = (time.perf_counter() - start) * 1e3
        return Action(u=u, solve_time_ms=elapsed, fallback="controller_fault", status=error), u

    def _trial_error(self, t: _Trial, k: int, error: str, exc: BaseException | None = None) -> None:
        """End the trial with ``error``; the exception's traceback (where one raised) goes into
        the record, for the plugin's authors (``CHATMPC_DEBUG=1`` prints it)."""
        t.ended_by = "error"
        t.stats.error = error
        entry = {"trial": t.stats.index, "step": k, "error": error}
        if exc is not None:
            entry["traceback"] = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        self.errors.append(entry)
        self._event("error", **entry)

    def _end_trial(self, t: _Trial) -> str | None:
        trial = t.stats.index
        # Prompts said in the last steps still count: apply them to θ for the next trial.
        for result in self.worker.take(t.pending):
            self._interpreted(result, trial, t.stats.steps)
        self.record.end_trajectory()
        self.control._enter("waiting")
        if t.ended_by == "restart":
            self.trials.remove(t.stats)
            self._event("trial_restart", trial=trial, step=t.stats.steps)
            return t.ended_by
        t.stats.video, why = self.frames.finish(trial)
        if t.stats.video or why:
            self._event("video", trial=trial, path=t.stats.video, reason=why)
        t.stats.finish(t.ended_by, t.at_goal, self.exp.interpreter.theta,
                       obstacle_dicts(self.exp.controller.obstacles()))
        stats = t.stats.as_dict()
        self._event("trial_end", **{k: v for k, v in stats.items() if k != "prompts"})
        self._write_summary(complete=False)
        self._notify(self.listener.on_trial_end, stats)
        if (moved := self.exp.interpreter.after_trial(stats)) is not None:  # standing requests
            self._interpreted(moved, trial, None, kind="standing_targets")
        return t.ended_by

    def _frame(self, t: _Trial, k: int, u: np.ndarray | None, action: Action | None) -> None:
        if not self.watched:
            return
        plant, now = self.exp.plant, time.perf_counter()
        plan = None if action is None else _plan_points(action.plan)
        frame = StepFrame(
            trial=t.stats.index, step=k, time=round(k * plant.dt, 6), x=np.asarray(t.x, float).tolist(),
            position=np.asarray(plant.position(t.x), float).tolist(), heading=plant.heading(t.x),
            u=None if u is None else u.tolist(), theta=dict(t.theta), plan=plan,
            obstacles=obstacle_dicts(self.exp.controller.obstacles()),
            solve_time_ms=0.0 if action is None else float(action.solve_time_ms),
            fallback=None if action is None else action.fallback,
            interval_ms=None if t.last_frame is None else (now - t.last_frame) * 1e3,
        )
        t.last_frame = now
        self._notify(self.listener.on_step, frame)

    # --- interpretations, events, summary --------------------------------------------------------

    def _interpreted(self, result, trial: int, step: int | None, x: np.ndarray | None = None, kind="interpretation") -> dict:
        """Record an interpretation (a worker fault becomes 'not understood'); apply its θ to the
        controller when ``x`` (a trial is running) is given; return θ."""
        if isinstance(result, WorkerFault):
            result = self._not_understood(result)
        self._event(kind, trial=trial, step=step, **result.as_dict())
        if result.changed:
            self.theta_history.append(dict(result.theta_after))
        if x is not None:
            self.exp.controller.set_theta(result.theta_after, x)
        self.exp.user.tell(result.reply)
        self._notify(self.listener.on_interpretation, trial, step, result)
        return dict(result.theta_after)

    def _not_understood(self, fault: WorkerFault) -> Interpretation:
        theta = self.exp.interpreter.theta
        return Interpretation(
            prompt=fault.prompt, intent=None, marker={s.name: 0 for s in self.exp.context.parameters},
            confidence=0.0, understood=False, theta_before=theta, theta_after=dict(theta),
            reply=f"Sorry, I could not interpret that ({fault.error}); nothing changed.",
            error=fault.error,
        )

    def _event(self, kind: str, **data: Any) -> None:
        self.record.event(kind, **data)
        if self.watched:
            self._notify(self.listener.on_event, kind, data)

    def _notify(self, method: Callable[..., None], *args: Any) -> None:
        name = method.__name__
        if name in self._listener_failed:
            return
        try:
            method(*args)
        except Exception as exc:  # a broken view must not stop the controller
            self._listener_failed.add(name)
            self.record.event("listener_error", method=name, error=_describe(exc))

    def _write_summary(self, complete: bool) -> dict:
        data = self.summary(complete)
        self.record.summary(data)
        self._summary_at = time.perf_counter()
        return data

    def summary(self, complete: bool = False) -> dict:
        return {
            "record_format": RECORD_FORMAT,
            "name": self.exp.config.name,
            "complete": complete and not self._interrupted,
            "interrupted": self._interrupted,
            "seed": self.exp.config.seed,
            "parameters": [
                {"name": s.name, "initial": s.initial, "lower": s.lower, "upper": s.upper}
                for s in self.exp.context.parameters
            ],
            "theta_history": self.theta_history,
            "trials": [t.as_dict() for t in self.trials],
            "errors": self.errors,
        }
