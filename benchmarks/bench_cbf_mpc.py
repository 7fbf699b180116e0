"""Time the cbf_mpc controller's ``act`` against its QP solvers called directly on the same QPs.

    python benchmarks/bench_cbf_mpc.py [--horizon 20] [--steps 300] [--repeats 5] [--json]

Runs the closed loop of experiment A (vase (-1,-3), toy (-3,-1), start [-5,-5,0,0]) with the
default solver and times every ``ctrl.act``. After each step (outside the timed region) it
takes the QP that step handed to the solver: the condensed QP  min ½ uᵀPu + qᵀu  s.t.
-b ≤ u ≤ b, G u ≥ l  (module ``cbf_condensed``). Then, with no framework in between, it solves
every one of those QPs

* ``daqp_direct_ms``: ``daqp.solve(P, q, G, bu, bl)``, a fresh call per QP (setup + solve);
* ``daqp_warm_ms``: one ``daqp.Model`` updated in place QP after QP (what the controller does);
* ``osqp_direct_ms``: one ``osqp.OSQP`` updated in place and warm-started, the controller's
  settings (eps 1e-8);
* ``clarabel_direct_ms``: ``clarabel.DefaultSolver`` + ``solve`` on the same QP in conic form;
* ``clarabel_sparse_direct_ms``: the same on cvxpy's compiled sparse problem of that step (what
  ``solver: clarabel`` solves);
* ``daqp_cvxpy_form_ms``: ``daqp.solve`` on that compiled problem as cvxpy hands it to DAQP
  (dense, 162 variables at H = 20, the dynamics as equality rows).

The closed loop and the direct solves alternate ``--repeats`` times so that both see the same
machine load; each figure is the median over all steps and repeats. ``act_over_daqp`` is
act_ms / daqp_direct_ms. ``act_ms_by_solver`` times the closed loop with every solver.
One thread: BLAS and Clarabel are limited to one before numpy is imported.

``kernels`` says which code ran the controller's per-step numeric work (field ``kernels``:
``numba`` when it is installed, else ``numpy``; ``--kernels`` chooses) and, for numba, the
seconds a fresh process takes to import numba and compile every kernel with an empty cache
(``cold_s``: the first-ever build of a controller), to do the same from the cache that left
(``warm_s``: every later build), and to import numba alone (``import_s``).
"""

from __future__ import annotations

import os

# Before numpy is imported: BLAS threads would otherwise compete with the solver for cores.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "RAYON_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from chatmpc_core import Context, Environment, Obstacle  # noqa: E402
from chatmpc_plugins.controllers.cbf_mpc import CbfMpc  # noqa: E402
from chatmpc_plugins.plants.double_integrator import DoubleIntegrator  # noqa: E402

SOLVERS = ("daqp", "osqp", "clarabel")


KERNELS = "auto"


def build(horizon: int, solver: str = "daqp", backend: str = "direct"):
    plant = DoubleIntegrator(DoubleIntegrator.Params(dt=0.2, x0=(-5, -5, 0, 0)), Context())
    obstacles = (Obstacle("vase", (-1, -3), 0.5), Obstacle("toy", (-3, -1), 0.5))
    ctx = Context(environment=Environment(obstacles=obstacles, goal=(0, 0)), plant=plant)
    params = CbfMpc.Params(horizon=horizon, solver=solver, backend=backend, kernels=KERNELS)
    return plant, CbfMpc(params, ctx)


def compile_times() -> dict[str, float]:
    """Seconds for a fresh process to import numba and compile the kernels (empty cache), to do
    it again from the cache that left, and to import numba alone."""
    build_code = ("import time; t = time.perf_counter(); from chatmpc_plugins.controllers import cbf_kernels; "
                  "cbf_kernels.warm_up(); print(time.perf_counter() - t)")
    import_code = "import time; t = time.perf_counter(); import numba; print(time.perf_counter() - t)"
    with tempfile.TemporaryDirectory() as folder:
        env = {**os.environ, "NUMBA_CACHE_DIR": folder}

        def seconds(code: str) -> float:
            done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            return float(done.stdout)

        return {"cold_s": seconds(build_code), "warm_s": seconds(build_code), "import_s": seconds(import_code)}


def closed_loop(horizon: int, steps: int, solver: str, capture: bool):
    """Per-step act times (ms), inputs, fallbacks, and (if ``capture``) each step's QP."""
    plant, ctrl = build(horizon, solver)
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
            qp = ctrl._qp
            q, G, lower, _ = qp.data()  # the data of the step's last solve (the QP's buffers)
            qps.append((q.copy(), G.copy(), lower.copy(), qp.e0 + qp.goal_state, qp.reference, ctrl._theta.copy()))
        x = plant.step(action.u)
    return np.array(times), np.array(inputs), qps, fallbacks, ctrl


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return (time.perf_counter() - t0) * 1e3, out


