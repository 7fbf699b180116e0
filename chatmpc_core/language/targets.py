"""Standing requests: a prompt's numbers kept and met trial after trial.

"Keep at least 1.5 m from the vase" gives θ_vase a :class:`Target` (``Intent.targets``). With
``standing_targets`` the sign-step updaters keep it in their state and, after every trial, read the
trial's evaluation output z (``min_clearance`` of the object, TrialStats.as_dict) and move θ until
z meets it, without the person repeating it:

* with two observations on both sides of the target, regula falsi between them (bisection where
  it would leave the bracket);
* with observations on one side only, the secant through the last two (at most four times the
  last move), if its slope has the expected sign; else one step of the update law;
* always within the designer's bounds; at a bound that cannot meet it the target is said to be
  out of reach, and θ stays there.

Which way θ raises z comes from the updater's ``away`` (the marker direction that keeps more
distance) or, without it, from the prompt's marker. A later prompt about the parameter replaces
its target (a sign-only prompt drops it); undo and reset restore or clear it with θ, since targets
live in :class:`UpdaterState`. Moves are in the law's coordinate (log θ for the multiplicative
updater).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping

from chatmpc_core.api.interfaces import Target, UpdaterState

KEEP = 8
"""Observations kept per parameter (the most recent)."""
MAX_EXTRAPOLATION = 4.0
"""A secant step is at most this many times the last move."""
MAX_DOUBLINGS = 3


@dataclass(frozen=True)
class Standing:
    """What the updater keeps beside a target: which way θ raises z (±1, 0: not known yet), how
    many observations it had acted on, and how it stands ("new", "holds", "moving",
    "unreachable")."""

    direction: int = 0
    acted: int = 0
    status: str = "new"
    z: float | None = None
    streak: int = 0
    """Law steps in a row the same way (a coupled target met and lost again): each doubles."""
    last_move: int = 0


def target_problem(targets: Any, names) -> str | None:
    """What is wrong with an extractor's ``targets`` (None: they map known parameter names to
    :class:`Target`)."""
    if not isinstance(targets, Mapping):
        return f"the extractor's targets are {type(targets).__name__}, not a mapping"
    unknown = sorted(str(k) for k in targets if k not in names)
    if unknown:
        return f"the extractor's targets name unknown parameter(s) {', '.join(unknown)}"
    bad = sorted(str(k) for k, v in targets.items() if not isinstance(v, Target))
    if bad:
        return f"the extractor's targets for {', '.join(bad)} are not Target objects"
    return None


def _observations(state: UpdaterState) -> dict[str, tuple]:
    return dict(state.memory.get("observations", {}))


def _standing(state: UpdaterState) -> dict[str, Standing]:
    return dict(state.memory.get("standing", {}))


def _object(name: str, target: Target) -> str:
    return target.object or name


def _direction(updater, name: str, target: Target, marker_sign: int, z: float | None, old: Standing | None) -> int:
    """Which way (±1) θ_name raises z: the updater's ``away``, what was known, else the prompt's
    marker read with the target (a lower limit asks for more distance, an upper for less)."""
    if name in updater.away:
        return updater.away[name]
    if old is not None and old.direction:
        return old.direction
    if not marker_sign:
        return 0
    if target.upper is None or target.lower is None:
        return marker_sign if target.upper is None else -marker_sign
    if z is None or target.holds(z):
        return 0  # a range: which side the person stood on is not known
    return marker_sign if z < target.lower else -marker_sign


def _need(target: Target, z: float | None, direction: int) -> int:
    """The sign θ must move to meet ``target`` after seeing z (0: it holds or cannot tell)."""
    if z is None or target.holds(z) or not direction:
        return 0
    return direction if target.lower is not None and z < target.lower else -direction


def request(updater, state: UpdaterState, marker: Mapping[str, int], targets: Mapping[str, Target]) -> UpdaterState:
    """A prompt with numbers: keep them and move θ one sign step towards each that the last
    trial did not meet (no step for one that holds, or that is only said again)."""
    seen, standing = _observations(state), _standing(state)
    applied = dict(marker)
    for name, target in targets.items():
        obs = seen.get(name, ())
        z = obs[-1].z if obs and obs[-1].object == _object(name, target) else None
        old = standing.get(name)
        direction = _direction(updater, name, target, int(marker.get(name, 0)), z, old)
        again = state.targets.get(name) == target and old is not None
        if again:
            applied[name] = 0
        elif z is not None and direction:
            applied[name] = _need(target, z, direction)
        elif direction and (target.lower is None or target.upper is None):
            # Not seen yet: "at least" asks for more distance, "within" for less, whatever
            # sign the extractor read.
            applied[name] = direction if target.upper is None else -direction
        status = ("holds" if z is not None and target.holds(z) else "moving" if applied.get(name) else "new")
        standing[name] = old if again else Standing(direction, len(obs), status, z)
    new = updater.update(state, {k: v for k, v in applied.items() if v})
    kept = {**{k: v for k, v in new.targets.items() if k not in targets}, **targets}
    standing = {k: v for k, v in standing.items() if k in kept}
    return replace(new, targets=kept, memory={**new.memory, "standing": standing})


@dataclass(frozen=True)
class Seen:
    """One trial as a standing request sees it: θ_name in the law's coordinate, the other
    parameters' θ, the object and its z."""

    y: float
    others: tuple
    object: str
    z: float


