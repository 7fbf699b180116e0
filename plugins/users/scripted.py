"""Scripted user: prompts given before a trial, or during one at a step, a time or a condition."""

from __future__ import annotations

from pydantic import Field, model_validator

from chatmpc_core import Observation, Params, User, hookimpl
from chatmpc_core.api.errors import ComponentError


class DistanceBelow(Params):
    obstacle: str = Field(description="Obstacle name.")
    distance_below: float = Field(gt=0, description="Fires when the distance to its centre drops below this.")


class ScriptedPrompt(Params):
    text: str = Field(min_length=1, description="What the user says.")
    trial: int | None = Field(
        None, ge=1, description="The trial it belongs to; alone, it is said before that trial."
    )
    step: int | None = Field(None, ge=0, description="Said during the trial at this step.")
    time: float | None = Field(None, ge=0, description="Said during the trial at this time (s).")
    when: DistanceBelow | None = Field(None, description="Said during the trial when this holds.")

    @model_validator(mode="after")
    def _one_moment(self) -> "ScriptedPrompt":
        during = [m for m in (self.step, self.time, self.when) if m is not None]
        if len(during) > 1:
            raise ValueError("give at most one of step, time, when")
        if not during and self.trial is None:
            raise ValueError("say when: trial (before it), or step, time or when (during trials)")
        return self

    @property
    def between_trials(self) -> bool:
        return self.step is None and self.time is None and self.when is None


class ScriptedParams(Params):
    prompts: list[ScriptedPrompt] = Field(default_factory=list)


class ScriptedUser(User):
    """Says prompts from a script: before a trial, or during one at a step, a time or a condition.

    Prompts during a trial fire once per trial (only in ``trial`` if given)."""

    Params = ScriptedParams

    def __init__(self, params: ScriptedParams, context) -> None:
        super().__init__(params, context)
        self._fired: set[tuple[int, int]] = set()
        names = {o.name for o in context.environment.obstacles}
        for p in params.prompts:
            if p.when is not None and p.when.obstacle not in names:
                raise ComponentError(
                    f"condition names unknown obstacle {p.when.obstacle!r}; known: "
                    f"{', '.join(sorted(names)) or 'none'}",
                    "prompts",
                )

    def before_trial(self, trial: int) -> list[str]:
        return [p.text for p in self.params.prompts if p.between_trials and p.trial == trial]

    def observe(self, obs: Observation) -> list[str]:
        out = []
        for i, p in enumerate(self.params.prompts):
            if p.between_trials or (p.trial is not None and p.trial != obs.trial):
                continue
            if (obs.trial, i) in self._fired or not self._due(p, obs):
                continue
            self._fired.add((obs.trial, i))
            out.append(p.text)
        return out

    @staticmethod
    def _due(p: ScriptedPrompt, obs: Observation) -> bool:
        if p.step is not None:
            return obs.step >= p.step
        if p.time is not None:
            return obs.time >= p.time - 1e-9
        return obs.distances[p.when.obstacle] < p.when.distance_below


@hookimpl
def register_users(register):
    register("scripted", ScriptedUser)
