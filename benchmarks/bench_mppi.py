"""Time one MPPI step of the driving case (§V-B) against pytorch-mppi's MPPI on the same problem.

    python benchmarks/bench_mppi.py                 # N = 500, 5 000, 50 000; one CPU thread
    python benchmarks/bench_mppi.py --samples 500 --repeats 2000 --json out.json

One step is ``Mppi.act``: sample N steering sequences, roll them out, cost them, average. The
state is mid-drive in case 1 with the recognised obstacle and a reported front disc within reach.
The reference is ``pytorch_mppi.MPPI`` (``pip install pytorch-mppi``) given the same dynamics,
cost, N, H, σ, λ = T and bounds; it adds its own action-cost term and loops over the horizon in
Python, as it is written to. Threads are pinned to one before numpy and torch load.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "driving_case1.yaml"
STATE = np.array([104.0, 45.0, math.radians(-90.0), 8.0])


def controller(samples: int, **options):
    from chatmpc_core.runtime.experiment import load_experiment

    sets = [f"controller.samples={samples}", *(f"controller.{k}={v}" for k, v in options.items())]
    c = load_experiment(CONFIG, sets).controller
    c.reset(STATE)
    c.set_theta({"front": 1.0}, STATE)
    return c


def timed(step, repeats: int, warmup: int = 20, sync=None) -> dict:
    """Wall-clock and CPU time of ``step``; CPU time leaves out time the OS gave to others."""
    for _ in range(warmup):
        step()
    wall, cpu = np.empty(repeats), np.empty(repeats)
    for i in range(repeats):
        t, c = time.perf_counter(), time.thread_time()
        step()
        if sync:
            sync()
        cpu[i] = time.thread_time() - c
        wall[i] = time.perf_counter() - t
    wall, cpu = wall * 1e3, cpu * 1e3
    return {"median_ms": float(np.median(wall)), "p10_ms": float(np.percentile(wall, 10)),
            "p90_ms": float(np.percentile(wall, 90)), "cpu_median_ms": float(np.median(cpu))}


def ours(samples: int, repeats: int, **options) -> dict:
    c = controller(samples, **options)
    sync = None
    if options.get("backend") == "torch" and c.kernel.device.type == "cuda":
        sync = c.kernel.torch.cuda.synchronize
    return timed(lambda: c.act(STATE), repeats, sync=sync)


def loop_over_steps(samples: int, repeats: int) -> dict:
    """The rollout and cost written as a loop over the H steps (vectorised over samples)."""
    c = controller(samples)
    p, m, k = c.params, c.model, c.kernel
    prob = c.problem(STATE)
    gx, gy = prob.goal
    discs = prob.discs
    t = np.float32
    rho = p.rho ** np.arange(1, p.horizon + 1)

    def step():
        deltas = k.sample(c.plan, p.sigma, m.steer_bound)
        x = np.zeros(samples, t)
        y = np.zeros(samples, t)
        phi = np.full(samples, prob.phi, t)
        J = np.zeros(samples, t)
        for j in range(p.horizon):
            x += t(prob.step_length) * np.cos(phi)
            y += t(prob.step_length) * np.sin(phi)
            phi += t(prob.turn) * deltas[j]
            J += t(p.goal_weight) * np.sqrt((x - gx) ** 2 + (y - gy) ** 2)
            for cx, cy, rr in discs:
                J += t(p.w_obs * rho[j]) * ((x - cx) ** 2 + (y - cy) ** 2 <= rr * rr)
        e = (J.min() - J) / t(p.temperature)
        w = np.exp(e)
        w[e < -80] = 0
        return (deltas @ w) / w.sum()

    return timed(step, repeats)


def noise_only(samples: int, repeats: int) -> dict:
    c = controller(samples)
    gen = np.random.default_rng(0)
    out = np.empty((c.params.horizon, samples), np.float32)
    return {
        "box_muller_ms": timed(lambda: c.kernel.normal(0.5), repeats)["median_ms"],
        "generator_standard_normal_ms": timed(
            lambda: gen.standard_normal(out=out, dtype=np.float32), repeats
        )["median_ms"],
    }


def reference(samples: int, repeats: int, device: str = "cpu") -> dict | None:
    """pytorch_mppi.MPPI with the same model and cost (paper's squared goal term)."""
    try:
        import torch
        from pytorch_mppi import MPPI
    except ImportError:
        return None
    c = controller(samples, goal_cost="squared")
    p, m = c.params, c.model
    gx, gy = c.goal
    r_goal = c.goal_radius
    discs = torch.tensor([[*o.center, o.radius + p.obstacle_margin] for o in c.obstacles()],
                         device=device)
    kw = dict(dtype=torch.float32, device=device)

    # State [x, y, φ, v, reached]: the flag stops the goal sum once a rollout is inside.
    def dynamics(state, u, t):
        x, y, phi, v, reached = state.unbind(1)
        delta = u[:, 0]
        nx, ny = x + v * m.dt * torch.cos(phi), y + v * m.dt * torch.sin(phi)
        inside = torch.hypot(nx - gx, ny - gy) <= r_goal
        return torch.stack((nx, ny, phi + v / m.wheelbase * m.dt * delta, v,
                            torch.maximum(reached, inside.to(state.dtype))), dim=1)

    def running_cost(state, u, t):
        x, y = state[:, 0], state[:, 1]
        dist = torch.clamp(torch.hypot(x - gx, y - gy) - r_goal, min=0)
        goal = dist * dist * (1 - state[:, 4])
        d2 = (x[:, None] - discs[:, 0]) ** 2 + (y[:, None] - discs[:, 1]) ** 2
        hit = (d2 <= discs[:, 2] ** 2).any(dim=1).to(state.dtype)
        return goal + p.w_obs * p.rho ** (t + 1) * hit

    mppi = MPPI(dynamics, running_cost, 5, torch.tensor([[p.sigma**2]], **kw),
                num_samples=samples, horizon=p.horizon, device=device, lambda_=p.temperature,
                u_min=torch.tensor([-m.steer_bound], **kw), u_max=torch.tensor([m.steer_bound], **kw),
                step_dependent_dynamics=True)
    state = torch.tensor([*STATE, 0.0], **kw)
    sync = torch.cuda.synchronize if device != "cpu" else None
    return timed(lambda: mppi.command(state), repeats, warmup=5, sync=sync)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[500, 5000, 50000])
    ap.add_argument("--repeats", type=int, default=500, help="Steps timed at N = 500 (fewer above).")
    ap.add_argument("--no-reference", action="store_true", help="Skip pytorch-mppi.")
    ap.add_argument("--json", type=Path, help="Also write the results here.")
    args = ap.parse_args(argv)

    try:
        import torch

        torch.set_num_threads(1)
        gpu = torch.cuda.is_available()
    except ImportError:
        torch, gpu = None, False

    rows = []

    def add(name, n, result):
        if result is None:
            return
        rows.append({"variant": name, "samples": n, **result})
        print(f"{name:<32} N={n:<6} median {result['median_ms']:8.3f} ms   "
              f"p10 {result['p10_ms']:8.3f}   p90 {result['p90_ms']:8.3f}   "
              f"cpu {result['cpu_median_ms']:8.3f}", flush=True)

    for n in args.samples:
        reps = max(20, args.repeats * 500 // n)
        add("numpy float32 (default)", n, ours(n, reps))
        add("numpy float64", n, ours(n, reps, dtype="float64"))
        if torch is not None:
            add("torch cpu float32", n, ours(n, reps, backend="torch"))
            add("torch cpu float64", n, ours(n, reps, backend="torch", dtype="float64"))
            if gpu:
                add("torch cuda float32", n, ours(n, reps, backend="torch", device="cuda"))
        if n == 500:
            add("numpy float32, loop over H", n, loop_over_steps(n, reps))
        if not args.no_reference:
            add("pytorch_mppi.MPPI cpu float32", n, reference(n, max(10, reps // 10)))
            if gpu:
                add("pytorch_mppi.MPPI cuda float32", n, reference(n, max(10, reps // 10), "cuda"))

    for key in ("median_ms", "cpu_median_ms"):
        by = {(r["variant"], r["samples"]): r[key] for r in rows}
        for n in args.samples:
            ref = by.get(("pytorch_mppi.MPPI cpu float32", n))
            if ref:
                ratio = ref / by[("numpy float32 (default)", n)]
                print(f"N={n}: default is {ratio:.1f}x faster than pytorch_mppi on the CPU ({key})")
    noise = noise_only(500, args.repeats)
    print(f"noise N=500: Box-Muller {noise['box_muller_ms']:.3f} ms, "
          f"Generator.standard_normal {noise['generator_standard_normal_ms']:.3f} ms")
    if args.json:
        meta = {"python": sys.version.split()[0], "platform": platform.platform(),
                "processor": platform.processor(), "numpy": np.__version__,
                "torch": getattr(torch, "__version__", None), "cpu_count": os.cpu_count()}
        args.json.write_text(json.dumps({"meta": meta, "rows": rows, "noise": noise}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
