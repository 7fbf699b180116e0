"""Deterministic fake components, registered as a plugin module in tests."""

from __future__ import annotations

import time

import numpy as np
from pydantic import Field

from chatmpc_core import Action, Controller, Intent, IntentExtractor, ParameterSpec, Params, User, hookimpl


class ProportionalParams(Params):
    gain0: float = Field(0.5, description="Initial gain.")
    think_ms: float = Field(0.0, description="Pretend solve time per step.")


class Proportional(Controller):
    """u = -gain * position - velocity, clipped: reaches the goal; θ = [gain]."""

    Params = ProportionalParams

    def __init__(self, params, context):
        super().__init__(params, context)
        self.gain = params.gain0
        self.calls: list[float] = []

    def parameters(self):
        return [ParameterSpec("gain", self.params.gain0, 0.05, 2.0)]

    def set_theta(self, theta, x):
        self.gain = theta["gain"]

    def reset(self, x0):
        self.calls = []

    def act(self, x):
        if self.params.think_ms:
            time.sleep(self.params.think_ms / 1e3)
        self.calls.append(self.gain)
        goal = np.asarray(self.context.environment.goal)
        u = np.clip(-self.gain * (x[:2] - goal) - 1.5 * x[2:], -1, 1)
        return Action(u=u, solve_time_ms=0.01)


class InterruptingParams(Params):
    at_step: int = 5
    trial: int = 2


class Interrupting(User):
    """Presses Ctrl-C at a given step of a given trial."""

    Params = InterruptingParams

    def observe(self, obs):
        if obs.trial == self.params.trial and obs.step == self.params.at_step:
            raise KeyboardInterrupt
        return []


@hookimpl
def register_controllers(register):
    register("proportional", Proportional)
    register("faulty", Faulty)


@hookimpl
def register_users(register):
    register("interrupting", Interrupting)


class FaultyParams(ProportionalParams):
    fault: str = "raise"
    at_steps: list[int] = []


class Faulty(Proportional):
    """The proportional controller, faulting at given steps: it raises, returns NaN or a u of
    the wrong shape."""

    Params = FaultyParams

    def __init__(self, params, context):
        super().__init__(params, context)
        self.step = 0

    def reset(self, x0):
        super().reset(x0)
        self.step = 0

    def act(self, x):
        action = super().act(x)
        k, self.step = self.step, self.step + 1
        if k not in self.params.at_steps:
            return action
        if self.params.fault == "raise":
            raise RuntimeError(f"controller broke at step {k}")
        if self.params.fault == "nan":
            return Action(u=np.array([np.nan, 0.0]), solve_time_ms=0.01)
        return Action(u=np.zeros(3), solve_time_ms=0.01)


class BadMarker(IntentExtractor):
    """Understands every prompt as a marker for a parameter nobody has."""

    def extract(self, prompt):
        return Intent(prompt, "bogus", {"no_such_parameter": 1}, 0.9, True)


@hookimpl
def register_extractors(register):
    register("bad_marker", BadMarker)
