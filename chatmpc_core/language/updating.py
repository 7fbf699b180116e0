"""The sign-step update law shared by the bundled updaters (paper eqs. (3)-(4), Remark 1).

θ_i(τ+1) = clamp(θ_i(τ) + s_i(τ) η_i(τ)), with η_i multiplied by γ_i on a flip. The law runs
in a coordinate ``y = forward(θ)``: the identity for the additive updater, ``log`` for the
multiplicative one (so θ_i ← η_i^{s_i} θ_i and the convergence theory carries over).

The law is written once, as a :class:`SignStepLaw`: the updater classes apply it to one θ, the
sweep's vectorised engine to many at once (:meth:`SignStepLaw.batch`), with the same float
operations, so both give the same bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, ClassVar, Literal, Mapping, Sequence

import numpy as np

from pydantic import Field

from chatmpc_core.api.errors import ComponentError
from chatmpc_core.language import targets as standing
from chatmpc_core.language.robust import Memory, RobustRule, robust_one
from chatmpc_core.api.interfaces import (
    Marker,
    ParameterSpec,
    ParameterUpdater,
    Params,
    UpdaterState,
)

PerParameter = float | dict[str, float]

FlipRule = Literal["last_nonzero", "previous"]
LawName = Literal["paper", "robust"]


class SignStepParams(Params):
    gamma: PerParameter = Field(
        0.5, description="Decay γ_i ∈ (0, 1) of the step on a flip; one value or per parameter."
    )
    flip_rule: FlipRule = Field(
        "last_nonzero",
        description="What a flip compares with: the last non-zero marker of that parameter "
        "(default; converges when prompts about different parameters interleave) or the "
        "previous marker literally, as written in the paper (s_i(τ)·s_i(τ-1) = -1).",
    )
    law: LawName = Field(
        "paper",
        description="'paper': the paper's sign-step law (default). 'robust': the same law that "
        "takes back a misunderstood prompt (docs/theory.md, Theorems R1-R2).",
    )
    double_flip_decay: float = Field(
        0.5, ge=0.5, lt=1.0,
        description="robust law: the decay δ ∈ [½, 1) of a flip that follows a flip (the "
        "paper's γ else); its bound holds for δ ≤ γ^(1/⌈1/γ⌉), always for the default ½.",
    )
    eta_min: PerParameter | None = Field(
        None, description="robust law: the smallest step (a factor for the multiplicative "
        "updater); default none. Its bound needs eta_min no larger than the tolerance width.",
    )
    eta_max: PerParameter | None = Field(
        None, description="robust law: the largest step a refuted prompt's step grows back to; "
        "default eta0.",
    )
    standing_targets: bool = Field(
        False,
        description="Keep a prompt's numbers (\"at least 1.5 m from the vase\") as standing "
        "requests: after each trial, move θ until the trial's output meets them.",
    )
    away: PerParameter | None = Field(
        None, description="standing targets: the marker direction that keeps more distance (-1 "
        "for cbf_mpc's decay rates); one value or per parameter. Default: read from the "
        "prompt's marker.",
    )
    target_margin: float = Field(
        0.05, ge=0.0, le=1.0,
        description="standing targets: aim this fraction of the limit inside it (0.05: 1.575 m "
        "for 'at least 1.5 m'), so that a slightly curved response still meets it.",
    )



def _same(value):
    return value


def _scale(eta, gamma):
    return gamma * eta


def _elementwise(fn: Callable, nin: int) -> Callable:
    """``fn`` (a float function from ``math``) over float arrays, element by element: numpy's
    own log and exp may differ from libm's in the last bit."""
    ufunc = np.frompyfunc(fn, nin, 1)
    return lambda *arrays: ufunc(*arrays).astype(float)


