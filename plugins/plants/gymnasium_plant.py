"""A registered Gymnasium environment as the plant: the simulator is the world.

``type: gymnasium`` runs any environment id from Gymnasium's registry. An *adapter* says how the
environment and ChatMPC meet: the plant state the controller needs from the observation, the
environment's action from the controller's u, the simulator's own crash and contact flags as
``events()``, and the model the controller predicts with (``kinematic_model()`` for ``mppi``,
``linear_model()`` for ``cbf_mpc``). The controller keeps its own model, so model mismatch is
real: whatever the simulator does beyond that model is the world's.

The adapter is a :class:`GymAdapter` subclass named by a dotted path (``adapter:
package.module:Class``) with its fields under ``options`` (validated against its ``Options``
model), or, without ``adapter``, the built-in :class:`ObservationAdapter`, configured in YAML
alone (observation indices, an affine action map, an info key that means a crash).

After the environment ends its episode (``terminated`` or ``truncated``) the plant does not step
it again: it holds the last state until the trial ends (Gymnasium leaves a step after the end
undefined). A simulator that raises while stepping ends the trial with an ``error`` event (the
runtime's documented fallback); a frame that cannot be rendered is None, and physics goes on.

Gymnasium and the simulators are imported only when a plant is built (``pip install
'chatmpc[sim]'``), never when the plugin module is loaded.
"""

from __future__ import annotations

import difflib
import importlib
from typing import Any

import numpy as np
from pydantic import Field, ValidationError, field_validator

from chatmpc_core import ComponentError, Params, Plant, hookimpl
from chatmpc_plugins.plants.gymnasium_adapters import GymAdapter, ObservationAdapter

__all__ = ["GymAdapter", "GymnasiumParams", "GymnasiumPlant", "ObservationAdapter", "load_adapter", "make_env"]

SIM_HINT = "install the simulator extra: pip install 'chatmpc[sim]'"


