"""The parts of the ChatMPC loop (paper §II): plant, controller, intent extractor, updater, user.

Every component is built as ``Component(params, context)``: ``params`` is an instance of the
component's own pydantic ``Params`` model (validated from its YAML block), ``context`` holds what
was built before it (environment, plant, the controller's parameters θ).
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from chatmpc_core.api.errors import PluginAPIDeprecation
from chatmpc_core.api.params import Params
from chatmpc_core.api.world import Intent, Marker, Obstacle, ParameterSpec, Target, Theta


class Component:
    """Base of all components: holds the validated parameters.

    ``requires`` maps the kind of another component of the experiment (``"plant"``, ...) to the
    capability protocol it must satisfy (e.g. ``{"plant": LinearModelPlant}``); the builder checks
    it before this component is constructed and names both components when it does not hold."""

    Params: ClassVar[type[Params]] = Params
    requires: ClassVar[Mapping[str, type]] = {}

    def __init__(self, params: Params, context: Any) -> None:
        self.params = params
        self.context = context


# --- components ----------------------------------------------------------------------------------


class Plant(Component, ABC):
    """P: x(k+1) = f(x(k), u(k)), z(k) = g(x(k), u(k)), step interval ``dt`` (Δt)."""

    dt: float

    @property
    def input_dim(self) -> int:
        """How many numbers u(k) has: the runtime refuses a controller output of another shape.
        A plant declares it as a class attribute (``input_dim = 2``) or a property.

        Plugin API 1.0 had no ``input_dim``: a plant that declares none gets it derived from its
        linear model (the columns of B), with a DeprecationWarning naming the plant; declaring it
        is required from plugin API 2.0 (docs/plugins.md, compatibility policy)."""
        dim = self.__dict__.get("_derived_input_dim")
        if dim is None:
            dim = derive_input_dim(self)
            self.__dict__["_derived_input_dim"] = dim
        return dim

    @abstractmethod
    def reset(self) -> np.ndarray:
        """Put the plant in its initial state and return that state x(0)."""

    @abstractmethod
    def step(self, u: np.ndarray) -> np.ndarray:
        """Apply u(k) for one step Δt and return x(k+1)."""

    @abstractmethod
    def position(self, x: np.ndarray) -> np.ndarray:
        """Where the plant is in the plane (the part of z(k) the user watches)."""

    def path(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray, samples: int) -> np.ndarray:
        """Positions between x and x_next (``samples`` points, both ends included).

        The default is the straight segment; a plant whose motion between samples is not a
        segment overrides it, so collision checks see the continuous path.
        """
        t = np.linspace(0.0, 1.0, samples)[:, None]
        return (1 - t) * self.position(x) + t * self.position(x_next)

    def heading(self, x: np.ndarray) -> float | None:
        """Which way the plant faces in state x (radians in the plane's frame), or None where it
        has no heading (the default; for a point mass at rest, say). Shown by live views."""
        return None

    def safe_input(self, x: np.ndarray) -> np.ndarray:
        """The input applied for a step where the controller faulted (it raised, or returned a
        non-finite or wrong-shaped u). The default is zeros: no acceleration for an
        integrator, straight wheels for a car whose speed loop is inside the plant. A plant
        with a better way to hold still overrides it."""
        return np.zeros(self.input_dim)

    def events(self) -> dict | None:
        """What a simulator said about the last ``step`` (called by the runtime after each):
        ``{"collided_with": [names hit this step], "objects": {name: {"contact": bool,
        "displacement_m": float, "toppled": bool}}}``, ``objects`` cumulative since ``reset``;
        either key may be missing. The runtime adds ``collided_with`` to the trial's collisions
        and reports ``objects`` in the trial's summary. None (the default): nothing to say."""
        return None

    def render(self) -> np.ndarray | None:
        """An RGB frame of the simulator (H×W×3 uint8), or None where the plant cannot render
        (the default). Asked for only when a view or the record wants frames."""
        return None

    def close(self) -> None:
        """Release what the plant holds (a simulator, a window); called once the run is over."""


@dataclass
class Action:
    """A controller's answer for one step."""

    u: np.ndarray
    solve_time_ms: float
    fallback: str | None = None
    """None when the optimiser's answer is used; else which documented fallback produced u."""
    status: str = "optimal"
    plan: np.ndarray | None = None
    """Predicted positions over the horizon, for figures and diagnostics."""


class Controller(Component, ABC):
    """C_θ: the MPC law. It declares its named parameters θ; θ changes apply at the next step."""

    @abstractmethod
    def parameters(self) -> Sequence[ParameterSpec]:
        """The parameters θ this controller exposes to the interpreter."""

    @abstractmethod
    def set_theta(self, theta: Theta, x: np.ndarray) -> None:
        """Use θ from the next call of ``act`` on; ``x`` is the plant state when it arrives
        (a state-dependent reconfiguration, e.g. a virtual obstacle ahead of the car, needs it)."""

    @abstractmethod
    def reset(self, x0: np.ndarray) -> None:
        """Start a new episode from x0 (forget warm starts)."""

    @abstractmethod
    def act(self, x: np.ndarray) -> Action:
        """Compute u(k|k) for state x(k). Never raises on solver failure: use a fallback."""

    def obstacles(self) -> Sequence[Obstacle]:
        """Obstacles the controller avoids now (recognised and virtual), for figures."""
        return self.context.environment.recognized

    def describe_change(self, name: str, before: float, after: float) -> str | None:
        """What θ_name going from ``before`` to ``after`` means in the world, in plain words for
        the interpreter's reply ("may approach the vase faster and closer"); None: say nothing.
        Called from the interpreter's thread; must not change the controller."""
        return None


class IntentExtractor(Component, ABC):
    """f_int: prompt → update marker s ∈ {-1,0,+1}^q. Unknown prompts give the zero marker.

    Declared capabilities (read by the interpreter and ``eval-intents``; defaults: not said):
    ``intents``, the intents it answers (``IntentSpec``: name, marker, examples), where it has a
    fixed set; ``time_budget_s``, its own time budget per prompt; ``build_seconds``, how long
    building it took (loading and embedding); ``trainable``, it learns a model of its intents
    that :meth:`train` can learn anew (``chatmpc train-intents``)."""

    intents: Sequence[Any] = ()
    time_budget_s: float | None = None
    build_seconds: float | None = None
    trainable: bool = False

    @abstractmethod
    def extract(self, prompt: str) -> Intent:
        """Classify one prompt."""

    def train(self, force: bool = False) -> dict:
        """A ``trainable`` extractor's model: learned anew with ``force``, else the one it was
        built with (read back or learned on first use). Returns a JSON-ready account of it."""
        raise NotImplementedError(f"{type(self).__name__} learns no model of its intents")


@dataclass(frozen=True)
class UpdaterState:
    """Everything the updater needs to go on: θ(τ), η(τ) and the last non-zero marker per θ_i.

    Plugin API 1.2 adds two optional parts: ``targets``, the standing numeric requests by
    parameter (:class:`Target`), and ``memory``, whatever else a law keeps (the robust law's
    record of where each sign was said, the trials' observations)."""

    theta: dict[str, float]
    eta: dict[str, float]
    last_sign: dict[str, int]
    targets: Mapping[str, Target] = field(default_factory=dict)
    memory: Mapping[str, Any] = field(default_factory=dict)


class ParameterUpdater(Component, ABC):
    """f_up: θ(τ+1) = θ(τ) + s(τ) ⊙ η(τ), η decayed by γ on flips, θ clamped to its bounds."""

    @abstractmethod
    def initial(self, specs: Sequence[ParameterSpec]) -> UpdaterState:
        """The state before any prompt: θ(0) = θ0, η(0) = η0."""

    @abstractmethod
    def update(self, state: UpdaterState, marker: Marker) -> UpdaterState:
        """One step of the update law; must return a state with θ inside its bounds."""

    def update_with_targets(self, state: UpdaterState, marker: Marker,
                            targets: Mapping[str, Target]) -> UpdaterState:
        """A prompt that also gave numbers (``Intent.targets``, plugin API 1.2). The default
        ignores them: ``update(state, marker)``. An updater that keeps standing requests stores
        them in the state's ``targets``."""
        return self.update(state, marker)

    def after_trial(self, state: UpdaterState, outcome: Mapping[str, Any]) -> UpdaterState | None:
        """Called after each trial with its outcome (``TrialStats.as_dict``: ``min_clearance``
        per object, ``theta``, ...; plugin API 1.2). An updater that keeps standing requests
        returns the state that moves θ towards them (and remembers what it saw); None (the
        default): nothing changes."""
        return None


@dataclass(frozen=True)
class Observation:
    """What a user sees at a control step (the evaluation output z and context)."""

    trial: int
    step: int
    time: float
    x: np.ndarray
    position: np.ndarray
    distances: dict[str, float]
    """Distance from the position to each obstacle's centre, by obstacle name."""


class User(Component, ABC):
    """U: an event-triggered source of prompts on a slow time scale."""

    def before_trial(self, trial: int) -> list[str]:
        """Prompts given between trials, before trial ``trial`` (1-based) starts."""
        return []

    def set_theta(self, theta: Theta) -> None:
        """The θ the controller runs with now, told before ``before_trial`` (simulated users
        that hold a θ* compare it with theirs; others ignore it)."""

    def observe(self, observation: Observation) -> list[str]:
        """Prompts given during a trial, having seen ``observation``; called every step."""
        return []

    def wants_more(self, trial: int) -> bool:
        """Whether trial ``trial`` should run, asked after ``before_trial`` (a person may stop)."""
        return True

    def tell(self, reply: str) -> None:
        """The interpreter's answer to the user's last prompt."""


__all__ = ['Component', 'Plant', 'Action', 'Controller', 'IntentExtractor', 'UpdaterState', 'ParameterUpdater', 'Observation', 'User']


def declares_input_dim(plant: Plant) -> bool:
    """Whether the plant's class declares ``input_dim`` itself (plugin API ≥ 1.1)."""
    return type(plant).input_dim is not Plant.input_dim


def derive_input_dim(plant: Plant, who: str | None = None) -> int:
    """``input_dim`` of a plant of plugin API 1.0, which declares none: the columns of its linear
    model's B. Warns (DeprecationWarning) naming the plant; TypeError where nothing tells."""
    who = who or f"plant {type(plant).__qualname__} ({type(plant).__module__})"
    model = type(plant).__dict__.get("linear_model") or next(
        (c.__dict__["linear_model"] for c in type(plant).__mro__ if "linear_model" in c.__dict__), None)
    if model is None:
        raise TypeError(f"{who} declares no input_dim and has no linear model to derive it from: "
                        "declare it (input_dim = N, how many numbers u(k) has)")
    dim = int(np.shape(model(plant)[1])[1])
    warnings.warn(
        f"{who} declares no input_dim (plugin API 1.0); using {dim} from its linear model. "
        f"Declare input_dim = {dim} in the plant's class: it is required from plugin API 2.0",
        PluginAPIDeprecation, stacklevel=3,
    )
    return dim