def solve_directly(qps, ctrl):
    """Each solver on every captured QP: {name: (ms per QP, first inputs)}."""
    import clarabel
    import daqp
    import osqp
    import scipy.sparse as sp

    qp = ctrl._qp
    P, nvar, bound = qp.P, qp.nvar, qp.bound
    m = qp.m
    bupper = np.concatenate([np.full(nvar, bound), np.full(m, 1e30)])
    first = lambda u: np.asarray(u)[: ctrl.B.shape[1]]  # noqa: E731
    out = {}

    ms, us = [], []
    for q, G, lower, *_ in qps:
        blower = np.concatenate([np.full(nvar, -bound), lower])
        t, (u, _, flag, _) = timed(lambda: daqp.solve(P, q, G, bupper, blower))
        ms.append(t)
        us.append(first(u))
    out["daqp_direct"] = (ms, us)

    ms, us, model = [], [], None
    for q, G, lower, *_ in qps:
        blower = np.concatenate([np.full(nvar, -bound), lower])
        if model is None:
            model = daqp.Model()
            t, _ = timed(lambda: model.setup(P, q, G, bupper, blower))
        else:
            t, _ = timed(lambda: model.update(f=q, A=G, blower=blower))
        t2, (u, *_) = timed(model.solve)
        ms.append(t + t2)
        us.append(first(u))
    out["daqp_warm"] = (ms, us)

    from chatmpc_plugins.controllers.cbf_solvers import _OSQP_DEFAULTS

    A_pattern = sp.vstack([sp.identity(nvar), sp.csc_matrix(np.ones((m, nvar)))], format="csc")
    P_upper = sp.triu(sp.csc_matrix(P), format="csc")
    for M in (A_pattern, P_upper):
        M.indices, M.indptr = M.indices.astype(np.int32), M.indptr.astype(np.int32)
    ms, us, solver = [], [], None
    upper = np.concatenate([np.full(nvar, bound), np.full(m, np.inf)])
    for q, G, lower, *_ in qps:
        values = np.vstack([np.ones((1, nvar)), G]).ravel(order="F")
        low = np.concatenate([np.full(nvar, -bound), lower])
        if solver is None:
            solver = osqp.OSQP()
            A = sp.csc_matrix((values, A_pattern.indices, A_pattern.indptr), shape=A_pattern.shape)
            t, _ = timed(lambda: solver.setup(P_upper, q, A, low, upper, **_OSQP_DEFAULTS))
        else:
            t, _ = timed(lambda: solver.update(q=q, l=low, Ax=values))
        t2, result = timed(lambda: solver.solve(raise_error=False))
        ms.append(t + t2)
        us.append(first(result.x))
    out["osqp_direct"] = (ms, us)

    settings = clarabel.DefaultSettings()
    settings.verbose, settings.max_threads = False, 1
    eye = sp.identity(nvar, format="csc")
    ms, us = [], []
    for q, G, lower, *_ in qps:
        A = sp.vstack([eye, -eye, -sp.csc_matrix(G)], format="csc")
        b = np.concatenate([np.full(2 * nvar, bound), -lower])
        cones = [clarabel.NonnegativeConeT(b.size)]
        t, result = timed(lambda: clarabel.DefaultSolver(P_upper, q, A, b, cones, settings).solve())
        ms.append(t)
        us.append(first(result.x))
    out["clarabel_direct"] = (ms, us)

    out.update(compiled_forms(qps, ctrl, settings))
    return out