class GymnasiumParams(Params):
    env_id: str = Field(
        description="A registered Gymnasium environment id (``module:id`` imports the module first)."
    )
    modules: list[str] = Field(
        default_factory=list,
        description="Modules imported before the id is looked up (they register environments).",
    )
    make: dict[str, Any] = Field(
        default_factory=dict, description="Keyword arguments of gymnasium.make (e.g. a config)."
    )
    adapter: str | None = Field(
        None,
        description="Dotted path (``package.module:Class``) of a GymAdapter; none: the "
        "built-in observation adapter, configured by ``options``.",
    )
    options: dict[str, Any] = Field(
        default_factory=dict, description="The adapter's fields (its Options model)."
    )
    dt: float | None = Field(
        None, gt=0, description="Step interval Δt in seconds; none: the adapter's (from the environment)."
    )
    seed: int | None = Field(
        None, ge=0, description="Seed of the environment's first reset; none: from the run's seed."
    )
    render: bool = Field(
        True,
        description="Create the environment with render_mode rgb_array, so that views and the "
        "record can ask for frames (rendered only when asked).",
    )

    @field_validator("env_id")
    @classmethod
    def _some_id(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("name a registered Gymnasium environment id")
        return value


def load_adapter(path: str | None) -> type[GymAdapter]:
    """The adapter class at ``package.module:Class`` (or ``package.module.Class``)."""
    if path is None:
        return ObservationAdapter
    module_name, sep, attr = path.partition(":")
    if not sep:
        module_name, _, attr = path.rpartition(".")
    if not module_name or not attr:
        raise ComponentError(f"{path!r} is not a dotted path package.module:Class", "adapter")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ComponentError(f"cannot import {module_name!r} ({exc})", "adapter") from None
    cls = getattr(module, attr, None)
    if not (isinstance(cls, type) and issubclass(cls, GymAdapter)):
        raise ComponentError(f"{path!r} is not a GymAdapter subclass", "adapter")
    return cls


def make_env(params: GymnasiumParams, kwargs: dict[str, Any]):
    """``gymnasium.make`` of the configured id, with errors that name the field at fault."""
    try:
        import gymnasium
    except ImportError:
        raise ComponentError(f"Gymnasium is not installed; {SIM_HINT}", "env_id") from None
    for i, name in enumerate(params.modules):
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ComponentError(f"cannot import {name!r} ({exc}); {SIM_HINT}", f"modules.{i}") from None
    module, sep, env_id = params.env_id.rpartition(":")
    if sep:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ComponentError(f"cannot import {module!r} ({exc}); {SIM_HINT}", "env_id") from None
    registry = gymnasium.envs.registration.registry
    if env_id not in registry:
        close = difflib.get_close_matches(env_id, list(registry), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else (
            "; list its module under modules if it registers the id on import")
        raise ComponentError(f"unknown Gymnasium environment {env_id!r}{hint}", "env_id")
    render_mode = "rgb_array" if params.render else None
    try:
        return gymnasium.make(env_id, render_mode=render_mode, **kwargs)
    except TypeError as exc:  # a keyword the environment does not take
        raise ComponentError(f"gymnasium.make({env_id!r}) refused it: {exc}", "make") from None


class GymnasiumPlant(Plant):
    """A Gymnasium environment stepped by ChatMPC's controller through an adapter."""

    Params = GymnasiumParams

    def __init__(self, params: GymnasiumParams, context) -> None:
        super().__init__(params, context)
        adapter_cls = load_adapter(params.adapter)
        try:
            options = adapter_cls.Options.model_validate(params.options)
        except ValidationError as exc:
            err = exc.errors(include_url=False)[0]
            where = ".".join(str(p) for p in err["loc"])
            message = "unknown field" if err["type"] == "extra_forbidden" else err["msg"]
            raise ComponentError(message, f"options.{where}" if where else "options") from None
        self.adapter = adapter_cls(options, context)
        # The plant has a model capability exactly when its adapter has it, so that the builder's
        # capability check (a controller's ``requires``) sees the adapter's, not a stand-in.
        self.__class__ = _VARIANTS[hasattr(self.adapter, "kinematic_model"),
                                   hasattr(self.adapter, "linear_model")]
        self.env = self._make()
        env_dt = self.adapter.dt(self.env)
        if params.dt is None and env_dt is None:
            raise ComponentError("give Δt: this adapter does not read it from the environment", "dt")
        if params.dt is not None and env_dt is not None and abs(params.dt - env_dt) > 1e-9:
            raise ComponentError(f"Δt {params.dt} differs from the environment's {env_dt}", "dt")
        self.dt = float(params.dt if params.dt is not None else env_dt)
        first = params.seed if params.seed is not None else int(context.rng("gymnasium").integers(2**31))
        self._seeds = iter(range(first, 2**63))
        self._done = False
        self.render_error: str | None = None
        """Why ``render`` gives no frames any more (it raised once), or None."""
        self._last_events: dict | None = None
        self.x: np.ndarray | None = None

    def _make(self):
        return make_env(self.params, self.adapter.make_kwargs(dict(self.params.make)))

    @property
    def input_dim(self) -> int:
        return int(self.adapter.input_dim)

    def reset(self) -> np.ndarray:
        """A new episode, seeded first + n for the n-th reset (so every trial differs and a run
        repeats). After ``close`` the environment is made again."""
        if self.env is None:
            self.env = self._make()
        obs, info = self.adapter.reset(self.env, next(self._seeds))
        self._done = False
        self.x = np.asarray(self.adapter.state(self.env, obs, info), dtype=float)
        return self.x.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        self._last_events = None
        if self._done:
            return self.x.copy()
        env = self.env
        action = self.adapter.action(np.asarray(u, dtype=float), self.x, env)
        obs, reward, terminated, truncated, info = env.step(action)
        self._done = bool(terminated or truncated)
        self.x = np.asarray(self.adapter.state(env, obs, info), dtype=float)
        self._last_events = self.adapter.events(env, obs, reward, terminated, truncated, info)
        return self.x.copy()

    def events(self) -> dict | None:
        """What the simulator said about the last step (see :meth:`GymAdapter.events`)."""
        return self._last_events

    def render(self) -> np.ndarray | None:
        """The simulator's RGB frame (H×W×3 uint8), or None where it does not render."""
        if not self.params.render or self.render_error is not None or self.env is None:
            return None
        try:
            frame = self.adapter.render(self.env)
        except Exception as exc:  # a frame is a view: physics goes on without it
            self.render_error = f"{type(exc).__name__}: {exc}"
            return None
        if frame is None:
            return None
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] not in (3, 4):
            return None
        return np.ascontiguousarray(frame[:, :, :3].astype(np.uint8, copy=False))

    def close(self) -> None:
        env, self.env = getattr(self, "env", None), None
        if env is not None:
            env.close()

    def position(self, x: np.ndarray) -> np.ndarray:
        return self.adapter.position(x)

    def heading(self, x: np.ndarray) -> float | None:
        return self.adapter.heading(x)

    def safe_input(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self.adapter.safe_input(x), dtype=float)


class _Kinematic:
    def kinematic_model(self):
        return self.adapter.kinematic_model()


class _Linear:
    def linear_model(self):
        return self.adapter.linear_model()


class _KinematicPlant(_Kinematic, GymnasiumPlant):
    """A Gymnasium environment whose adapter gives a kinematic model."""


class _LinearPlant(_Linear, GymnasiumPlant):
    """A Gymnasium environment whose adapter gives a linear model."""


class _BothPlant(_Kinematic, _Linear, GymnasiumPlant):
    """A Gymnasium environment whose adapter gives both models."""


_VARIANTS: dict[tuple[bool, bool], type[GymnasiumPlant]] = {
    (False, False): GymnasiumPlant, (True, False): _KinematicPlant,
    (False, True): _LinearPlant, (True, True): _BothPlant,
}


@hookimpl
def register_plants(register):
    register("gymnasium", GymnasiumPlant)
