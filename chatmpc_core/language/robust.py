"""The robust sign-step law: the paper's law that takes back a misunderstood prompt.

With the paper's law one prompt read with the wrong sign flips the marker twice (the wrong prompt
and the next right one), so the step shrinks by γ² for good, and a person far from what they want
then needs many more prompts: docs/theory.md measures 57 % of noisy users converging. The robust
law keeps, per parameter, where each sign was said and the law's state before it (a **wall**):
where a user said "lower" θ lies above what they want, where they said "raise" below it. A
noiseless user never contradicts a wall, so in its noiseless runs the law takes exactly the
paper's law's prompts, but for one rule (the tentative refutation below visits other θ, not
more of them):

* a flip right after a flip (the "double flip" a wrong prompt causes) decays by
  ``double_flip_decay`` δ = ½ instead of γ, so the way back to where the wrong prompt was said takes
  two steps of the decayed size;
* a sign said on a wall of the other sign, going on the way the last one went (the two half
  steps back from a misread prompt end exactly there), **refutes** that wall's prompt: the law
  replays the new sign from the state it had there (same step, same last sign) — the
  misunderstanding is undone;
* any other prompt that contradicts a wall (a reversal, or one said past it) may itself be the
  misread one: it is **held** — θ stays until the next prompt about the parameter says the same
  again (then it refutes the wall, θ going back to where that was said; a wall more than a step
  behind is only forgotten) or goes on as before (then the held prompt is forgotten). The
  interpreter asks the person to confirm it;
* a prompt going on whose step would land exactly on a wall of the other sign that was a
  reversal of the way it goes (the two half steps back from a misread reversal end there) does
  not stop on the wall: it refutes it at once and replays (**tentatively**). The person's next
  prompt about it decides: going on confirms it; turning back shows the wall was right, and the
  law takes the state it would have had on the wall with that sign said there (the wall is then
  marked, and never refuted tentatively again). A noiseless user says on such a wall what it
  said there before, and says the same past it, so its prompt count is as without the rule (up
  to a wall within rounding of the edge of its interval), and a misread reversal costs two
  prompts instead of three;
* a replay brings back the step stored at the wall, but at most 1/(min(γ, δ) δ) times the
  present one (what a misread prompt and the double flip after it take);
* with no wall ahead (no opposite sign stands unrefuted), consecutive same-sign prompts grow the
  step back by 1/γ, up to ``eta_max`` (default η0); with a wall ahead farther than
  e/min(γ, δ) — never in a noiseless run, whose next wall is what the last step left — the step
  grows to min(γ, δ) times that distance; ``eta_min`` (default none) floors the decays.

docs/theory.md states its bounds (Theorems R1 and R2) and measures it. The walls are kept in the
updater's state (``UpdaterState.memory``), so undo and reset restore them with θ.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from chatmpc_core.api.interfaces import ParameterSpec

DEPTH = 16
"""Walls kept per direction (the nearest ones); only the nearest is ever refuted first."""
TOLERANCE = 1e-9
"""Relative slack of the refutation test, so that the two half steps back land on the wall
despite rounding; a noiseless user's walls are 2ε apart from where it speaks."""


@dataclass(frozen=True)
class Wall:
    """Where a sign was said (in the law's coordinate) and the law's state before that prompt."""

    y: float
    eta: float
    last: int
    flip: bool
    tried: bool = False
    """Tentatively refuted once and then confirmed by the person: refuted only when said on."""


@dataclass(frozen=True)
class Memory:
    """One parameter's walls: ``up`` where −1 was said (they bound moves up, nearest last),
    ``down`` where +1 was said; ``flip``: the last prompt about it was a flip."""

    flip: bool = False
    up: tuple[Wall, ...] = ()
    down: tuple[Wall, ...] = ()
    held: int = 0
    """A reversal that contradicted a wall, held until the next prompt (0: none)."""
    alt: tuple | None = None
    """After a tentative refutation: (θ, η, last sign, Memory) as if the step had stopped on the
    wall, taken if the next prompt about the parameter turns back (None: nothing tentative)."""

    def ahead(self, s: int) -> tuple[Wall, ...]:
        return self.up if s > 0 else self.down

    def as_dict(self) -> dict:
        return {"flip": self.flip, "up": [w.y for w in self.up], "down": [w.y for w in self.down]}


@dataclass(frozen=True)
class RobustRule:
    """The robust law's own parameters for one θ_i (η's in the updater's units: steps for the
    additive updater, factors for the multiplicative one)."""

    delta: float = 0.5
    eta_min: float | None = None
    eta_max: float | None = None
    tentative: bool = True
    """Refute a wall tentatively instead of stepping onto it (see the module's rules)."""