@dataclass(frozen=True)
class SignStepLaw:
    """θ_i ← clamp(inverse(forward(θ_i) + s_i step_size(η_i))), η_i ← decayed(η_i, γ_i) on a flip.

    ``log``: the coordinate is log θ (the theory's bounds then hold for log θ). ``on_arrays``:
    the four functions give floats' bits on float arrays too (else they are applied element by
    element)."""

    forward: Callable[[float], float]
    inverse: Callable[[float], float]
    step_size: Callable[[float], float]
    decayed: Callable[[float, float], float]
    log: bool = False
    on_arrays: bool = True

    def one(self, theta: float, eta: float, last: int, s: int, gamma: float, spec: ParameterSpec,
            previous: bool) -> tuple[float, float, int]:
        """One parameter's (θ, η, last sign) after marker ``s``."""
        if s * last == -1:
            eta = self.decayed(eta, gamma)
        if s != 0:
            theta = spec.clamp(self.inverse(self.forward(theta) + s * self.step_size(eta)))
        if s != 0 or previous:
            last = s
        return theta, eta, last

    def batch(self, theta: np.ndarray, eta: np.ndarray, last: np.ndarray, s: np.ndarray,
              gamma: np.ndarray, lower: np.ndarray, upper: np.ndarray, previous: bool):
        """:meth:`one` for arrays (N, q): new (θ, η, last sign) and where a flip decayed η.
        ``theta`` and ``eta`` are updated in place (and returned)."""
        forward, inverse, step_size, decayed = (
            (self.forward, self.inverse, self.step_size, self.decayed) if self.on_arrays
            else (_elementwise(self.forward, 1), _elementwise(self.inverse, 1),
                  _elementwise(self.step_size, 1), _elementwise(self.decayed, 2))
        )
        flip = s * last == -1
        if flip.any():
            eta[flip] = decayed(eta[flip], gamma[flip])
        moved = s != 0
        y = forward(theta[moved]) + s[moved] * step_size(eta[moved])
        theta[moved] = np.minimum(np.maximum(inverse(y), lower[moved]), upper[moved])
        last = s if previous else np.where(moved, s, last)
        return theta, eta, last, flip


ADDITIVE_LAW = SignStepLaw(_same, _same, _same, _scale)
LOG_LAW = SignStepLaw(math.log, math.exp, math.log, pow, log=True, on_arrays=False)


