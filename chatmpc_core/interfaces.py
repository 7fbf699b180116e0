"""The parts of the ChatMPC loop (paper §II): plant, controller, intent extractor, updater, user.

Every component is built as ``Component(params, context)``: ``params`` is an instance of the
component's own pydantic ``Params`` model (validated from its YAML block), ``context`` holds what
was built before it (environment, plant, the controller's parameters θ).
"""

from __future__ import annotations

import math
import zlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict


class Params(BaseModel):
    """Base of every component's parameters: unknown fields are errors, not silently ignored, and
    floats are finite (NaN and ±inf refused) unless a field says otherwise (``fields.Bound``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Component:
    """Base of all components: holds the validated parameters.

    ``requires`` maps the kind of another component of the experiment (``"plant"``, ...) to the
    capability protocol it must satisfy (e.g. ``{"plant": LinearModelPlant}``); the builder checks
    it before this component is constructed and names both components when it does not hold."""

    Params: ClassVar[type[Params]] = Params
    requires: ClassVar[Mapping[str, type]] = {}

    def __init__(self, params: Params, context: "Context") -> None:
        self.params = params
        self.context = context


# --- the world ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Obstacle:
    """A disc in the plane. ``recognized``: whether the controller's sensors know about it."""

    name: str
    center: tuple[float, float]
    radius: float
    recognized: bool = True


@dataclass(frozen=True)
class Environment:
    """What the experiment takes place in: obstacles and the goal region (a disc)."""

    obstacles: tuple[Obstacle, ...] = ()
    goal: tuple[float, float] = (0.0, 0.0)
    goal_tolerance: float = 0.1

    @property
    def recognized(self) -> tuple[Obstacle, ...]:
        return tuple(o for o in self.obstacles if o.recognized)


# --- θ -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParameterSpec:
    """One named controller parameter θ_i: its initial value θ0_i and the designer's bounds."""

    name: str
    initial: float
    lower: float = -math.inf
    upper: float = math.inf
    description: str = ""

    def __post_init__(self) -> None:
        if not self.lower <= self.initial <= self.upper:
            raise ValueError(
                f"parameter {self.name!r}: initial value {self.initial} is outside its bounds "
                f"[{self.lower}, {self.upper}]"
            )

    def clamp(self, value: float) -> float:
        return min(max(value, self.lower), self.upper)


Theta = Mapping[str, float]
Marker = Mapping[str, int]
"""An update marker s ∈ {-1, 0, +1}^q, addressed by parameter name; absent names mean 0."""


@dataclass(frozen=True)
class Option:
    """One answer to a clarifying question: what it is called, the marker it applies, and the
    words that choose it ("more", "further", "first", ...; compared in lower case)."""

    label: str
    marker: dict[str, int]
    answers: tuple[str, ...] = ()


@dataclass(frozen=True)
class Clarification:
    """A question the interpreter asks back instead of guessing (θ stays until it is answered)."""

    question: str
    options: tuple[Option, ...]


@dataclass(frozen=True)
class Intent:
    """What an extractor understood of a prompt.

    ``marker`` may set several components at once ({vase: -1, toy: +1}). With a
    ``clarification`` the extractor could not tell its options apart: the interpreter changes
    nothing and asks the question; the person's next words pick an option.
    """

    prompt: str
    name: str | None
    marker: dict[str, int]
    confidence: float
    understood: bool
    description: str = ""
    clarification: Clarification | None = None

    @classmethod
    def not_understood(cls, prompt: str, confidence: float = 0.0) -> "Intent":
        return cls(prompt=prompt, name=None, marker={}, confidence=confidence, understood=False)

    @classmethod
    def asking(cls, prompt: str, clarification: Clarification, confidence: float = 0.0) -> "Intent":
        """The answer of an extractor that cannot decide between ``clarification.options``."""
        return cls(
            prompt=prompt, name=None, marker={}, confidence=confidence, understood=False,
            clarification=clarification,
        )


# --- components ----------------------------------------------------------------------------------


class Plant(Component, ABC):
    """P: x(k+1) = f(x(k), u(k)), z(k) = g(x(k), u(k)), step interval ``dt`` (Δt)."""

    dt: float

    @property
    @abstractmethod
    def input_dim(self) -> int:
        """How many numbers u(k) has: the runtime refuses a controller output of another shape.
        A plant declares it as a class attribute (``input_dim = 2``) or a property."""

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
    """f_int: prompt → update marker s ∈ {-1,0,+1}^q. Unknown prompts give the zero marker."""

    @abstractmethod
    def extract(self, prompt: str) -> Intent:
        """Classify one prompt."""


@dataclass(frozen=True)
class UpdaterState:
    """Everything the updater needs to go on: θ(τ), η(τ) and the last non-zero marker per θ_i."""

    theta: dict[str, float]
    eta: dict[str, float]
    last_sign: dict[str, int]


class ParameterUpdater(Component, ABC):
    """f_up: θ(τ+1) = θ(τ) + s(τ) ⊙ η(τ), η decayed by γ on flips, θ clamped to its bounds."""

    @abstractmethod
    def initial(self, specs: Sequence[ParameterSpec]) -> UpdaterState:
        """The state before any prompt: θ(0) = θ0, η(0) = η0."""

    @abstractmethod
    def update(self, state: UpdaterState, marker: Marker) -> UpdaterState:
        """One step of the update law; must return a state with θ inside its bounds."""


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