def after_trial(updater, state: UpdaterState, outcome: Mapping[str, Any]) -> UpdaterState:
    """Remember the trial's (θ, z) and move θ towards each standing target it did not meet."""
    clearance = outcome.get("min_clearance") or {}
    used = outcome.get("theta") or state.theta
    steady = not outcome.get("prompts_during")  # θ changed inside the trial: z mixes two θ
    seen, standing = _observations(state), _standing(state)
    for name in updater.specs:
        target = state.targets.get(name)
        obj = _object(name, target) if target is not None else name
        z = clearance.get(obj)
        if steady and _finite(z) and name in used:
            others = tuple((k, float(v)) for k, v in sorted(used.items()) if k != name)
            seen[name] = (*seen.get(name, ())[-(KEEP - 1):], Seen(updater.law.forward(used[name]), others, obj, float(z)))
    theta, walls = dict(state.theta), dict(state.memory.get("robust", {}))
    for name, target in state.targets.items():
        info, z = standing.get(name, Standing()), clearance.get(_object(name, target))
        if not _finite(z):
            continue
        if target.holds(z):
            standing[name] = replace(info, status="holds", z=float(z))
            continue
        obs = [o for o in seen.get(name, ()) if o.object == _object(name, target)]
        if not steady or not obs:
            standing[name] = replace(info, status="moving", z=float(z))
            continue
        moved, status, stepped = _next(updater, name, target, obs, info)
        if moved != theta[name]:
            walls.pop(name, None)  # the robust law's walls spoke of the old prompts
        way = (moved > theta[name]) - (moved < theta[name])
        streak = info.streak + 1 if stepped and way and way == info.last_move else int(bool(stepped and way))
        theta[name] = moved
        standing[name] = replace(info, acted=len(obs), status=status, z=float(z), streak=streak,
                                 last_move=way or info.last_move)
    memory = {**state.memory, "observations": seen, "standing": standing}
    if "robust" in state.memory:
        memory["robust"] = walls
    return replace(state, theta=theta, memory=memory)


def _finite(z) -> bool:
    return isinstance(z, (int, float)) and math.isfinite(z)


def _aim(updater, target: Target) -> float:
    margin = updater.params.target_margin
    if target.lower is not None and target.upper is not None:
        return 0.5 * (target.lower + target.upper)
    if target.lower is not None:
        return target.lower + margin * max(abs(target.lower), 1.0)
    return target.upper - margin * max(abs(target.upper), 1.0)