class SignStepUpdater(ParameterUpdater):
    """Base of updaters that follow the sign-step law in some coordinate: ``law`` declares it,
    and the sweep's vectorised engine runs the same law for many users at once. A subclass that
    changes ``update`` sets ``law = None`` (it is then run one by one)."""

    law: ClassVar[SignStepLaw | None] = ADDITIVE_LAW
    robust: dict[str, RobustRule] | None = None
    """The robust law's rules per parameter (``law: robust``); None: the paper's law."""

    def check_spec(self, spec: ParameterSpec) -> None:
        """Raise ComponentError if this updater cannot move ``spec`` (e.g. log of a bound ≤ 0)."""

    def initial(self, specs: Sequence[ParameterSpec]) -> UpdaterState:
        self.specs = {s.name: s for s in specs}
        for spec in specs:
            self.check_spec(spec)
        self.eta0 = self._per_parameter("eta0", self.params.eta0)
        self.gamma = self._per_parameter("gamma", self.params.gamma)
        for name, g in self.gamma.items():
            if not 0.0 < g < 1.0:
                raise ComponentError(f"gamma for {name!r} must be in (0, 1), got {g}", "gamma")
        self.robust = self._robust_rules() if self.params.law == "robust" else None
        self.away = self._away()
        return UpdaterState(
            theta={s.name: s.initial for s in specs},
            eta=dict(self.eta0),
            last_sign={s.name: 0 for s in specs},
        )

    @property
    def vector_law(self) -> SignStepLaw | None:
        """The law the sweep's vectorised engine may run for this updater (None: run it one by
        one): the class's law, except for the robust law, which keeps walls per user."""
        return None if self.params.law == "robust" else type(self).law

    def _robust_rules(self) -> dict[str, RobustRule]:
        unit = 1.0 if self.law is not None and self.law.log else 0.0  # factors > 1, steps > 0
        low = self._per_parameter("eta_min", self.params.eta_min) if self.params.eta_min is not None else {}
        high = self._per_parameter("eta_max", self.params.eta_max) if self.params.eta_max is not None else dict(self.eta0)
        for name in self.specs:
            if name in low and not unit < low[name] <= self.eta0[name]:
                raise ComponentError(f"eta_min for {name!r} must be in ({unit:g}, eta0 = "
                                     f"{self.eta0[name]:g}], got {low[name]:g}", "eta_min")
            if high[name] < self.eta0[name]:
                raise ComponentError(f"eta_max for {name!r} must be at least eta0 = "
                                     f"{self.eta0[name]:g}, got {high[name]:g}", "eta_max")
        return {n: RobustRule(self.params.double_flip_decay, low.get(n), high[n]) for n in self.specs}

    def _away(self) -> dict[str, int]:
        if self.params.away is None:
            return {}
        away = self._per_parameter("away", self.params.away)
        bad = {k: v for k, v in away.items() if v not in (-1.0, 1.0)}
        if bad:
            raise ComponentError(f"away must be -1 or +1, got {bad}", "away")
        return {k: int(v) for k, v in away.items()}

    def _per_parameter(self, field: str, value: PerParameter) -> dict[str, float]:
        if not isinstance(value, Mapping):
            return {name: float(value) for name in self.specs}
        unknown = sorted(set(value) - set(self.specs))
        if unknown:
            raise ComponentError(
                f"unknown parameter(s) {', '.join(unknown)}; the controller has "
                f"{', '.join(self.specs)}",
                field,
            )
        missing = sorted(set(self.specs) - set(value))
        if missing:
            raise ComponentError(f"no value for parameter(s) {', '.join(missing)}", field)
        return {name: float(value[name]) for name in self.specs}

    def update(self, state: UpdaterState, marker: Marker) -> UpdaterState:
        unknown = sorted(set(marker) - set(self.specs))
        if unknown:
            raise ValueError(f"marker names unknown parameter(s): {', '.join(unknown)}")
        theta, eta, last = dict(state.theta), dict(state.eta), dict(state.last_sign)
        law, previous = self.law, self.params.flip_rule == "previous"
        robust = self.robust
        walls = dict(state.memory.get("robust", {}))
        for name, spec in self.specs.items():
            s = int(marker.get(name, 0))
            if s not in (-1, 0, 1):
                raise ValueError(f"marker for {name!r} must be -1, 0 or +1, got {s}")
            if robust is None:
                theta[name], eta[name], last[name] = law.one(
                    theta[name], eta[name], last[name], s, self.gamma[name], spec, previous
                )
            else:
                theta[name], eta[name], last[name], walls[name], _ = robust_one(
                    law, theta[name], eta[name], last[name], walls.get(name, Memory()), s,
                    self.gamma[name], robust[name], spec, previous,
                )
        memory = {**state.memory, "robust": walls} if robust is not None else dict(state.memory)
        # A prompt about a parameter replaces its standing request.
        targets = {k: v for k, v in state.targets.items() if not marker.get(k)}
        return UpdaterState(theta=theta, eta=eta, last_sign=last, targets=targets, memory=memory)

    def update_with_targets(self, state: UpdaterState, marker: Marker, targets) -> UpdaterState:
        """With ``standing_targets``: keep the prompt's numbers as standing requests and move θ
        towards them (chatmpc_core.language.targets); without: the marker alone."""
        if not self.params.standing_targets:
            return self.update(state, marker)
        return standing.request(self, state, marker, targets)

    def after_trial(self, state: UpdaterState, outcome) -> UpdaterState | None:
        """With ``standing_targets``: remember the trial's (θ, z) and move θ towards the standing
        requests that the trial did not meet (secant or bisection within the bounds)."""
        if not self.params.standing_targets:
            return None
        return standing.after_trial(self, state, outcome)