# --- capabilities: what a component may require of another (``Component.requires``) ----------------
#
# Each is a protocol: a component has the capability when it has these members; nothing needs to
# inherit from them. The first line of each docstring is how errors name the capability.


@runtime_checkable
class LinearModelPlant(Protocol):
    """a plant with a linear model (``linear_model() -> (A, B)``, the position in the first two states)

    x(k+1) = A x(k) + B u(k) exactly, with the same Δt as the plant's ``dt``."""

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]: ...


@runtime_checkable
class KinematicModelPlant(Protocol):
    """a plant with a kinematic model (``kinematic_model()`` with ``dt``, ``wheelbase``, ``steer_bound``)

    A car-like plant: the state is [x, y, heading ψ, speed v], the input the steering angle δ."""

    def kinematic_model(self) -> Any: ...


@runtime_checkable
class ThetaUser(Protocol):
    """a user that knows the θ it wants (``set_theta(θ)``, ``satisfied()``)

    Such a user can be run without a plant: told θ, it says what it wants changed."""

    def set_theta(self, theta: Theta) -> None: ...

    def satisfied(self) -> bool: ...


@runtime_checkable
class ExplainingUser(Protocol):
    """a user that says which marker it means (``meant``, ``utterances``, ``log``, ``prompts``)

    ``meant``: the marker of its last round (None when silent); ``utterances``: that round's
    (sentence, one-hot marker) pairs; ``log``: every such pair so far; ``prompts``: the rounds
    it spoke in so far."""

    meant: dict[str, int] | None
    utterances: list[tuple[str, dict[str, int]]]
    log: list[tuple[str, dict[str, int]]]
    prompts: int


@dataclass(frozen=True)
class BatchRule:
    """What a θ user wants, said so that many of them can be simulated at once.

    ``assumption`` is the paper's: 1, it asks for -sgn(θ_i - θ*_i) on every parameter every
    round (the gradient oracle of Theorem 1); 2, it is silent about θ_i inside
    [θ*_i - ε_i, θ*_i + ε_i] (Theorem 2). It speaks as :func:`chatmpc_core.simulated.batch_marker`
    says, with ``choose``, ``p_missing`` and ``p_wrong``."""

    assumption: Literal[1, 2]
    choose: str
    p_missing: float
    p_wrong: float


@runtime_checkable
class VectorisableUser(ThetaUser, ExplainingUser, Protocol):
    """a simulated user that can be vectorised (``batch_rule(params)``: the rule it follows)

    It holds θ* (and ε) and decides from θ alone; the sweep's vectorised engine runs many such
    users at once by the rule. A subclass that changes what is said overrides ``batch_rule``
    (None: run it one by one)."""

    @classmethod
    def batch_rule(cls, params: Params) -> BatchRule | None: ...


def capability_text(protocol: type) -> str:
    """How errors name a capability: the first line of its docstring."""
    doc = (protocol.__doc__ or protocol.__name__).strip()
    return doc.splitlines()[0]


# --- build context -------------------------------------------------------------------------------


@dataclass
class Context:
    """What a component may use when it is built."""

    environment: Environment = field(default_factory=Environment)
    seed: int = 0
    base_dirs: tuple[Path, ...] = ()
    """Folders relative paths in the config are looked up in (the config file's first)."""
    roots: tuple[Path, ...] | None = None
    """Folders the config's paths (``fields.ConfigPath``) must lie in; None: not confined."""
    plant: Plant | None = None
    """The experiment's plant, once built (controllers and users are built after it)."""
    parameters: tuple[ParameterSpec, ...] = ()
    """The controller's θ specs, once it is built (extractors, updaters and users see them)."""
    extras: dict[str, Any] = field(default_factory=dict)
    builder: Any = None
    """The :class:`~chatmpc_core.builder.ComponentBuilder` that builds this experiment's
    components; None: the process's default (components built by hand, in tests)."""

    def component_builder(self):
        if self.builder is not None:
            return self.builder
        from chatmpc_core.builder import default_builder

        return default_builder()

    def entry(self, kind: str, type_name: str):
        """The registry entry of ``type_name`` (``name`` or ``name@distribution``); KeyError
        with a message listing what exists."""
        return self.component_builder().entry(kind, type_name)

    def build(self, kind: str, block: Mapping[str, Any], field: str | None = None, **overrides: Any):
        """Build a component a component needs (e.g. an extractor's language-model backend)
        from its block ``{type: NAME, ...}``, which sits at ``field`` of this component's block.
        The config's faults are raised as ComponentError at ``field.…``, the plugin's own as
        PluginError."""
        path = ("", *field.split(".")) if field else ("",)
        return self.component_builder().build(kind, block, self, path=path, **overrides)

    def resolve(self, path: str | Path) -> Path:
        """A path from the config, relative to the config file that named it."""
        from chatmpc_core.resources import bundled

        if bundled(path) is not None:
            return bundled(path)
        p = Path(path).expanduser()
        if p.is_absolute():
            return p
        for base in self.base_dirs:
            if (base / p).exists():
                return base / p
        return (self.base_dirs[0] / p) if self.base_dirs else p

    def rng(self, salt: str) -> np.random.Generator:
        """A generator seeded from the run's seed and a component-specific salt."""
        return np.random.default_rng([self.seed, zlib.crc32(salt.encode("utf-8"))])
