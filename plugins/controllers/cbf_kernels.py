"""Compiled (numba) kernels of CBF-MPC's per-step numeric work (field ``kernels``).

Used by :mod:`chatmpc_plugins.controllers.cbf_condensed` (the condensed QP's data and the plan's
states) and :mod:`chatmpc_plugins.controllers.cbf_braking` (the braking-room check) when
``kernels`` is ``numba`` (or ``auto`` with numba installed). Each kernel computes what the numpy
code beside it computes, with loops over the few nonzero terms instead of dense products
(the tests compare both paths on random cases to 1e-12), into the caller's preallocated arrays.

Importing this module imports numba. Compiled code is cached (``cache=True``) under the user's
cache folder, never inside the installed package: ``NUMBA_CACHE_DIR`` is set, unless it already
is, to ``$XDG_CACHE_HOME/chatmpc/numba`` (``~/.cache/chatmpc/numba`` without XDG_CACHE_HOME)
before numba is first imported. :func:`warm_up` compiles (or loads from that cache) every
kernel, and is called when the controller is built, so that no compilation falls into a step.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def cache_dir() -> Path:
    """Where numba keeps the compiled kernels: NUMBA_CACHE_DIR if set, else the user's cache."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "chatmpc" / "numba"


def _configure_cache() -> None:
    folder = str(cache_dir())
    os.environ.setdefault("NUMBA_CACHE_DIR", folder)
    config = sys.modules.get("numba.core.config")
    if config is not None and not getattr(config, "CACHE_DIR", ""):
        config.CACHE_DIR = folder  # numba was imported before us: it read the variable already


_configure_cache()

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402


@njit(cache=True)
def condensed_data(e0, goal, ref, has_ref, lin, out, H, nvar, obst, steps, L, gains, G, lower_all, R):
    """The condensed QP's data for one step, into ``out`` (q, F, h, free), ``G`` and
    ``lower_all`` (live rows, then the rows no input changes); returns the largest violation
    of the latter (-inf when there are none). ``lin`` is [from_e0 | from_1]; ``obst`` rows are
    (c_x, c_y, 1 - θ) with c goal-relative; ``steps`` the live steps, then the dead ones."""
    rows, nx = out.size, e0.size
    for r in range(rows):
        s = 0.0
        for k in range(nx):
            s += lin[r, k] * e0[k]
        out[r] = s + lin[r, nx]
    f0 = nvar  # F: x row at f0 .. f0 + H, y row after it
    h0 = nvar + 2 * (H + 1)
    for d in range(2):
        R[d, 0] = out[f0 + d * (H + 1)]
        for i in range(1, H + 1):
            R[d, i] = ref[i - 1, d] - goal[d] if has_ref else R[d, 0]
    n = obst.shape[0]
    for i in range(H + 1):
        rf = 0.0
        for d in range(2):
            f = out[f0 + d * (H + 1) + i]
            rf += ((f - R[d, i]) + f) * R[d, i]
        for o in range(n):
            out[h0 + o * (H + 1) + i] += rf
    total = steps.size
    row = 0
    for o in range(n):
        keep = obst[o, 2]
        for s in range(total):
            i = steps[s]
            at = h0 + o * (H + 1) + i
            index = row if s < L else n * L + o * (total - L) + (s - L)
            lower_all[index] = keep * out[at] - out[at + 1]
            if s >= L:
                continue
            w1x, w1y = R[0, i + 1] - obst[o, 0], R[1, i + 1] - obst[o, 1]
            w0x = -keep * (R[0, i] - obst[o, 0]) if i else 0.0
            w0y = -keep * (R[1, i] - obst[o, 1]) if i else 0.0
            for k in range(nvar):
                g = w1x * gains[i, k] + w1y * gains[H + i, k]
                if i:
                    g += w0x * gains[i - 1, k] + w0y * gains[H + i - 1, k]
                G[row, k] = g
            row += 1
    worst = -np.inf
    for index in range(n * L, lower_all.size):
        worst = max(worst, lower_all[index])
    return worst


@njit(cache=True)
def states(Gam, u, free, z):
    """z = Γ u + free (the plan's states, flat); whether u and z are all finite."""
    finite = True
    for k in range(u.size):
        finite &= np.isfinite(u[k])
    for r in range(z.size):
        s = 0.0
        for k in range(u.size):
            s += Gam[r, k] * u[k]
        z[r] = s + free[r]
        finite &= np.isfinite(z[r])
    return finite


@njit(cache=True)
def adopt(px, py, ET, UT, bound, horizon):
    """What ``cbf_mpc`` keeps of a plan (states ET (L, nx), inputs UT (L, nu)) started at the
    position (px, py): (positions padded with the last one ``horizon`` times (L + horizon + 1,
    2), a copy of UT, u(0) clipped to the bound, the positions alone (L + 1, 2))."""
    L = ET.shape[0]
    plan = np.empty((L + horizon + 1, 2))
    plan[0, 0], plan[0, 1] = px, py
    for i in range(L):
        plan[i + 1, 0], plan[i + 1, 1] = ET[i, 0], ET[i, 1]
    for i in range(L + 1, L + horizon + 1):
        plan[i, 0], plan[i, 1] = plan[L, 0], plan[L, 1]
    u = np.empty(UT.shape[1])
    for k in range(u.size):
        u[k] = min(max(UT[0, k], -bound), bound)
    return plan, UT.copy(), u, plan[: L + 1].copy()


