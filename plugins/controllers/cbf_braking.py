"""The braking-room check of CBF-MPC: follow a plan, then brake, and see whether that stays out.

See "Why a check beyond the horizon" in :mod:`chatmpc_plugins.controllers.cbf_mpc`. Braking is
the input that brings the velocity states closest to zero in one step, clipped to the input
bound: u = clip(-K x) with K = pinv(B_v) A_v (B_v, A_v: the rows of the velocity states).

The rollout is linear while the plan's inputs last: x(i) = A^i x(0) + Σ A^(i-1-j) B u(j), one
matrix product for all of them. After the plan the braking input is clipped only while the
robot is too fast to stop in one step; once it is not, the rest is linear too, x(i+j) =
(A - B K)^j x(i), as long as no later braking input would be clipped either (checked, else it
goes on step by step). The step-by-step part is only needed when an obstacle is near enough to
matter: whatever the inputs within the bound, the position after j more steps lies within
``reach[j]`` of where the state drifts to without input, so the tail is skipped when every
such ball stays outside every obstacle.
"""

from __future__ import annotations

import numpy as np

from chatmpc_plugins.controllers.cbf_condensed import prediction


class _Braking:
    """Positions over ``horizon`` steps of "follow these inputs, then brake", on the exact model."""

    def __init__(self, A, B, centers: np.ndarray, radii: np.ndarray, horizon: int, bound: float,
                 kernels=None) -> None:
        nx, nu = B.shape
        self.kernels = kernels  # the module cbf_kernels (the check compiled), or None: numpy
        self.A, self.B, self.nx, self.nu, self.H, self.bound = A, B, nx, nu, horizon, bound
        self.centers, self.radii, self.r2 = centers, radii, radii**2
        Phi, Gam, _ = prediction(A, B, horizon, np.zeros(nx))
        self._states = np.hstack([Phi, Gam])  # [x(1); ...; x(H)] from [x(0); u(0); ...; u(H-1)]
        self._by_length: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._tails: dict[int, np.ndarray] = {}
        brake = np.linalg.pinv(B[2:]) if nx > 2 else np.zeros((nu, 0))
        self.K = brake @ A[2:]
        closed = A - B @ self.K
        powers = [np.eye(nx)]
        for _ in range(horizon):
            powers.append(closed @ powers[-1])
        # Unclipped braking inputs -K Ab^j x and the positions Ab^(j+1) x they lead to.
        self._brake_inputs = np.concatenate([-self.K @ p for p in powers[:-1]])  # (H nu, nx)
        self._brake_positions = np.concatenate([p[:2] for p in powers[1:]])  # (H 2, nx)
        # Free drift A^j x and how far bounded inputs can move the position from it in j steps.
        self._drift = np.concatenate([Phi[i * nx : i * nx + 2] for i in range(horizon)])  # (H 2, nx)
        pos_gain = [np.abs(Gam[i * nx : i * nx + 2, :]) for i in range(horizon)]
        self._reach = np.array(
            [bound * float(np.linalg.norm(g.reshape(2, horizon, nu).sum(axis=2), axis=0).sum()) for g in pos_gain]
        )
        if kernels is not None:  # the same data, packed for the kernel
            self._obst = np.ascontiguousarray(np.column_stack([centers, radii, radii**2]).reshape(len(radii), 4))
            self._tail_all = np.ascontiguousarray(np.vstack([self._brake_inputs, self._brake_positions, self._drift]))
            self._AB = np.ascontiguousarray(np.hstack([A, B]))
            self._work = np.empty(2 * nx + nu)

    def _maps(self, length: int) -> tuple[np.ndarray, np.ndarray]:
        """(positions (2L, nx + nu L), last state (nx, nx + nu L)) for a plan of L inputs."""
        maps = self._by_length.get(length)
        if maps is None:
            nx, cols = self.nx, self.nx + self.nu * length
            rows = self._states[: length * nx, :cols]
            positions = np.ascontiguousarray(rows.reshape(length, nx, cols)[:, :2].reshape(2 * length, cols))
            last = np.ascontiguousarray(rows[(length - 1) * nx :]) if length else np.eye(nx)
            maps = self._by_length[length] = (positions, last)
        return maps

    def _plan(self, x: np.ndarray, inputs: np.ndarray | None):
        """(positions (L, 2) while the inputs last, the state after them, L)."""
        length = 0 if inputs is None else min(len(inputs), self.H)
        if not length:
            return np.empty((0, 2)), x, 0
        positions, last = self._maps(length)
        stacked = np.concatenate([x, np.ravel(inputs[:length])])
        return (positions @ stacked).reshape(length, 2), last @ stacked, length

    def _tail(self, x: np.ndarray, steps: int) -> np.ndarray:
        """Positions of ``steps`` braking steps from x: step by step while an input is clipped."""
        out = np.empty((steps, 2))
        done, bound = 0, self.bound
        while done < steps:
            rest = steps - done
            free = self._brake_inputs[: rest * self.nu] @ x
            if np.abs(free).max() <= bound:
                out[done:] = (self._brake_positions[: 2 * rest] @ x).reshape(rest, 2)
                break
            x = self.A @ x + self.B @ np.clip(free[: self.nu], -bound, bound)
            out[done] = x[:2]
            done += 1
        return out

    def positions(self, x: np.ndarray, inputs: np.ndarray | None) -> np.ndarray:
        """Positions (H, 2) of x(1..H) under ``inputs`` (then braking once they run out)."""
        planned, last, length = self._plan(x, inputs)
        if length == self.H:
            return planned
        return np.concatenate([planned, self._tail(last, self.H - length)])

    def outside(self, positions: np.ndarray) -> bool:
        gap = positions[:, None, :] - self.centers[None, :, :]
        return bool(((gap * gap).sum(axis=2) >= self.r2).all())

    def can_stop(self, x: np.ndarray, inputs: np.ndarray, states: np.ndarray | None = None) -> bool:
        """Whether following ``inputs`` from x and then braking keeps every position outside
        every obstacle (with its margin) for ``horizon`` steps. ``states`` (nx, L): the model's
        states under the inputs where the caller has them (the condensed QP's plan), else they
        are rolled out here."""
        if not len(self.radii):
            return True
        if self.kernels is not None and states is not None and states.shape[1]:
            return self.kernels.can_stop(
                np.ascontiguousarray(states.T), self._obst, self._reach, self._tail_all, self._AB, self.H,
                self.nu, float(self.bound), self._work,
            )
        if states is None:
            planned, last, length = self._plan(x, inputs)
        else:
            length = min(states.shape[1], self.H)
            planned, last = states[:2, :length].T, states[:, length - 1]
        if not self.outside(planned):
            return False
        rest = self.H - length
        if not rest:
            return True
        tail = self._tails.get(rest)
        if tail is None:  # braking inputs, their positions and the free drift: one product
            tail = self._tails[rest] = np.ascontiguousarray(np.vstack(
                [self._brake_inputs[: rest * self.nu], self._brake_positions[: 2 * rest], self._drift[: 2 * rest]]
            ))
        out = tail @ last
        k = rest * self.nu
        if np.abs(out[:k]).max() <= self.bound:
            # Braking is never clipped (the robot is slow enough): the tail is linear.
            return self.outside(out[k : k + 2 * rest].reshape(rest, 2))
        drift = out[k + 2 * rest :].reshape(rest, 1, 2)
        gap = np.sqrt(((drift - self.centers[None]) ** 2).sum(axis=2)) - self._reach[:rest, None]
        if (gap > self.radii).all():
            return True  # no input within the bound reaches an obstacle during the tail
        return self.outside(self._tail(last, rest))