def _same(a: tuple, b: tuple) -> bool:
    return len(a) == len(b) and all(k == j and abs(x - w) <= 1e-9 * max(abs(x), abs(w), 1e-12)
                                    for (k, x), (j, w) in zip(a, b))


def _next(updater, name: str, target: Target, obs: list[Seen], info: Standing) -> tuple[float, str, bool]:
    """The next θ_name, the status ("moving" or "unreachable") and whether it took a law step.
    Only trials with the other parameters as in the last one count (they move z too): regula
    falsi between two on both sides of the aim, else the secant through the last two, else
    one step of the law, doubled for each such step the same way just before (up to
    2^MAX_DOUBLINGS: a target that other parameters keep undoing). A one-sided target only
    ever moves θ its own way."""
    spec, law, last = updater.specs[name], updater.law, obs[-1]
    mine = [o for o in obs if _same(o.others, last.others)]
    aim = _aim(updater, target)
    direction = info.direction or _slope_sign(mine)
    if not direction:
        return spec.clamp(law.inverse(last.y)), "moving", False  # which way is not known yet
    need = direction if last.z < aim else -direction
    y = None
    below, above = [o for o in mine if o.z < aim], [o for o in mine if o.z >= aim]
    if below and above:
        lo, hi = max(below, key=lambda o: o.z), min(above, key=lambda o: o.z)
        if hi.z > lo.z and (hi.y - lo.y) * direction > 0:
            y = lo.y + (aim - lo.z) * (hi.y - lo.y) / (hi.z - lo.z)
            a, b = sorted((lo.y, hi.y))
            if not a + 0.05 * (b - a) <= y <= b - 0.05 * (b - a):
                y = 0.5 * (lo.y + hi.y)
    if y is None and len(mine) >= 2 and mine[-2].y != last.y:
        slope = (last.z - mine[-2].z) / (last.y - mine[-2].y)
        if slope * direction > 0:
            limit = MAX_EXTRAPOLATION * abs(last.y - mine[-2].y)
            y = last.y + max(-limit, min(limit, (aim - last.z) / slope))
    one_sided = target.lower is None or target.upper is None
    stepped = y is None or one_sided and (y - last.y) * need <= 0
    if stepped:
        doublings = min(info.streak, MAX_DOUBLINGS) if one_sided and info.last_move * need > 0 else 0
        y = last.y + need * law.step_size(updater.eta0[name]) * 2.0**doublings
    wanted = law.inverse(y)
    moved = spec.clamp(wanted)
    blocked = math.isclose(moved, spec.clamp(law.inverse(last.y)), rel_tol=1e-9) and not spec.lower < wanted < spec.upper
    return moved, "unreachable" if blocked else "moving", stepped


def _slope_sign(obs: list[Seen]) -> int:
    if len(obs) < 2 or obs[-1].y == obs[-2].y or obs[-1].z == obs[-2].z:
        return 0
    return 1 if (obs[-1].z - obs[-2].z) * (obs[-1].y - obs[-2].y) > 0 else -1


# --- what the interpreter says ------------------------------------------------------------------


def _z_text(z: float | None) -> str:
    return "not seen yet" if z is None else f"{z:.2f} m in the last trial"