@njit(cache=True)
def _outside(px, py, obst):
    for o in range(obst.shape[0]):
        gx, gy = px - obst[o, 0], py - obst[o, 1]
        if gx * gx + gy * gy < obst[o, 3]:
            return False
    return True


@njit(cache=True)
def can_stop(Z, obst, reach, tail, AB, Hr, nu, bound, work):
    """The braking-room check of ``cbf_braking._Braking.can_stop`` given the plan's states Z
    (L, nx), L ≥ 1. ``obst`` rows: (c_x, c_y, R, R²); ``tail``: [brake inputs (Hr nu);
    brake positions (2 Hr); drift (2 Hr)] by rows, each (·, nx); ``AB`` = [A | B]; ``work``
    (2 nx + nu,) scratch."""
    nx = AB.shape[0]
    if obst.shape[0] == 0:
        return True
    L = min(Z.shape[0], Hr)
    for i in range(L):
        if not _outside(Z[i, 0], Z[i, 1], obst):
            return False
    rest = Hr - L
    if rest == 0:
        return True
    last = work[:nx]
    for k in range(nx):
        last[k] = Z[L - 1, k]
    pos0, drift0 = Hr * nu, Hr * nu + 2 * Hr
    if _braking_is_free(last, tail, rest * nu, bound):
        return _tail_clear(tail, pos0, rest, last, obst)
    near = False
    for j in range(rest):
        dx, dy = _row(tail, drift0 + 2 * j, last), _row(tail, drift0 + 2 * j + 1, last)
        for o in range(obst.shape[0]):
            gap = np.sqrt((dx - obst[o, 0]) ** 2 + (dy - obst[o, 1]) ** 2) - reach[j]
            if not gap > obst[o, 2]:
                near = True
    if not near:
        return True  # no input within the bound reaches an obstacle during the tail
    # Step by step while a braking input is clipped, then linear.
    state, nxt, u = work[:nx], work[nx : 2 * nx], work[2 * nx : 2 * nx + nu]
    done = 0
    while done < rest:
        left = rest - done
        if _braking_is_free(state, tail, left * nu, bound):
            return _tail_clear(tail, pos0, left, state, obst)
        for k in range(nu):
            u[k] = min(max(_row(tail, k, state), -bound), bound)
        for r in range(nx):
            s = 0.0
            for k in range(nx):
                s += AB[r, k] * state[k]
            t = 0.0
            for k in range(nu):
                t += AB[r, nx + k] * u[k]
            nxt[r] = s + t
        state[:] = nxt
        if not _outside(state[0], state[1], obst):
            return False
        done += 1
    return True


@njit(cache=True)
def _row(M, r, v):
    s = 0.0
    for k in range(v.size):
        s += M[r, k] * v[k]
    return s


@njit(cache=True)
def _tail_clear(tail, pos0, count, state, obst):
    """Whether the ``count`` braking positions of the tail from ``state`` all stay outside the obstacles."""
    for j in range(count):
        if not _outside(_row(tail, pos0 + 2 * j, state), _row(tail, pos0 + 2 * j + 1, state), obst):
            return False
    return True


@njit(cache=True)
def _braking_is_free(state, tail, count, bound):
    """Whether none of the first ``count`` unclipped braking inputs from ``state`` is clipped."""
    for r in range(count):
        if abs(_row(tail, r, state)) > bound:
            return False
    return True


def warm_up() -> None:
    """Compile every kernel (or load it from the cache) on a tiny problem."""
    nx, nu, H = 4, 2, 2
    e0, goal = np.ones(nx), np.zeros(nx)
    ref = np.zeros((H, 2))
    rows = nu * H + 2 * (H + 1) + (H + 1) + H * nx
    lin, out = np.zeros((rows, nx + 1)), np.zeros(rows)
    obst = np.zeros((1, 3))
    gains, G = np.zeros((2 * H, nu * H)), np.zeros((1, nu * H))
    condensed_data(e0, goal, ref, True, lin, out, H, nu * H, obst, np.array([1, 0], dtype=np.intp), 1, gains, G,
                   np.zeros(2), np.zeros((2, H + 1)))
    z = np.zeros(H * nx)
    states(np.zeros((H * nx, nu * H)), np.zeros(nu * H), z, np.zeros(H * nx))
    adopt(0.0, 0.0, np.zeros((H, nx)), np.zeros((H, nu)), 1.0, H)
    tail = np.zeros((H * nu + 4 * H, nx))
    can_stop(np.zeros((1, nx)), np.ones((1, 4)), np.zeros(H), tail, np.zeros((nx, nx + nu)), H, nu, 1.0, np.zeros(2 * nx + nu))
