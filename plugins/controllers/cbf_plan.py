"""What CBF-MPC (:mod:`chatmpc_plugins.controllers.cbf_mpc`) keeps of a plan it follows.

The plan's positions are kept with the last one repeated ``horizon`` times more, so that the
reference of a later step (the plan moved on by the steps since it was made, its last point
repeated) and the plan of the shifted-plan fallback are slices of it, never gathered.
"""

from __future__ import annotations

import numpy as np


def keep_plan(U: np.ndarray, E: np.ndarray, x: np.ndarray, horizon: int, bound: float, kernels=None):
    """(padded positions (L + horizon + 1, 2), inputs (L, nu), u(0) clipped to ±bound, positions
    (L + 1, 2)) of the plan with inputs U (nu, L) and states E (nx, L) from the state x; all new
    arrays. ``kernels``: the module ``cbf_kernels`` (the same, compiled), or None."""
    if kernels is not None:
        return kernels.adopt(float(x[0]), float(x[1]), np.ascontiguousarray(E.T), np.ascontiguousarray(U.T),
                             float(bound), horizon)
    length = U.shape[1]
    padded = np.empty((length + horizon + 1, 2))
    padded[0] = x[:2]
    padded[1 : length + 1] = E[:2].T
    padded[length + 1 :] = padded[length]
    return padded, U.T.copy(), np.minimum(np.maximum(U[:, 0], -bound), bound), padded[: length + 1].copy()
