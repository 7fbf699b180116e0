"""The components, each using only what ``chatmpc_core`` exports (docs/plugins.md)."""

from __future__ import annotations

import dataclasses
import re
import time

import numpy as np
from pydantic import Field, field_validator, model_validator

from chatmpc_core import (
    Action,
    ComponentError,
    Controller,
    Intent,
    IntentExtractor,
    LinearModelPlant,
    LOG_LAW,
    ParameterSpec,
    Params,
    Plant,
    SignStepParams,
    SignStepUpdater,
    User,
    load_intents,
    understood,
)

# --- plant ---------------------------------------------------------------------------------------


class SingleIntegratorParams(Params):
    dt: float = Field(0.2, gt=0, description="Step interval Δt in seconds.")
    x0: tuple[float, float] = Field((-5.0, -5.0), description="Initial position [x1, x2] (m).")
    speed_bound: float = Field(1.0, gt=0, description="The plant saturates each |u_i| at this speed (m/s).")


class SingleIntegrator(Plant):
    """A point moving at the commanded velocity: p(k+1) = p(k) + Δt u(k)."""

    Params = SingleIntegratorParams
    input_dim = 2  # u is a velocity in the plane

    def __init__(self, params: SingleIntegratorParams, context) -> None:
        super().__init__(params, context)
        self.dt = params.dt
        self.x = np.array(params.x0, dtype=float)

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) with the position in the first two states: the LinearModelPlant capability."""
        return np.eye(2), self.dt * np.eye(2)

    def reset(self) -> np.ndarray:
        self.x = np.array(self.params.x0, dtype=float)
        return self.x.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        bound = self.params.speed_bound
        self.x = self.x + self.dt * np.clip(np.asarray(u, dtype=float), -bound, bound)
        return self.x.copy()

    def position(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x[:2], dtype=float)


# --- controller ----------------------------------------------------------------------------------


class PotentialFieldParams(Params):
    gain: float = Field(1.0, gt=0, description="Attraction to the goal (1/s).")
    push: float = Field(1.0, ge=0, description="Repulsion at an obstacle's edge (m/s).")
    theta0: float | dict[str, float] = Field(
        0.4, description="Initial θ_o for every recognised obstacle, or obstacle name → θ_o."
    )
    theta_bounds: tuple[float, float] = Field((0.05, 1.0), description="Designer bounds on every θ_o.")
    input_bound: float = Field(1.0, gt=0, description="Bound on every input component.")
    horizon: int = Field(10, ge=1, description="Steps of the predicted plan (Action.plan).")

    @model_validator(mode="after")
    def _bounds(self) -> "PotentialFieldParams":
        lower, upper = self.theta_bounds
        if not 0 < lower <= upper <= 1:
            raise ValueError("theta_bounds must satisfy 0 < lower ≤ upper ≤ 1")
        return self


class PotentialField(Controller):
    """Follows a potential field: pulled to the goal, pushed from each recognised obstacle.

    θ_o (one per recognised obstacle, named after it) is how boldly it passes obstacle o: the
    push acts within 2 (1 - θ_o) + 0.2 m of the edge, so a smaller θ_o keeps more distance, as
    with cbf_mpc, and the bundled navigation intents apply unchanged."""

    Params = PotentialFieldParams
    requires = {"plant": LinearModelPlant}  # checked by the builder, naming both components

    def __init__(self, params: PotentialFieldParams, context) -> None:
        super().__init__(params, context)
        self.A, self.B = (np.asarray(m, dtype=float) for m in context.plant.linear_model())
        self.dt = context.plant.dt
        self.goal = np.asarray(context.environment.goal, dtype=float)
        self._obstacles = context.environment.recognized
        names = [o.name for o in self._obstacles]
        lower, upper = params.theta_bounds
        theta0 = params.theta0 if isinstance(params.theta0, dict) else dict.fromkeys(names, params.theta0)
        unknown = sorted(set(theta0) - set(names))
        if unknown:  # the config's fault: reported at controller.theta0, exit 2
            raise ComponentError(f"names obstacles that are not recognised: {unknown}", "theta0")
        self._specs = [
            ParameterSpec(n, min(max(theta0.get(n, 0.4), lower), upper), lower, upper,
                          f"boldness near the {n}: smaller keeps more distance")
            for n in names
        ]
        self.theta = {s.name: s.initial for s in self._specs}

    def parameters(self):
        return self._specs

    def set_theta(self, theta, x) -> None:
        self.theta = {s.name: float(theta[s.name]) for s in self._specs}

    def reset(self, x0) -> None:
        pass  # no state kept between steps

    def velocity(self, p: np.ndarray) -> np.ndarray:
        v = -self.params.gain * (p - self.goal)
        norm = np.linalg.norm(v)
        if norm > self.params.input_bound:
            v *= self.params.input_bound / norm
        for o in self._obstacles:
            away = p - np.asarray(o.center)
            d = np.linalg.norm(away)
            reach = 2.0 * (1.0 - self.theta[o.name]) + 0.2
            edge = d - o.radius
            if d > 0 and edge < reach:
                v += self.params.push * (1.0 - max(edge, 0.0) / reach) * away / d
        return v

    def act(self, x) -> Action:
        start = time.perf_counter()
        x = np.asarray(x, dtype=float)
        p = x[:2]
        v = self.velocity(p)
        # The input that brings the next state closest to "moving at v" (a least-squares fit
        # through the plant's linear model: velocity for a single integrator, acceleration for
        # a double integrator).
        target = self.A @ x
        target[:2] = p + self.dt * v
        if x.size >= 4:
            target[2:4] = v
        u, *_ = np.linalg.lstsq(self.B, target - self.A @ x, rcond=None)
        u = np.clip(u, -self.params.input_bound, self.params.input_bound)
        plan, q = [], p.copy()
        for _ in range(self.params.horizon):  # Action.plan: predicted positions, shape (H, 2)
            q = q + self.dt * self.velocity(q)
            plan.append(q)
        return Action(u=u, solve_time_ms=(time.perf_counter() - start) * 1e3, plan=np.array(plan))


# --- intent extractor ----------------------------------------------------------------------------


def _words(text: str) -> set[str]:
    return set(re.findall(r"[a-z']+", text.lower()))


class KeywordParams(Params):
    intents: str = Field(description="Intents file (YAML): relative to the config, or chatmpc:intents/NAME.yaml.")
    min_score: float = Field(0.3, ge=0, le=1, description="Not understood below this word overlap (Jaccard).")


class KeywordExtractor(IntentExtractor):
    """Picks the intent whose example prompt shares the most words with the prompt.

    A prompt that names a parameter (θ names are the obstacles' names, "vase") is compared only
    with the intents that move that parameter."""

    Params = KeywordParams

    def __init__(self, params: KeywordParams, context) -> None:
        super().__init__(params, context)
        path = context.resolve(params.intents)
        if not path.is_file():
            raise ComponentError(f"intents file not found: {path}", "intents")
        # Markers may only name the controller's parameters θ (context.parameters).
        self.intents = load_intents(path, [p.name for p in context.parameters])
        self.examples = [(_words(e), i) for i in self.intents for e in i.examples]
        if not self.examples:
            raise ComponentError(f"{path} has no examples", "intents")
        self.names = {p.name for p in context.parameters}

    def extract(self, prompt: str) -> Intent:
        words = _words(prompt)
        named = words & self.names
        candidates = [
            (ex, i) for ex, i in self.examples
            if not named or named & {k for k, s in i.marker.items() if s}
        ] or self.examples
        score, intent = max(
            ((len(words & ex) / len(words | ex) if words | ex else 0.0, i) for ex, i in candidates),
            key=lambda pair: pair[0],
        )
        if score < self.params.min_score:
            return Intent.not_understood(prompt, score)
        return understood(intent, prompt, score)


# --- parameter updater ---------------------------------------------------------------------------


class FlooredFactorParams(SignStepParams):
    eta0: float = Field(2.0, gt=1, description="Initial factor η0 > 1: a prompt multiplies θ by η^s.")
    min_factor: float = Field(1.1, gt=1, description="The factor never decays below this on a flip.")

    @field_validator("min_factor")
    @classmethod
    def _below_eta0(cls, value: float, info) -> float:
        if value > info.data.get("eta0", value):
            raise ValueError("min_factor must not exceed eta0")
        return value


class FlooredFactorUpdater(SignStepUpdater):
    """The multiplicative sign-step law with a floor under the step: θ never stops moving."""

    Params = FlooredFactorParams
    # The law depends on this updater's own min_factor, so it is set per instance; None on the
    # class tells the sweep's vectorised engine to run this updater one by one.
    law = None

    def __init__(self, params: FlooredFactorParams, context) -> None:
        super().__init__(params, context)
        floor = params.min_factor
        # The sign-step law on log θ (θ ← η^s θ) with one rule changed: a flip decays η to η^γ,
        # but never below the floor.
        self.law = dataclasses.replace(LOG_LAW, decayed=lambda eta, gamma: max(eta**gamma, floor))

    def check_spec(self, spec: ParameterSpec) -> None:
        if spec.lower <= 0:
            raise ComponentError(f"parameter {spec.name!r} may reach {spec.lower}; a factor needs θ > 0")


# --- user ----------------------------------------------------------------------------------------


class ChecklistParams(Params):
    prompts: list[str] = Field(min_length=1, description="Said one per trial, before trials 2, 3, ...")
    warn_distance: float | None = Field(
        None, gt=0, description="During a trial, warn once per obstacle whose edge is closer than this (m)."
    )


class ChecklistUser(User):
    """Says its prompts one per trial from the second on; warns when the robot gets too close."""

    Params = ChecklistParams

    def __init__(self, params: ChecklistParams, context) -> None:
        super().__init__(params, context)
        for i, text in enumerate(params.prompts):
            if not text.strip():
                raise ComponentError("a prompt must not be blank", f"prompts.{i}")
        self.radius = {o.name: o.radius for o in context.environment.obstacles}
        self.warned: set[str] = set()
        self.replies: list[str] = []

    def before_trial(self, trial: int) -> list[str]:
        self.warned = set()
        i = trial - 2
        return [self.params.prompts[i]] if 0 <= i < len(self.params.prompts) else []

    def observe(self, observation) -> list[str]:
        if self.params.warn_distance is None:
            return []
        for name, distance in observation.distances.items():
            if distance - self.radius[name] < self.params.warn_distance and name not in self.warned:
                self.warned.add(name)
                return [f"Careful with the {name}!"]
        return []

    def wants_more(self, trial: int) -> bool:
        return trial <= len(self.params.prompts) + 1

    def tell(self, reply: str) -> None:
        self.replies.append(reply)
