"""Replay user: says again what a recorded user said, each prompt at the moment it was said.

``chatmpc replay`` builds it from a record's prompts (docs/record.md); it replaces the config's
user. A prompt said before trial n is said before trial n; one said at step k of trial n is said
at step k (or, with ``at: time``, at the first step whose time reaches the recorded time, for a
plant with another Δt). A restarted trial, a trial ended early (next trial) and a stopped run are
replayed through the run's control at their recorded steps. A prompt whose moment the replayed trial never reaches (it ended
earlier) is said before the next trial instead, and the record gets a ``replay_moved`` event.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from chatmpc_core import Observation, Params, User, hookimpl


class ReplayOrigin(Params):
    record: str = Field(description="The record the prompt comes from.")
    trial: int = Field(ge=0, description="Its trial there.")
    step: int | None = Field(None, ge=0, description="Its step there; None: before the trial.")
    source: str | None = Field(None, description="Who said it there (console, scripted, ...).")


class ReplayedPrompt(Params):
    text: str = Field(min_length=1, description="What was said.")
    trial: int = Field(ge=1, description="The trial it belongs to.")
    step: int | None = Field(None, ge=0, description="Said at this step of the trial; None with no "
                             "time: before the trial.")
    time: float | None = Field(None, ge=0, description="Said at this time of the trial (s).")
    attempt: int = Field(0, ge=0, description="Said in this run of the trial (n: after n restarts).")
    replayed_from: ReplayOrigin | None = Field(None, description="Where it was recorded.")

    @property
    def between_trials(self) -> bool:
        return self.step is None and self.time is None


class ReplayedAction(Params):
    """What the person did to a running trial: restart it, end it (next trial) or stop the run."""

    trial: int = Field(ge=1)
    step: int = Field(ge=0, description="At this step of the trial.")
    attempt: int = Field(0, ge=0, description="In this run of the trial.")
    action: Literal["restart", "next_trial", "stop"]


class ReplayParams(Params):
    record: str = Field("", description="The record replayed (for the new record's provenance).")
    trials: int = Field(0, ge=0, description="Trials the recorded user ran; the replay stops after "
                        "them (0: as many as the config runs).")
    at: Literal["step", "time"] = Field(
        "step", description="Place prompts said during a trial at their recorded step, or time.")
    prompts: list[ReplayedPrompt] = Field(default_factory=list)
    actions: list[ReplayedAction] = Field(
        default_factory=list, description="Restarts and early ends, replayed through the run's control.")

    @model_validator(mode="after")
    def _moment(self) -> "ReplayParams":
        for i, p in enumerate(self.prompts):
            if self.at == "time" and p.step is not None and p.time is None:
                raise ValueError(f"prompts.{i}: at: time needs the prompt's time")
            if self.at == "step" and p.step is None and p.time is not None:
                raise ValueError(f"prompts.{i}: at: step needs the prompt's step")
        return self


class ReplayUser(User):
    """Also keeps, for the record, which recorded prompt each thing it says comes from."""

    Params = ReplayParams

    def __init__(self, params: ReplayParams, context) -> None:
        super().__init__(params, context)
        self._fired: set[int] = set()
        self._late: dict[int, list[int]] = {}  # trial → prompts moved before it
        self._trial_steps: dict[int, int] = {}
        self.said: list[tuple[str, dict | None, bool]] = []
        """(text, origin, during a trial) in the order said."""
        self._prompt_events: list[tuple[str, dict | None]] = []
        self._interpretations: list[tuple[str, dict | None]] = []
        self._attempt: dict[int, int] = {}
        self.control = None
        """The run's RunControl, set by the replay's runner; restarts and early ends go to it."""

    def _origin(self, i: int) -> dict | None:
        origin = self.params.prompts[i].replayed_from
        return origin.model_dump() if origin is not None else None

    def _say(self, indices: list[int], during: bool) -> list[str]:
        out = []
        for i in indices:
            text, origin = self.params.prompts[i].text, self._origin(i)
            self.said.append((text, origin, during))
            self._interpretations.append((text, origin))
            if during:
                self._prompt_events.append((text, origin))
            out.append(text)
        return out

    def before_trial(self, trial: int) -> list[str]:
        late = self._late.pop(trial, [])
        now = [i for i, p in enumerate(self.params.prompts) if p.between_trials and p.trial == trial]
        return self._say(late + now, during=False)

    def observe(self, obs: Observation) -> list[str]:
        if obs.step == 0:
            self._attempt[obs.trial] = self._attempt.get(obs.trial, -1) + 1
        attempt = self._attempt.get(obs.trial, 0)
        self._trial_steps[obs.trial] = obs.step
        due = []
        for i, p in enumerate(self.params.prompts):
            if p.between_trials or p.trial != obs.trial or i in self._fired or p.attempt > attempt:
                continue
            if self.params.at == "step" and obs.step < p.step:
                continue
            if self.params.at == "time" and obs.time < p.time - 1e-9:
                continue
            self._fired.add(i)
            due.append(i)
        for a in self.params.actions:
            if (a.trial, a.attempt, a.step) == (obs.trial, attempt, obs.step) and self.control is not None:
                {"restart": self.control.restart_trial, "next_trial": self.control.next_trial,
                 "stop": self.control.stop}[a.action]()
        return self._say(due, during=True)

    def wants_more(self, trial: int) -> bool:
        return self.params.trials == 0 or trial <= self.params.trials

    # --- for the replay's record ---------------------------------------------------------------

    def claim(self, kind: str, text: str) -> dict | None:
        """The origin of the next ``prompt`` or ``interpretation`` event, if it is one of ours."""
        queue = self._prompt_events if kind == "prompt" else self._interpretations
        if queue and queue[0][0] == text:
            return queue.pop(0)[1]
        return None

    def missed(self, trial: int, last_trial: bool) -> list[dict]:
        """Prompts of ``trial`` the trial ended before reaching; they move before the next."""
        out = []
        for i, p in enumerate(self.params.prompts):
            if p.between_trials or p.trial != trial or i in self._fired:
                continue
            self._fired.add(i)
            if not last_trial:
                self._late.setdefault(trial + 1, []).append(i)
            out.append({
                "prompt": p.text, "trial": trial, "step": p.step, "time": p.time,
                "ended_at_step": self._trial_steps.get(trial),
                "moved_to": None if last_trial else f"before trial {trial + 1}",
                "replayed_from": self._origin(i),
            })
        return out


@hookimpl
def register_users(register):
    register("replay", ReplayUser)
