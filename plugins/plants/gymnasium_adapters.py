"""Adapters between a Gymnasium environment and the ``gymnasium`` plant (docs/simulators.md).

:class:`GymAdapter` is the base an adapter class derives from (named in the plant's
``adapter``); :class:`ObservationAdapter` is the one used without ``adapter``: observation
indices, an affine action map and an info key that means a crash, all from YAML.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from chatmpc_core import ComponentError, Params


class GymAdapter:
    """How one Gymnasium environment and ChatMPC meet. Subclass it and name it in ``adapter``.

    Built as ``Adapter(options, context)``: ``options`` is the ``Options`` model validated from
    the plant's ``options`` block, ``context`` the build context (environment, seed). The ``env``
    its methods receive is the environment as ``gymnasium.make`` returned it (wrappers and all);
    ``env.unwrapped`` is the simulator itself. Override
    what differs; ``state`` and ``action`` have no useful default. To give the controller a model,
    define ``kinematic_model()`` or ``linear_model()``: the plant has the same capability exactly
    when its adapter has it."""

    Options: type[Params] = Params
    input_dim: int = 1

    def __init__(self, options: Params, context) -> None:
        self.options = options
        self.context = context

    def make_kwargs(self, make: dict[str, Any]) -> dict[str, Any]:
        """The keyword arguments of ``gymnasium.make`` from the plant's ``make`` block."""
        return make

    def dt(self, env) -> float | None:
        """Δt of one environment step, where the environment says it (None: the plant's ``dt``)."""
        return None

    def reset(self, env, seed: int | None) -> tuple[Any, dict]:
        """Start an episode; place the scene's objects here. Returns (observation, info)."""
        return env.reset(seed=seed)

    def state(self, env, observation, info: dict) -> np.ndarray:
        """The plant state x the controller sees."""
        raise NotImplementedError

    def action(self, u: np.ndarray, x: np.ndarray, env) -> Any:
        """The environment's action for the controller's u in state x."""
        raise NotImplementedError

    def events(self, env, observation, reward, terminated: bool, truncated: bool,
               info: dict) -> dict | None:
        """What the simulator says happened this step: ``collided_with`` (obstacle names hit
        this step) and ``objects`` (name → contact, displacement_m, toppled, since reset)."""
        return None

    def render(self, env) -> Any:
        """The environment's RGB frame (the plant checks its shape), or None."""
        return env.render()

    def position(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x[:2], dtype=float)

    def heading(self, x: np.ndarray) -> float | None:
        return None

    def safe_input(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(self.input_dim)


class ObservationOptions(Params):
    state: list[int] | None = Field(
        None, description="Indices of the flattened observation that form the state; none: all."
    )
    position: tuple[int, int] = Field((0, 1), description="Indices of the state's plane position.")
    heading: int | None = Field(None, description="Index of the state's heading (rad), if any.")
    input_dim: int = Field(1, ge=1, le=64, description="How many numbers u has.")
    action_scale: list[float] | None = Field(
        None, description="action = action_offset + action_scale · u (default: ones)."
    )
    action_offset: list[float] | None = Field(None, description="Default: zeros.")
    discrete: bool = Field(False, description="The action is the integer round(action[0]).")
    crash_key: str | None = Field(None, description="An info key whose truth means a crash.")
    crash_name: str = Field("collision", description="The obstacle name a crash is reported as.")
    linear_model: dict[str, list[list[float]]] | None = Field(
        None, description="{A: ..., B: ...}: the controller's linear model x+ = A x + B u."
    )


class ObservationAdapter(GymAdapter):
    """The YAML adapter: state from observation indices, an affine action, a crash info key."""

    Options = ObservationOptions

    def __init__(self, options: ObservationOptions, context) -> None:
        super().__init__(options, context)
        self.input_dim = options.input_dim
        n = options.input_dim
        self.scale = np.ones(n) if options.action_scale is None else np.asarray(options.action_scale, float)
        self.offset = np.zeros(n) if options.action_offset is None else np.asarray(options.action_offset, float)
        for name, value in (("action_scale", self.scale), ("action_offset", self.offset)):
            if value.shape != (n,):
                raise ComponentError(f"give {n} numbers (input_dim), not {value.size}", f"options.{name}")
        if options.linear_model is not None:
            try:
                A = np.asarray(options.linear_model["A"], float)
                B = np.asarray(options.linear_model["B"], float)
            except (KeyError, ValueError) as exc:
                raise ComponentError(f"give A and B as lists of rows ({exc})", "options.linear_model") from None
            if A.ndim != 2 or A.shape[0] != A.shape[1] or B.ndim != 2 or B.shape != (A.shape[0], n):
                raise ComponentError(
                    f"A must be square and B have A's rows and input_dim = {n} columns "
                    f"(A {A.shape}, B {B.shape})", "options.linear_model")
            model = (A, B)
            self.linear_model = lambda: model  # only then: the plant's capability follows it
        self._crashed = False

    def reset(self, env, seed):
        self._crashed = False
        return env.reset(seed=seed)

    def state(self, env, observation, info) -> np.ndarray:
        flat = np.asarray(observation, dtype=float).ravel()
        if self.options.state is None:
            return flat
        try:
            return flat[self.options.state]
        except IndexError:
            raise ComponentError(
                f"the observation has {flat.size} numbers; index out of range", "options.state"
            ) from None

    def action(self, u, x, env):
        a = self.offset + self.scale * np.asarray(u, float)
        if self.options.discrete:
            return int(round(float(a[0])))
        space = getattr(env, "action_space", None)
        low, high = getattr(space, "low", None), getattr(space, "high", None)
        if low is not None and high is not None:
            a = np.clip(a, low, high).astype(getattr(space, "dtype", None) or float)
        return a

    def events(self, env, observation, reward, terminated, truncated, info):
        key = self.options.crash_key
        if key is None:
            return None
        crashed = bool(info.get(key, False))
        new, self._crashed = crashed and not self._crashed, self._crashed or crashed
        return {"collided_with": [self.options.crash_name]} if new else None

    def position(self, x):
        i, j = self.options.position
        return np.array([x[i], x[j]], dtype=float)

    def heading(self, x):
        return None if self.options.heading is None else float(x[self.options.heading])