def compiled_forms(qps, ctrl, settings):
    """Clarabel and DAQP on cvxpy's compiled (uncondensed) problem of each captured step."""
    import clarabel
    import cvxpy as cp
    import daqp
    import scipy.sparse as sp

    from chatmpc_plugins.controllers.cbf_qp import _Problem

    problem = _Problem(ctrl.A, ctrl.B, ctrl.goal_state, ctrl._obstacles, ctrl.params, ctrl._theta)
    out = {"clarabel_sparse_direct": ([], []), "daqp_cvxpy_form": ([], [])}
    for *_, x, reference, theta in qps:
        problem.set_theta(theta)
        problem.load(x, reference)
        problem.sync()
        data, _, _ = problem.problem.get_problem_data(cp.CLARABEL)
        dims = data["dims"]
        cones = [clarabel.ZeroConeT(dims.zero), clarabel.NonnegativeConeT(dims.nonneg)]
        P, q, A, b = sp.triu(data["P"]).tocsc(), data["c"], data["A"].tocsc(), data["b"]
        start = data["param_prob"].var_id_to_col[problem.U.id]
        first = slice(start, start + ctrl.B.shape[1])
        t, result = timed(lambda: clarabel.DefaultSolver(P, q, A, b, cones, settings).solve())
        out["clarabel_sparse_direct"][0].append(t)
        out["clarabel_sparse_direct"][1].append(np.asarray(result.x)[first])
        # As cvxpy hands it to DAQP: dense, the equalities as rows of sense 5, the Hessian
        # singular in h (automatic proximal regularisation).
        H, A_dense = data["P"].toarray(), A.toarray()
        lower = np.concatenate([b[: dims.zero], np.full(dims.nonneg, -1e30)])
        sense = np.concatenate([np.full(dims.zero, 5), np.zeros(dims.nonneg)]).astype(np.intc)
        t, (u, *_) = timed(lambda: daqp.solve(H, q, A_dense, b, lower, sense))
        out["daqp_cvxpy_form"][0].append(t)
        out["daqp_cvxpy_form"][1].append(np.asarray(u)[first])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--kernels", choices=("auto", "numba", "numpy"), default="auto",
                        help="the controller's field kernels (default auto: numba when installed)")
    args = parser.parse_args()
    global KERNELS
    KERNELS = args.kernels

    act, direct, by_solver = [], {}, {s: [] for s in SOLVERS}
    for _ in range(args.repeats):
        ms, act_u, qps, fallbacks, ctrl = closed_loop(args.horizon, args.steps, "daqp", True)
        act += list(ms)
        for name, (times, inputs) in solve_directly(qps, ctrl).items():
            direct.setdefault(name, []).extend(times)
            # Same QPs: each solver's first input is the controller's.
            gap = float(np.max(np.abs(np.array(inputs) - act_u)))
            direct[name + "_max_du"] = max(direct.get(name + "_max_du", 0.0), gap)
        for solver in SOLVERS:
            by_solver[solver] += list(closed_loop(args.horizon, args.steps, solver, False)[0])

    qp = ctrl._qp
    result = {
        "benchmark": "cbf_mpc act vs its QP solvers, env A",
        "horizon": args.horizon,
        "steps": args.steps,
        "repeats": args.repeats,
        "solver": ctrl.backend,
        "kernels": {"path": ctrl.kernels, **(compile_times() if ctrl.kernels == "numba" else {})},
        "qp": f"{qp.nvar} variables, {qp.nvar} bounds + {qp.m} barrier rows",
        "fallbacks": fallbacks,
        "threads": 1,
        "act_ms": float(np.median(act)),
        **{f"{name}_ms": float(np.median(times)) for name, times in direct.items() if not name.endswith("_du")},
        "act_ms_by_solver": {s: float(np.median(t)) for s, t in by_solver.items()},
        "max_input_difference": {k[: -len("_max_du")]: v for k, v in direct.items() if k.endswith("_du")},
    }
    result["act_over_daqp"] = result["act_ms"] / result["daqp_direct_ms"]
    if args.json:
        print(json.dumps(result))
        return
    print(f"cbf_mpc, env A, H={args.horizon}, {args.steps} steps x {args.repeats}, QP {result['qp']}, "
          f"one thread; controller solver: {result['solver']}; fallbacks: {fallbacks}")
    print(f"{'median ms per step':<46} {'ms':>8}")
    print(f"{'act (solver daqp, the default)':<46} {result['act_ms']:8.3f}")
    for name in ("daqp_direct", "daqp_warm", "osqp_direct", "clarabel_direct", "clarabel_sparse_direct",
                 "daqp_cvxpy_form"):
        print(f"{name + ' (same QPs, no framework)':<46} {result[name + '_ms']:8.3f}")
    for solver, ms in result["act_ms_by_solver"].items():
        print(f"{'act with solver ' + solver:<46} {ms:8.3f}")
    print(f"act / daqp_direct: {result['act_over_daqp']:.2f}")
    kernels = result["kernels"]
    print(f"kernels: {kernels['path']}" + ("" if kernels["path"] == "numpy" else
          f" (first build {kernels['cold_s']:.2f} s with an empty cache, then {kernels['warm_s']:.2f} s; "
          f"import numba {kernels['import_s']:.2f} s)"))
    print("max |u_act - u_direct|: " + ", ".join(f"{k} {v:.1e}" for k, v in result["max_input_difference"].items()))


if __name__ == "__main__":
    main()
