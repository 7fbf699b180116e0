"""The two time scales: the control loop every Δt, the interpreter on its own thread.

Prompts go through a queue to a worker thread; the control loop never calls the extractor. A θ
update applies at the next control step after it is ready. In simulated time (the default) the
plant does not move while the computer thinks, so for reproducibility an update computed from a
prompt said at step k applies at step k+1 exactly; with ``runtime.realtime`` the loop is paced at
one step per Δt of wall time and never waits: the update applies at the first step after the
worker finishes, however many steps that takes.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from chatmpc_core.experiment import Experiment
from chatmpc_core.interfaces import Observation
from chatmpc_core.interpreter import Interpretation
from chatmpc_core.record import RunRecord


class InterpreterWorker:
    """Interprets prompts one at a time, in order, on a daemon thread."""

    def __init__(self, interpret: Callable[[str], Interpretation]) -> None:
        self._interpret = interpret
        self._inbox: queue.Queue = queue.Queue()
        self._done: dict[int, Interpretation] = {}
        self._order: list[int] = []
        self._lock = threading.Condition()
        self._next = 0
        self._thread = threading.Thread(target=self._serve, name="chatmpc-interpreter", daemon=True)
        self._thread.start()

    def submit(self, prompt: str) -> int:
        with self._lock:
            ticket = self._next
            self._next += 1
            self._order.append(ticket)
        self._inbox.put((ticket, prompt))
        return ticket

    def _serve(self) -> None:
        while True:
            item = self._inbox.get()
            if item is None:
                return
            ticket, prompt = item
            result = self._interpret(prompt)
            with self._lock:
                self._done[ticket] = result
                self._lock.notify_all()

    def take_ready(self) -> list[Interpretation]:
        """Finished interpretations in submission order, without waiting."""
        with self._lock:
            return self._pop_ready()

    def take(self, tickets: list[int]) -> list[Interpretation]:
        """Wait for ``tickets`` (and everything before them), then return what is finished."""
        with self._lock:
            if tickets:
                last = max(tickets)
                self._lock.wait_for(lambda: all(t in self._done for t in self._order if t <= last))
            return self._pop_ready()

    def _pop_ready(self) -> list[Interpretation]:
        out = []
        while self._order and self._order[0] in self._done:
            out.append(self._done.pop(self._order.pop(0)))
        return out

    def close(self) -> None:
        self._inbox.put(None)
        self._thread.join(timeout=5)


@dataclass
class TrialStats:
    """What a trial did, accumulated step by step."""

    index: int
    prompts: list[str]
    theta: dict[str, float]
    obstacles: list[str]
    radii: dict[str, float] = field(default_factory=dict)
    steps: int = 0
    reached_goal: bool = False
    min_distance: dict[str, float] = field(default_factory=dict)
    min_path_distance: dict[str, float] = field(default_factory=dict)
    collided_with: set[str] = field(default_factory=set)
    solve_times: list[float] = field(default_factory=list)
    fallbacks: int = 0
    prompts_during: list[str] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    complete: bool = False
    final_theta: dict[str, float] = field(default_factory=dict)
    controller_obstacles: list[dict] = field(default_factory=list)

    def as_dict(self) -> dict:
        times = np.asarray(self.solve_times) if self.solve_times else np.zeros(1)
        return {
            "index": self.index,
            "prompts": self.prompts,
            "prompts_during": self.prompts_during,
            "theta": self.theta,
            "theta_final": self.final_theta,
            "reached_goal": self.reached_goal,
            "collided": bool(self.collided_with),
            "collided_with": sorted(self.collided_with),
            "min_distance": self.min_distance,
            "min_path_distance": self.min_path_distance,
            "min_clearance": {k: v - self.radii[k] for k, v in self.min_path_distance.items()},
            "steps": self.steps,
            "solve_time_ms": {
                "median": float(np.median(times)),
                "p90": float(np.percentile(times, 90)),
                "max": float(times.max()),
            },
            "fallbacks": self.fallbacks,
            "controller_obstacles": self.controller_obstacles,
            "complete": self.complete,
        }


class Runner:
    def __init__(
        self,
        experiment: Experiment,
        record: RunRecord,
        progress: Callable[[int, int, int], None] | None = None,
        on_trial: Callable[[TrialStats], None] | None = None,
    ) -> None:
        self.exp = experiment
        self.record = record
        self.progress = progress
        self.on_trial = on_trial
        self.trials: list[TrialStats] = []
        self.theta_history: list[dict] = [dict(experiment.interpreter.theta)]
        self.worker = InterpreterWorker(experiment.interpreter.interpret)
        self._interrupted = False

    # --- the run ---------------------------------------------------------------------------

    def run(self) -> dict:
        rt = self.exp.config.runtime
        try:
            for trial in range(1, rt.trials + 1):
                if rt.reset_theta_each_trial and trial > 1:
                    self.exp.interpreter.reset()
                    self.record.event("theta_reset", trial=trial, theta=self.exp.interpreter.theta)
                self.exp.user.set_theta(self.exp.interpreter.theta)
                prompts = self.exp.user.before_trial(trial)
                for result in self.worker.take([self.worker.submit(p) for p in prompts]):
                    self._interpreted(result, trial=trial, step=None)
                if not self.exp.user.wants_more(trial):
                    break
                self._episode(trial, prompts)
            return self._write_summary(complete=True)
        except KeyboardInterrupt:
            self._interrupted = True
            self.record.event("interrupted")
            self._write_summary(complete=False)
            raise
        finally:
            self.worker.close()
            self.record.close()

    def _episode(self, trial: int, prompts: list[str]) -> None:
        exp, rt, rec = self.exp, self.exp.config.runtime, self.record
        plant, controller, env = exp.plant, exp.controller, exp.environment
        theta = exp.interpreter.theta
        stats = TrialStats(
            trial, list(prompts), dict(theta), [o.name for o in env.obstacles],
            {o.name: o.radius for o in env.obstacles},
        )
        self.trials.append(stats)
        names = list(theta)
        x = plant.reset()
        controller.reset(x)
        controller.set_theta(theta, x)
        rec.event("trial_start", trial=trial, theta=theta, x0=x)
        centers = np.array([o.center for o in env.obstacles]).reshape(-1, 2)
        radii = np.array([o.radius for o in env.obstacles])
        goal = np.asarray(env.goal)
        pending: list[int] = []
        t0 = time.perf_counter()
        for k in range(rt.max_steps):
            # θ updates computed since the last step apply now, before this step's control.
            ready = self.worker.take_ready() if rt.realtime else self.worker.take(pending)
            pending = []
            for result in ready:
                self._interpreted(result, trial=trial, step=k)
                controller.set_theta(result.theta_after, x)
                theta = result.theta_after
            pos = plant.position(x)
            dist = np.linalg.norm(centers - pos, axis=1) if len(radii) else np.zeros(0)
            obs = Observation(trial, k, k * plant.dt, x.copy(), pos, dict(zip(stats.obstacles, dist.tolist())))
            for prompt in exp.user.observe(obs):
                stats.prompts_during.append(prompt)
                rec.event("prompt", trial=trial, step=k, prompt=prompt)
                pending.append(self.worker.submit(prompt))
            self._account_sample(stats, pos, dist, radii)
            if rt.stop_at_goal and np.linalg.norm(pos - goal) <= env.goal_tolerance:
                stats.reached_goal = True
                break
            action = controller.act(x)
            stats.solve_times.append(action.solve_time_ms)
            if action.fallback:
                stats.fallbacks += 1
                rec.event("solver_fallback", trial=trial, step=k, fallback=action.fallback, status=action.status)
            u = np.ravel(action.u)
            if k == 0:
                rec.start_trajectory(
                    trial,
                    ["step", "time", *[f"x{i}" for i in range(len(x))], "px", "py",
                     *[f"u{i}" for i in range(len(u))], *[f"theta_{n}" for n in names],
                     "solve_time_ms", "fallback"],
                )
            x_next = plant.step(action.u)
            path = plant.path(x, action.u, x_next, rt.path_samples)
            self._account_path(stats, path, centers, radii)
            rec.row([k, round(k * plant.dt, 6), *x.tolist(), *pos.tolist(), *u.tolist(),
                     *[theta[n] for n in names], round(action.solve_time_ms, 4), action.fallback or ""])
            stats.steps = k + 1
            x = x_next
            if self.progress:
                self.progress(trial, k + 1, rt.max_steps)
            if rt.realtime:
                delay = t0 + (k + 1) * plant.dt - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
        else:
            pos = plant.position(x)
            dist = np.linalg.norm(centers - pos, axis=1) if len(radii) else np.zeros(0)
            self._account_sample(stats, pos, dist, radii)
            stats.reached_goal = bool(np.linalg.norm(pos - goal) <= env.goal_tolerance)
        # Prompts said in the last steps still count: apply them to θ for the next trial.
        for result in self.worker.take(pending):
            self._interpreted(result, trial=trial, step=stats.steps)
        stats.complete = True
        stats.final_theta = exp.interpreter.theta
        stats.controller_obstacles = [
            {"name": o.name, "center": list(o.center), "radius": o.radius, "recognized": o.recognized}
            for o in controller.obstacles()
        ]
        rec.end_trajectory()
        rec.event("trial_end", **{k: v for k, v in stats.as_dict().items() if k != "prompts"})
        self._write_summary(complete=False)
        if self.on_trial:
            self.on_trial(stats)

    @staticmethod
    def _account_sample(stats: TrialStats, pos, dist, radii) -> None:
        stats.positions.append(np.asarray(pos, dtype=float).copy())
        for name, d, r in zip(stats.obstacles, dist, radii):
            stats.min_distance[name] = min(stats.min_distance.get(name, np.inf), float(d))
            if d < r:
                stats.collided_with.add(name)

    @staticmethod
    def _account_path(stats: TrialStats, path, centers, radii) -> None:
        if not len(radii):
            return
        d = np.linalg.norm(path[:, None, :] - centers[None, :, :], axis=2).min(axis=0)
        for name, di, r in zip(stats.obstacles, d, radii):
            stats.min_path_distance[name] = min(stats.min_path_distance.get(name, np.inf), float(di))
            if di < r:
                stats.collided_with.add(name)

    def _interpreted(self, result: Interpretation, trial: int, step: int | None) -> None:
        self.record.event("interpretation", trial=trial, step=step, **result.as_dict())
        if result.changed:
            self.theta_history.append(dict(result.theta_after))
        self.exp.user.tell(result.reply)

    def _write_summary(self, complete: bool) -> dict:
        data = self.summary(complete)
        self.record.summary(data)
        return data

    def summary(self, complete: bool = False) -> dict:
        return {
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
        }