def robust_one(law, theta: float, eta: float, last: int, memory: Memory, s: int, gamma: float,
               rule: RobustRule, spec: ParameterSpec, previous: bool):
    """One parameter's (θ, η, last sign, memory, what happened) after marker ``s``; ``law`` is the
    coordinate's :class:`~chatmpc_core.language.updating.SignStepLaw`. ``what`` is None, "flip",
    "double_flip", "undone" (a wall refuted), "tentative" (refuted before stepping onto it),
    "dropped" (a wall left far behind refuted without
    going back to it), "held" (a prompt against a wall, waiting to be said again) or "grown"."""
    if s == 0:
        return theta, eta, (0 if previous else last), memory, None
    if memory.alt is not None:
        if s == -last:  # the tentative refutation was wrong: as if said on the wall, which stays
            a_theta, a_eta, a_last, a_memory = memory.alt
            theta, eta, last, memory, what = robust_one(law, a_theta, a_eta, a_last, _tried(a_memory, -s), s,
                                                        gamma, rule, spec, previous)
            return theta, eta, last, _tried(memory, -s), what
        memory = replace(memory, alt=None)  # going on: confirmed
    said = law.forward(theta)
    ahead = memory.ahead(s)
    slack = TOLERANCE * (abs(said) + abs(law.step_size(eta)))
    refuted = None
    while ahead and s * (said - ahead[-1].y) >= -slack:
        refuted, ahead = ahead[-1], ahead[:-1]
    if refuted is not None and memory.held != s and (s == -last or abs(said - refuted.y) > slack):
        # A reversal, or a prompt said past the wall rather than on it: this one may be the wrong
        # one. Hold it until the person says it again.
        return theta, eta, last, Memory(memory.flip, memory.up, memory.down, s), "held"
    before = Wall(said, eta, last, memory.flip)
    flip, what, y = False, None, said
    if refuted is not None and s * (said - refuted.y) > abs(law.step_size(eta)) + slack:
        refuted, what = None, "dropped"  # passed long ago, the other way: only forget it
    if refuted is not None:
        # The prompt said there was wrong, or this one is: trust the newer one, go back to where
        # the refuted prompt was said and replay this sign from the state the law had there.
        y, before = refuted.y, refuted
        # At most what a misread prompt and the double flip after it took (1/(min(γ, δ) δ)): a
        # wall kept from far back would bring back a step the bisection has long since left.
        cap = law.decayed(eta, 1.0 / (min(gamma, rule.delta) * rule.delta))
        replay = refuted.eta if abs(law.step_size(refuted.eta)) <= abs(law.step_size(cap)) * (1 + 1e-9) else cap
        if s * refuted.last == -1:
            replay, flip = law.decayed(refuted.eta, rule.delta if refuted.flip else gamma), True
        eta, what = max(eta, replay), "undone"
    elif s * last == -1:
        eta, flip = law.decayed(eta, rule.delta if memory.flip else gamma), True
        what = what or ("double_flip" if memory.flip else "flip")
    elif s == last and not ahead and rule.eta_max is not None and eta < rule.eta_max:
        eta, what = min(law.decayed(eta, 1.0 / gamma), rule.eta_max), "grown"
    elif (rule.tentative and s == last and ahead and ahead[-1].last == s and not ahead[-1].tried
          and abs(y + s * law.step_size(eta) - ahead[-1].y) <= slack):
        # The step lands on a wall that turned back the way this goes: a misread reversal's two
        # half steps end there. What the person would say on it tells nothing new if the wall
        # was right; so refute it now, and keep the state on the wall in case the next prompt
        # turns back. Not at a bound (the replay would tell nothing there either).
        a_theta, a_eta, a_last, a_memory, a_what = robust_one(
            law, theta, eta, last, memory, s, gamma, replace(rule, tentative=False), spec, previous)
        theta, eta, last, memory, what = robust_one(law, a_theta, a_eta, a_last, a_memory, s, gamma, rule, spec,
                                                    previous)
        if what == "undone" and spec.lower < theta < spec.upper:
            return theta, eta, last, replace(memory, alt=(a_theta, a_eta, a_last, a_memory)), "tentative"
        return a_theta, a_eta, a_last, a_memory, a_what
    elif s == last and ahead:
        # A noiseless run has the nearest wall ahead at most e/min(γ, δ) away (it crosses what
        # the last step left); farther means misread prompts shrank the step: take it back.
        least = min(gamma, rule.delta)
        gap = abs(ahead[-1].y - y) * least
        if gap > abs(law.step_size(eta)) * (1 + 1e-9):
            wanted = law.inverse(law.forward(1.0) + gap) if law.log else gap
            eta, what = (wanted if rule.eta_max is None else min(wanted, rule.eta_max)), "grown"
    if rule.eta_min is not None and eta < rule.eta_min:
        eta = rule.eta_min
    if rule.eta_max is not None and eta > rule.eta_max:
        eta = rule.eta_max
    theta = spec.clamp(law.inverse(y + s * law.step_size(eta)))
    behind = memory.ahead(-s)
    if not behind or s * (before.y - behind[-1].y) > slack:
        behind = (*behind[-(DEPTH - 1):], before)
    elif abs(before.y - behind[-1].y) <= slack:
        behind = (*behind[:-1], before)  # said there again: the newer state is the one to replay
    up, down = (ahead, behind) if s > 0 else (behind, ahead)
    return theta, eta, s, Memory(flip, up, down), what


def _tried(memory: Memory, s: int) -> Memory:
    """``memory`` with its nearest wall ahead in direction ``s`` marked as tried."""
    ahead = memory.ahead(s)
    if not ahead:
        return memory
    walls = (*ahead[:-1], replace(ahead[-1], tried=True))
    return replace(memory, up=walls) if s > 0 else replace(memory, down=walls)
