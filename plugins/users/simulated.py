"""Simulated users that speak: the paper's two user models (§III) and one that watches the plant.

* ``gradient_oracle`` (Assumption 1): holds θ* and asks for -sgn(θ - θ*) every round.
* ``tolerance`` (Assumption 2): holds θ* and ε, silent inside Π[θ*_i - ε_i, θ*_i + ε_i].
* ``distance_preference``: wants the closest approach to some obstacles within bounds
  ("at least 1.5 m from the vase"); judges each trial from what it saw (z) and, between trials,
  says "keep away" or "you can come closer" until a trial is acceptable. With ``numeric: true``
  it says its preferences once as numbers instead ("Keep at least 1.50 m from the vase."), as
  clearances to the objects' edges, and leaves them to an updater that keeps standing requests.

Each marker a user means becomes a sentence from templates, so the whole language path runs.
The θ users speak between trials about the θ they were last told (:meth:`set_theta`).
"""

from __future__ import annotations

import math
from pydantic import Field, model_validator

from chatmpc_core import Observation, Params, User, hookimpl
from chatmpc_core.api.errors import ComponentError
from chatmpc_core.api.interfaces import BatchRule
from chatmpc_core.language.simulated import CHOOSE_HELP, Choose, Speaker, SpeakerParams, per_parameter

PerParameter = float | dict[str, float]


class _SimulatedUser(User):
    """An ExplainingUser and ThetaUser (chatmpc_core.api.interfaces). Shared bookkeeping: what was meant and said this round (``meant``, ``utterances``), how
    many prompts so far, and every sentence with the one-hot marker it means (``log``)."""

    def _reset_round(self) -> None:
        self.meant: dict[str, int] | None = None
        self.utterances: list[tuple[str, dict[str, int]]] = []

    def _say(self, wants: list[int]) -> list[str]:
        self.meant = self.speaker.marker(wants)
        self.utterances = self.speaker.sentences(self.meant) if self.meant else []
        self.prompts += bool(self.meant)
        self.log.extend(self.utterances)
        return [text for text, _ in self.utterances]


# --- the paper's users -------------------------------------------------------------------------


class TheoryUserParams(SpeakerParams):
    theta_star: PerParameter = Field(description="The ideal parameters θ*; one value or per parameter.")


class GradientOracleParams(TheoryUserParams):
    choose: Choose = Field("all", description=CHOOSE_HELP)


class ToleranceParams(TheoryUserParams):
    epsilon: PerParameter = Field(description="Tolerances ε_i > 0; one value or per parameter.")

    @model_validator(mode="after")
    def _positive(self) -> "ToleranceParams":
        values = self.epsilon.values() if isinstance(self.epsilon, dict) else [self.epsilon]
        if any(not v > 0 for v in values):
            raise ValueError("tolerances epsilon must be > 0")
        return self


class _ThetaUser(_SimulatedUser):
    assumption: int
    """Which of the paper's assumptions this user satisfies (1 or 2)."""

    @classmethod
    def batch_rule(cls, params: TheoryUserParams) -> BatchRule:
        """A VectorisableUser (chatmpc_core.api.interfaces): the rule the sweep's engine runs."""
        return BatchRule(cls.assumption, params.choose, params.p_missing, params.p_wrong)

    def __init__(self, params: TheoryUserParams, context) -> None:
        super().__init__(params, context)
        self.names = [p.name for p in context.parameters]
        if not self.names:
            raise ComponentError("a simulated user needs the controller's parameters θ")
        self.theta_star = per_parameter(params.theta_star, self.names, "theta_star")
        self.speaker = Speaker(self.names, params, context)
        self.theta = {p.name: p.initial for p in context.parameters}
        self.prompts = 0
        self.log: list[tuple[str, dict[str, int]]] = []
        self._told = True
        self._reset_round()

    def set_theta(self, theta) -> None:
        """The θ the controller runs with now (before each round)."""
        self.theta = {name: float(theta[name]) for name in self.names}
        self._told = True

    def errors(self) -> list[float]:
        return [self.theta[n] - self.theta_star[n] for n in self.names]

    def wants(self) -> list[int]:
        raise NotImplementedError

    def satisfied(self) -> bool:
        return not any(self.wants())

    def wants_more(self, trial: int) -> bool:
        """Another trial, unless the θ it was last told already satisfies it."""
        return not self.satisfied()

    def before_trial(self, trial: int) -> list[str]:
        # After a prompt θ has moved; speaking again about the old θ would be silently wrong.
        if self.meant is not None and not self._told:
            raise RuntimeError(
                f"{type(self).__name__} was not told θ after its last prompt: it needs the "
                "runtime to call User.set_theta(θ) before each round"
            )
        self._told = False
        return self._say(self.wants())


class GradientOracleUser(_ThetaUser):
    """s = -sgn(∇J_h(θ)) with J_h = |θ - θ*|²: always says which way θ* lies."""

    Params = GradientOracleParams
    assumption = 1

    def wants(self) -> list[int]:
        return [-1 if e > 0 else (1 if e < 0 else 0) for e in self.errors()]


class ToleranceUser(_ThetaUser):
    """Corrects only the parameters outside their tolerance; silent once all are inside."""

    Params = ToleranceParams
    assumption = 2

    def __init__(self, params: ToleranceParams, context) -> None:
        super().__init__(params, context)
        self.epsilon = per_parameter(params.epsilon, self.names, "epsilon")

    def wants(self) -> list[int]:
        return [
            0 if abs(e) <= self.epsilon[n] else (-1 if e > 0 else 1)
            for n, e in zip(self.names, self.errors())
        ]