def prompt_reply(before: UpdaterState, after: UpdaterState, prompted=()) -> str | None:
    """What a prompt (that gave targets for ``prompted``) did to the standing requests, in words
    (None: nothing)."""
    said = []
    standing = _standing(after)
    for name, target in after.targets.items():
        if before.targets.get(name) == target and name in _standing(before):
            if name in prompted:
                said.append(f"still keeping clearance to the {target.object or name} {target.describe()}")
            continue
        info = standing.get(name, Standing())
        state = {"holds": "met", "moving": "not met"}.get(info.status, "")
        seen = _z_text(info.z) + (f", {state}" if info.z is not None and state else "")
        way = "" if info.direction else f"; the next trials will show which way θ_{name} moves it"
        said.append(f"keeping the clearance to the {target.object or name} {target.describe()} as a "
                    f"standing request ({seen}){way}; I will check it after each trial")
    for name, target in before.targets.items():
        if name not in after.targets:
            said.append(f"the standing request for the {target.object or name} ({target.describe()}) is dropped")
    walls, old = after.memory.get("robust", {}), before.memory.get("robust", {})
    for name, mem in walls.items():
        if mem.held and (name not in old or old[name].held != mem.held):
            said.append(f"θ_{name} stays: that goes against what you said about it before; "
                        "say it again if you mean it")
    return "; ".join(said) if said else None


def aside(before: UpdaterState, after: UpdaterState) -> str:
    """:func:`prompt_reply` as a parenthesis for undo and reset ("" when nothing changed)."""
    said = prompt_reply(before, after)
    return f" ({said[0].upper()}{said[1:]}.)" if said else ""


def report(interpreter, before: UpdaterState, after: UpdaterState, outcome: Mapping[str, Any], start: float,
           make: Callable[..., Any]):
    """The interpretation of a trial's standing requests, made by ``make`` (the interpreter's
    ``Interpretation``; passed in, so that this module never imports the interpreter)."""
    if not after.targets:
        return None
    parts, standing = [], _standing(after)
    for name, target in after.targets.items():
        info = standing.get(name, Standing())
        where = f"clearance to the {target.object or name} {_z_text(info.z).replace(' in the last trial', '')}"
        if info.status == "holds":
            parts.append(f"{where}: meets {target.describe()}")
        elif info.status == "unreachable":
            spec = interpreter._bounds[name]
            side = "lower" if after.theta[name] <= spec.lower else "upper"
            parts.append(f"{where}: {target.describe()} cannot be met within θ_{name}'s bounds "
                         f"(θ_{name} at its {side} bound {after.theta[name]:.3g})")
        else:
            parts.append(f"{where}: {target.describe()} not met yet")
    moved = interpreter._changes(before.theta, after.theta)
    trial = outcome.get("index")
    reply = (f"After trial {trial}: " if trial is not None else "After the trial: ") + "; ".join(parts)
    reply += f"; {moved}." if moved != "nothing changed" else "."
    names = [s.name for s in interpreter.specs]
    return make(
        prompt="", intent="standing_request", marker={n: 0 for n in names}, confidence=1.0,
        understood=True, theta_before=dict(before.theta), theta_after=dict(after.theta), reply=reply,
        command="after_trial", latency_ms=(time.perf_counter() - start) * 1e3,
        targets=targets_dict(after),
    )


def targets_dict(state: UpdaterState) -> dict[str, dict]:
    """The standing requests as the record and the console show them."""
    standing = _standing(state)
    return {name: {**t.as_dict(), "describe": t.describe(), "status": standing.get(name, Standing()).status,
                   "z": standing.get(name, Standing()).z}
            for name, t in state.targets.items()}


def interpreter_after_trial(interpreter, outcome: Mapping[str, Any], make: Callable[..., Any]):
    """:meth:`Interpreter.after_trial`: the updater's answer to a trial, checked like an update;
    a failing updater changes nothing (its error is the report's)."""
    before, start = interpreter.state, time.perf_counter()
    try:
        state = interpreter.updater.after_trial(before, outcome)
        if state is None:
            return None
        state = interpreter._checked_update({}, state=state)
    except Exception as exc:  # the loop must outlive any component
        if not before.targets:
            return None
        result = report(interpreter, before, before, outcome, start, make)
        return replace(result, reply=f"{result.reply} (the updater failed: {type(exc).__name__}: {exc})",
                       error=f"{type(exc).__name__}: {exc}")
    interpreter.history[-1] = state
    return report(interpreter, before, state, outcome, start, make)
