"""Time the cbf_mpc controller against Clarabel solving the same QPs directly.

    python benchmarks/bench_cbf_mpc.py [--horizon 20] [--steps 300] [--no-cvxpy]

Runs the closed loop of experiment A (vase (-1,-3), toy (-3,-1), start [-5,-5,0,0]) and times
every ``ctrl.act``. After each step it takes that step's QP as cvxpy compiles it (P, q, A, b and
the cones, exactly what cvxpy would hand Clarabel), and later solves each of them with
``clarabel.DefaultSolver(...).solve()``, timing setup + solve and the solve alone. The ratio
act / direct is the controller's overhead over the bare solver.
"""

from __future__ import annotations

import os

# Before numpy is imported: BLAS threads would otherwise compete with the solver for cores.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "RAYON_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from chatmpc_core import Context, Environment, Obstacle  # noqa: E402
from chatmpc_plugins.controllers.cbf_mpc import CbfMpc  # noqa: E402
from chatmpc_plugins.plants.double_integrator import DoubleIntegrator  # noqa: E402

APPROACH = 50
"""Steps counted as the approach (obstacle constraints matter); later ones sit at the goal."""


def build(horizon: int, backend: str):
    plant = DoubleIntegrator(DoubleIntegrator.Params(dt=0.2, x0=(-5, -5, 0, 0)), Context())
    obstacles = (Obstacle("vase", (-1, -3), 0.5), Obstacle("toy", (-3, -1), 0.5))
    ctx = Context(environment=Environment(obstacles=obstacles, goal=(0, 0)), plant=plant)
    return plant, CbfMpc(CbfMpc.Params(horizon=horizon, backend=backend), ctx)


def closed_loop(horizon: int, steps: int, backend: str, capture: bool):
    """Per-step act times (ms), inputs, and (if ``capture``) each step's QP as cvxpy sees it."""
    import cvxpy as cp

    plant, ctrl = build(horizon, backend)
    x = plant.reset()
    ctrl.reset(x)
    times, inputs, qps, fallbacks = [], [], [], 0
    for _ in range(steps):
        t0 = time.perf_counter()
        action = ctrl.act(x)
        times.append((time.perf_counter() - t0) * 1e3)
        inputs.append(action.u)
        fallbacks += action.fallback is not None
        if capture:
            # The parameters of the step's last solve; copying them out of the controller is
            # outside the timed region.
            ctrl._qp.sync()
            data, _, _ = ctrl.problem.get_problem_data(cp.CLARABEL)
            qps.append(data)
        x = plant.step(action.u)
    return np.array(times), np.array(inputs), qps, fallbacks, ctrl


def solve_directly(qps, ctrl):
    """Solve every captured QP with Clarabel's own API; (setup+solve ms, solve ms, u)."""
    import clarabel
    import scipy.sparse as sp

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_threads = 1
    u_var = ctrl._qp.U
    full, solve_only, inputs = [], [], []
    for data in qps:
        dims = data["dims"]
        cones = [clarabel.ZeroConeT(dims.zero), clarabel.NonnegativeConeT(dims.nonneg)]
        P = sp.triu(data["P"]).tocsc()
        q, A, b = data["c"], data["A"].tocsc(), data["b"]
        t0 = time.perf_counter()
        solver = clarabel.DefaultSolver(P, q, A, b, cones, settings)
        t1 = time.perf_counter()
        solution = solver.solve()
        t2 = time.perf_counter()
        full.append((t2 - t0) * 1e3)
        solve_only.append((t2 - t1) * 1e3)
        start = data["param_prob"].var_id_to_col[u_var.id]
        u = np.asarray(solution.x)[start : start + u_var.size].reshape(u_var.shape, order="F")
        inputs.append(u[:, 0])
    return np.array(full), np.array(solve_only), np.array(inputs)


def row(label, ms):
    return (
        f"{label:<38} {np.median(ms):8.3f} {np.median(ms[:APPROACH]):9.3f} "
        f"{np.percentile(ms, 90):8.3f} {np.max(ms):8.3f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--no-cvxpy", action="store_true", help="skip the problem.solve backend")
    args = parser.parse_args()

    act_ms, act_u, qps, fallbacks, ctrl = closed_loop(args.horizon, args.steps, "clarabel", True)
    # The captured QPs are replayed right away, on the same machine state, as the controller ran.
    direct_full, direct_solve, direct_u = solve_directly(qps, ctrl)
    rows = [
        ("act, backend=clarabel (default)", act_ms),
        ("Clarabel direct: DefaultSolver+solve", direct_full),
        ("Clarabel direct: solve() only", direct_solve),
    ]
    if not args.no_cvxpy:
        cvxpy_ms, cvxpy_u, _, _, _ = closed_loop(args.horizon, args.steps, "cvxpy", False)
        rows.insert(1, ("act, backend=cvxpy (problem.solve)", cvxpy_ms))

    qp = ctrl._qp
    nvar = qps[0]["A"].shape[1]
    print(
        f"cbf_mpc, env A, H={args.horizon}, {args.steps} steps, {len(qp.radii)} obstacles, "
        f"QP {nvar} variables x {qps[0]['A'].shape[0]} constraints, one thread; "
        f"controller path: {ctrl.backend}; fallbacks: {fallbacks}"
    )
    print(f"{'ms per step':<38} {'median':>8} {'med<' + str(APPROACH):>9} {'p90':>8} {'max':>8}")
    for label, ms in rows:
        print(row(label, ms))
    print(
        f"ratio act / direct (median): {np.median(act_ms) / np.median(direct_full):.2f} "
        f"(vs DefaultSolver+solve), {np.median(act_ms) / np.median(direct_solve):.2f} "
        f"(vs solve() only)"
    )
    print(f"max |u_act - u_direct| over the run: {np.max(np.abs(act_u - direct_u)):.2e}")
    if not args.no_cvxpy:
        print(f"max |u_act - u_problem.solve| over the run: {np.max(np.abs(act_u - cvxpy_u)):.2e}")


if __name__ == "__main__":
    main()