# --- a user who watches the behaviour ------------------------------------------------------------


class DistancePreference(Params):
    at_least: float | None = Field(None, ge=0, description="Closest approach (to the centre, m) at least this.")
    at_most: float | None = Field(None, ge=0, description="Closest approach (to the centre, m) at most this.")

    @model_validator(mode="after")
    def _interval(self) -> "DistancePreference":
        if self.at_least is None and self.at_most is None:
            raise ValueError("give at_least, at_most or both")
        if self.at_least is not None and self.at_most is not None and self.at_least > self.at_most:
            raise ValueError(f"at_least {self.at_least} is above at_most {self.at_most}")
        return self


class DistancePreferenceParams(SpeakerParams):
    preferences: dict[str, DistancePreference] = Field(
        description="Obstacle name → how close the robot may come to it (its θ has the same name)."
    )
    away: int = Field(
        -1,
        description="The marker direction that keeps more distance: -1 for the CBF decay rates "
        "of cbf_mpc (a smaller θ is more cautious).",
    )
    numeric: bool = Field(
        False,
        description="Say the preferences once, as numbers (clearances to the edges: 'Keep at "
        "least 1.50 m from the vase.'), after the first trial that misses one; then stay "
        "silent and let standing requests (updater standing_targets) meet them.",
    )

    @model_validator(mode="after")
    def _direction(self) -> "DistancePreferenceParams":
        if self.away not in (-1, 1):
            raise ValueError("away must be -1 or +1")
        if not self.preferences:
            raise ValueError("give at least one preference")
        return self


class DistancePreferenceUser(_SimulatedUser):
    """Judges each trial by its closest approach to each obstacle (Observation.distances)."""

    Params = DistancePreferenceParams

    def __init__(self, params: DistancePreferenceParams, context) -> None:
        super().__init__(params, context)
        self.names = [p.name for p in context.parameters]
        obstacles = {o.name for o in context.environment.obstacles}
        for name in params.preferences:
            if name not in obstacles or name not in self.names:
                raise ComponentError(
                    f"preference names {name!r}, which is not both an obstacle "
                    f"({', '.join(sorted(obstacles)) or 'none'}) and a parameter "
                    f"({', '.join(self.names) or 'none'})",
                    "preferences",
                )
        self.speaker = Speaker(self.names, params, context, needed=list(params.preferences))
        self.prompts = 0
        self.log: list[tuple[str, dict[str, int]]] = []
        self.closest: dict[int, dict[str, float]] = {}
        self.verdicts: dict[int, bool] = {}
        self._reset_round()

    def observe(self, obs: Observation) -> list[str]:
        seen = self.closest.setdefault(obs.trial, {})
        for name in self.params.preferences:
            seen[name] = min(seen.get(name, math.inf), obs.distances[name])
        return []

    def wants(self, trial: int) -> list[int]:
        """What the user wants changed after seeing trial ``trial`` (zeros: it was acceptable)."""
        seen = self.closest.get(trial, {})
        out = []
        for name in self.names:
            pref, d = self.params.preferences.get(name), seen.get(name)
            if pref is None or d is None:
                out.append(0)
            elif pref.at_least is not None and d < pref.at_least:
                out.append(self.params.away)
            elif pref.at_most is not None and d > pref.at_most:
                out.append(-self.params.away)
            else:
                out.append(0)
        return out

    def last_trial(self) -> int | None:
        return max(self.closest) if self.closest else None

    def satisfied(self) -> bool:
        """Whether the last trial it saw was acceptable (False before it saw any)."""
        last = self.last_trial()
        return last is not None and not any(self.wants(last))

    def before_trial(self, trial: int) -> list[str]:
        self._reset_round()
        last = self.last_trial()
        if last is None:
            return []
        wants = self.wants(last)
        self.verdicts[last] = not any(wants)
        if self.params.numeric:
            return self._say_numbers(wants) if any(wants) and not self.prompts else []
        return self._say(wants) if any(wants) else []

    def _say_numbers(self, wants: list[int]) -> list[str]:
        """One sentence with every preference as a clearance to the object's edge."""
        radius = {o.name: o.radius for o in self.context.environment.obstacles}
        parts = []
        for name, pref in self.params.preferences.items():
            lo = None if pref.at_least is None else max(pref.at_least - radius[name], 0.0)
            hi = None if pref.at_most is None else max(pref.at_most - radius[name], 0.0)
            if lo is not None and hi is not None:
                parts.append(f"between {lo:.2f} and {hi:.2f} m from the {name}")
            elif lo is not None:
                parts.append(f"at least {lo:.2f} m from the {name}")
            else:
                parts.append(f"within {hi:.2f} m of the {name}")
        text = "Keep " + " and ".join(parts) + "."
        self.meant = {}  # numbers, no sign: the updater decides which way from the trials
        self.utterances = [(text, {})]
        self.prompts += 1
        self.log.extend(self.utterances)
        return [text]

    def wants_more(self, trial: int) -> bool:
        return not self.satisfied()


@hookimpl
def register_users(register):
    register("gradient_oracle", GradientOracleUser)
    register("tolerance", ToleranceUser)
    register("distance_preference", DistancePreferenceUser)
