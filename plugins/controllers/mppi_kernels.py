"""The sampling kernels of ``mppi``: one rollout-and-weighting step over N sampled input
sequences, in NumPy (blocked, float64) or torch (any device)."""

from __future__ import annotations

import math

import numpy as np

from chatmpc_plugins.controllers.mppi_params import MppiParams



class _Problem:
    """One step's data in car-centred coordinates (small numbers keep float32 exact enough)."""

    def __init__(self, x, model, goal, discs, horizon, margin):
        px, py, self.phi, v = (float(c) for c in x[:4])
        self.step_length = v * model.dt
        self.turn = self.step_length / model.wheelbase
        self.goal = (goal[0] - px, goal[1] - py)
        reach = abs(self.step_length) * horizon
        # A disc out of the rollouts' reach cannot be hit: leaving it out is exact and cheap.
        self.discs = []
        for cx, cy, r in discs:
            c, rr = (cx - px, cy - py), r + margin
            if math.hypot(*c) - rr <= reach + 1e-6:
                self.discs.append((*c, rr))


def _block_length(horizon: int) -> int:
    """Block length h that minimises the work of a two-level scan over ``horizon`` steps."""

    def work(h: int) -> int:
        blocks = -(-horizon // h)
        return blocks * h * h + blocks * blocks + 2 * blocks * h

    return min(range(1, horizon + 1), key=work)


class _NumpyKernel:
    """Rollouts and costs on preallocated numpy buffers, time-major (steps, samples).

    A sum over steps is a two-level scan: products with a small lower-triangular matrix inside
    blocks of h steps, then the block totals carried forward. For H = 50 that is a seventh of
    the multiply-adds of one product with the H×H triangular matrix, and faster than a loop
    over the steps (see benchmarks/bench_mppi.py). Disc and goal distances expand |z - c|² = |z|² - 2 c·z + |c|²
    in car-centred coordinates, so every disc and the goal cost one product together."""

    def __init__(self, params: MppiParams, rng: np.random.Generator) -> None:
        H, N = params.horizon, params.samples
        t = self.dtype = np.dtype(params.dtype)
        # SFC64 makes raw bits a fifth faster than the default PCG64; seeded from the run.
        self.bits = np.random.SFC64(rng.integers(2**63))
        self.H, self.N = H, N
        h = self.block = _block_length(H)
        self.blocks = -(-H // h)
        Hp = self.padded = self.blocks * h
        self.local = np.tril(np.ones((h, h), t))
        self.carry = np.tril(np.ones((self.blocks, self.blocks), t), -1)
        self.rho_pow = (params.rho ** np.arange(1, H + 1)).astype(t)
        self.ones = np.ones(H, t)
        # Rows past H stay zero, so the padded steps of a scan add nothing.
        self.delta = np.zeros((Hp, N), t)
        self.heading = np.zeros((Hp + 1, N), t)  # row j: φ_j; row 0 is φ(k)
        self.trig = np.zeros((2, Hp, N), t)
        self.pos = np.ones((3, Hp, N), t)  # x, y (car-centred) and a plane of ones
        self.square = np.empty((2, H, N), t)
        self.norm2 = np.empty((H, N), t)
        self.hit = np.empty((H, N), t)
        self.half = (H * N + 1) // 2
        self.uniform = np.empty(2 * self.half, t)
        self.radius = np.empty(self.half, t)
        self.normal_buffer = np.empty(2 * self.half, t)

    def scan(self, a: np.ndarray, out: np.ndarray, scale: float, start: float = 0.0) -> None:
        """out = start + scale · (inclusive cumulative sum of ``a`` over steps); (..., Hp, N)."""
        lead, h, B, N = a.shape[:-2], self.block, self.blocks, self.N
        blocks_out = out.reshape(*lead, B, h, N)
        np.matmul(self.local * self.dtype.type(scale), a.reshape(*lead, B, h, N), out=blocks_out)
        if B > 1 or start:
            carried = np.matmul(self.carry, blocks_out[..., -1, :])
            carried += self.dtype.type(start)
            blocks_out += carried[..., None, :]

    def normal(self, sigma: float) -> np.ndarray:
        """H·N draws of N(0, σ²) by Box-Muller from raw bits.

        A third of the time ``Generator.standard_normal`` takes for float32. The uniforms have
        32 (float32) or 53 (float64) bits, so |ε| < 6.8σ resp. 8.7σ: irrelevant, since the
        steering bound clips the samples at 2σ anyway."""
        t, half = self.dtype.type, self.half
        u = self.uniform
        if self.dtype == np.float32:
            np.copyto(u, self.bits.random_raw(half).view(np.uint32), casting="unsafe")
            scale = 2.0**-32
        else:
            np.copyto(u, self.bits.random_raw(2 * half) >> np.uint64(11), casting="unsafe")
            scale = 2.0**-53
        u1, u2 = u[:half], u[half:]
        u1 += t(0.5)  # (0, 1) after scaling: log(0) never happens
        u1 *= t(scale)
        u2 *= t(2 * math.pi * scale)
        r = self.radius
        np.log(u1, out=r)
        r *= t(-2.0 * sigma * sigma)
        np.sqrt(r, out=r)
        z = self.normal_buffer
        np.cos(u2, out=z[:half])
        np.sin(u2, out=z[half:])
        z[:half] *= r
        z[half:] *= r
        return z[: self.H * self.N].reshape(self.H, self.N)

    def sample(self, plan: np.ndarray, sigma: float, bound: float) -> np.ndarray:
        d = self.delta[: self.H]
        np.add(self.normal(sigma), plan.astype(self.dtype)[:, None], out=d)
        np.clip(d, self.dtype.type(-bound), self.dtype.type(bound), out=d)
        return d

    def costs(self, deltas: np.ndarray, prob: _Problem, p: MppiParams, goal_radius: float):
        """Cost J (N,) of the columns of ``deltas`` (H, N), and the car-centred positions."""
        t, H = self.dtype.type, self.H
        if not np.may_share_memory(deltas, self.delta):
            self.delta[:H] = deltas
        self.heading[0] = prob.phi
        self.scan(self.delta, self.heading[1:], prob.turn, prob.phi)
        phi = self.heading[:H]
        np.cos(phi, out=self.trig[0, :H])
        np.sin(phi, out=self.trig[1, :H])
        self.scan(self.trig, self.pos[:2], prob.step_length)
        pos = self.pos[:2, :H]
        np.multiply(pos, pos, out=self.square)
        np.add(self.square[0], self.square[1], out=self.norm2)  # |z|²
        # Rows: goal, then discs; columns: coefficients of x, y and 1.
        gx, gy = prob.goal
        rows = [(-2 * gx, -2 * gy, gx * gx + gy * gy)]
        rows += [(2 * cx, 2 * cy, rr * rr - cx * cx - cy * cy) for cx, cy, rr in prob.discs]
        coeffs = np.array(rows, dtype=self.dtype)
        proj = np.matmul(coeffs, self.pos.reshape(3, -1)).reshape(len(rows), self.padded, self.N)
        goal2 = proj[0, :H]
        goal2 += self.norm2  # squared distance to the goal centre
        np.maximum(goal2, 0, out=goal2)  # rounding may leave -0.0001 at the centre
        J = self._goal_cost(goal2, p, goal_radius)
        if len(rows) > 1 and p.w_obs > 0:
            # Inside disc i ⟺ 2 c_i·z + r_i² - |c_i|² ≥ |z|².
            nearest = proj[1, :H] if len(rows) == 2 else np.max(proj[1:, :H], axis=0)
            np.greater_equal(nearest, self.norm2, out=self.hit, casting="unsafe")
            J += t(p.w_obs) * (self.rho_pow @ self.hit)
        return J, pos

    def _goal_cost(self, goal2: np.ndarray, p: MppiParams, radius: float) -> np.ndarray:
        t, H = self.dtype.type, self.H
        reached = radius > 0 and goal2.min() <= radius * radius
        if not reached:
            # No rollout enters the goal disc: dist = |z - g| - r everywhere, and both goal
            # terms reduce to sums over steps of |z - g|² and |z - g|.
            dist = np.sqrt(goal2, out=goal2 if p.goal_cost == "distance" else self.hit)
            if p.goal_cost == "distance":
                return t(p.goal_weight) * (self.ones @ dist) - t(p.goal_weight * H * radius)
            return self.ones @ goal2 - t(2 * radius) * (self.ones @ dist) + t(H * radius * radius)
        inside = goal2 <= radius * radius
        g = np.sqrt(goal2, out=goal2)
        g -= t(radius)
        np.maximum(g, 0, out=g)
        if p.goal_cost == "squared":
            np.multiply(g, g, out=g)
        else:
            g *= t(p.goal_weight)
        # The paper's recursion stops at the first step inside the goal region.
        g[np.cumsum(inside, axis=0, dtype=np.int32) > 0] = 0
        return self.ones @ g


class _WeightedMean:
    """Σ w_n U_n / Σ w_n with w_n = exp(-(J_n - min J)/T), accumulated chunk by chunk.

    When a later chunk lowers min J, the sums so far are rescaled, so the result equals the
    average over all samples at once."""

    # Weights below e^-80 are zero in float32 anyway; subnormal ones slow the product 10x.
    _FLOOR = -80.0

    def __init__(self, temperature: float) -> None:
        self.temperature = temperature
        self.best = math.inf
        self.weighted: np.ndarray | None = None
        self.total = 0.0

    def add(self, deltas: np.ndarray, J: np.ndarray) -> None:
        best = min(self.best, float(J.min()))
        if self.weighted is not None and best < self.best:
            shift = (best - self.best) / self.temperature
            factor = math.exp(shift) if shift > self._FLOOR else 0.0
            self.weighted *= factor
            self.total *= factor
        self.best = best
        e = (J.dtype.type(best) - J) / J.dtype.type(self.temperature)
        w = np.exp(e)
        w[e < self._FLOOR] = 0
        part = (deltas @ w).astype(float)
        self.weighted = part if self.weighted is None else self.weighted + part
        self.total += float(w.sum(dtype=float))

    def value(self) -> np.ndarray:
        return self.weighted / self.total


class _TorchKernel:
    """The same rollouts and costs with torch, on any device (a GPU where given)."""

    def __init__(self, params: MppiParams, rng: np.random.Generator) -> None:
        import torch

        self.torch = torch
        device = params.device
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.dtype = getattr(torch, params.dtype)
        H, N = params.horizon, params.samples
        self.H, self.N = H, N
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(int(rng.integers(2**63 - 1)))
        kw = dict(dtype=self.dtype, device=self.device)
        self.strict = torch.tril(torch.ones(H, H, **kw), -1)
        self.inclusive = torch.tril(torch.ones(H, H, **kw))
        self.rho_pow = params.rho ** torch.arange(1, H + 1, **kw)
        self.noise = torch.empty(H, N, **kw)

    def sample(self, plan, sigma: float, bound: float):
        torch = self.torch
        torch.randn(self.H, self.N, generator=self.gen, out=self.noise)
        plan_t = torch.as_tensor(plan, dtype=self.dtype).to(self.device, non_blocking=True)
        return torch.clamp(self.noise * sigma + plan_t[:, None], -bound, bound)

    def costs(self, deltas, prob: _Problem, p: MppiParams, goal_radius: float):
        torch = self.torch
        deltas = torch.as_tensor(deltas, dtype=self.dtype, device=self.device)
        phi = (self.strict * prob.turn) @ deltas + prob.phi
        pos = (self.inclusive * prob.step_length) @ torch.stack((torch.cos(phi), torch.sin(phi)))
        X, Y = pos[0], pos[1]
        d = torch.sqrt((X - prob.goal[0]) ** 2 + (Y - prob.goal[1]) ** 2)
        dist = torch.clamp(d - goal_radius, min=0)
        g = dist * dist if p.goal_cost == "squared" else dist * p.goal_weight
        if goal_radius > 0:
            g = torch.where(torch.cumsum(d <= goal_radius, dim=0) > 0, 0.0, g)
        J = g.sum(dim=0)
        if prob.discs and p.w_obs > 0:
            c = torch.tensor(prob.discs, dtype=self.dtype, device=self.device)
            m = (X - c[:, 0, None, None]) ** 2 + (Y - c[:, 1, None, None]) ** 2
            hit = (m <= c[:, 2, None, None] ** 2).any(dim=0).to(self.dtype)
            J = J + p.w_obs * (self.rho_pow @ hit)
        return J, pos

    def average(self, deltas, J, temperature: float):
        e = (J.min() - J) / temperature
        w = self.torch.where(e < -80, 0.0, self.torch.exp(e))  # no subnormal weights
        return (deltas @ w) / w.sum()


def _to_numpy(a) -> np.ndarray:
    if isinstance(a, np.ndarray):
        return a
    return a.detach().cpu().numpy()
