"""What travels from the plan to the workers and back: typed run inputs, tasks and rows.

A row's JSON form (``as_dict``) is the line written to ``results.jsonl``; its keys and their
order are the results file's format.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

Kind = Literal["updater_only", "closed_loop"]
Engine = Literal["vectorised", "plugins", "closed_loop"]
PerParameter = dict[str, float]


@dataclass(slots=True)
class RunInputs:
    """Everything one run depends on (its key is a hash of these, its seed derives from them)."""

    kind: Kind
    block: str
    cell: str
    user: dict[str, Any]
    extractor: str | dict[str, Any]
    """'perfect' or an extractor block."""
    updater: dict[str, Any]
    draw: int
    theta0: PerParameter
    theta_star: PerParameter
    epsilon: PerParameter
    eta0: PerParameter
    gamma: PerParameter
    seed: int
    # updater_only
    bounds: dict[str, list[float | None]] | None = None
    max_rounds: int | None = None
    record_errors: bool | None = None
    # closed_loop
    experiment: str | None = None
    set: list[str] | None = None
    max_trials: int | None = None

    @property
    def names(self) -> list[str]:
        """θ's names, in θ's order."""
        return list(self.theta0)

    def numbers(self) -> dict[str, PerParameter]:
        return {"theta0": self.theta0, "theta_star": self.theta_star, "epsilon": self.epsilon,
                "eta0": self.eta0, "gamma": self.gamma}

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind, "block": self.block, "cell": self.cell,
                               "user": self.user, "extractor": self.extractor, "updater": self.updater}
        if self.kind == "updater_only":
            out.update(bounds=self.bounds, max_rounds=self.max_rounds)
        else:
            out.update(experiment=self.experiment, set=self.set, max_trials=self.max_trials)
        out.update(draw=self.draw, **self.numbers(), seed=self.seed)
        if self.kind == "updater_only":
            out["record_errors"] = self.record_errors
        return out


@dataclass(frozen=True, slots=True)
class Run:
    key: str
    inputs: RunInputs


@dataclass(frozen=True)
class Task:
    """A chunk of runs of one cell for one engine; ``parent`` is the pid a worker ends with."""

    engine: Engine
    base_dir: str
    runs: list[Run]
    parent: int | None = None


@dataclass
class UpdaterRow:
    """An updater-only run: prompts to converge and the bounds of Theorems 1 and 2."""

    key: str
    inputs: RunInputs
    prompts: int
    """Prompts until θ entered the region (all prompts when it never did)."""
    prompts_total: int
    sentences: int
    rounds: int
    converged: bool
    theta_final: dict[str, float]
    flips: dict[str, int]
    misunderstood: int
    bound_paper: int | None = None
    bound_paper_base_gamma: int | None = None
    bound_corrected: int | None = None
    envelope: dict[str, Any] | None = None
    errors: list[float] | None = None
    """‖θ - θ*‖ after each prompt, for the first runs of a cell (``record_errors``)."""

    def as_dict(self) -> dict[str, Any]:
        out = {
            "key": self.key, "inputs": self.inputs.as_dict(), "prompts": self.prompts,
            "prompts_total": self.prompts_total, "sentences": self.sentences, "rounds": self.rounds,
            "converged": self.converged, "theta_final": self.theta_final, "flips": self.flips,
            "misunderstood": self.misunderstood, "bound_paper": self.bound_paper,
            "bound_paper_base_gamma": self.bound_paper_base_gamma,
            "bound_corrected": self.bound_corrected, "envelope": self.envelope,
        }
        if self.errors is not None:
            out["errors"] = self.errors
        return out


@dataclass
class TrialOutcome:
    theta: dict[str, float]
    min_distance: dict[str, float]
    collided: bool
    reached_goal: bool
    steps: int
    fallbacks: int

    def as_dict(self) -> dict[str, Any]:
        return {"theta": self.theta, "min_distance": self.min_distance, "collided": self.collided,
                "reached_goal": self.reached_goal, "steps": self.steps, "fallbacks": self.fallbacks}


@dataclass
class LoopRow:
    """A closed-loop run: trials and prompts until the user was satisfied."""

    key: str
    inputs: RunInputs
    prompts: int
    sentences: int
    trials: int
    converged: bool | None
    """Whether the user was satisfied at the end (None: the user cannot say)."""
    theta_final: dict[str, float]
    misunderstood: int
    collided: bool
    per_trial: list[TrialOutcome] = field(default_factory=list)
    bounds: dict[str, int | None] = field(
        default_factory=lambda: {"bound_paper": None, "bound_corrected": None})
    """Theorem 2's bounds, for users of Assumption 2."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "key": self.key, "inputs": self.inputs.as_dict(), "prompts": self.prompts,
            "sentences": self.sentences, "trials": self.trials, "converged": self.converged,
            "theta_final": self.theta_final, "misunderstood": self.misunderstood,
            "collided": self.collided, "per_trial": [t.as_dict() for t in self.per_trial],
            **self.bounds,
        }


Row = UpdaterRow | LoopRow
