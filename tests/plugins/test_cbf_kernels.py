"""CBF-MPC's compiled kernels (field ``kernels``): the same numbers as the numpy path, the same
closed loops, numba imported only where asked for, and its cache outside the package."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from chatmpc_core import Obstacle
from chatmpc_plugins.controllers.cbf_braking import _Braking
from chatmpc_plugins.controllers.cbf_condensed import _Condensed
from test_cbf_mpc import ENVS, make
from test_cbf_solvers import damped_model, double_integrator

numba = pytest.importorskip("numba", reason="the kernels need numba (in the 'all' extra)")
from chatmpc_plugins.controllers import cbf_kernels  # noqa: E402

PLUGINS = Path(__file__).resolve().parents[2] / "plugins"


def assert_close(got, want):
    want = np.asarray(want, dtype=float)
    scale = max(1.0, float(np.max(np.abs(want[np.isfinite(want)]), initial=0.0)))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale)


def random_obstacles(rng, count):
    return tuple(Obstacle(f"o{i}", tuple(rng.uniform(-4, 1, 2)), float(rng.uniform(0.2, 0.8))) for i in range(count))


@pytest.mark.parametrize("model", [double_integrator, damped_model])
def test_condensed_data_and_states_match_the_numpy_path(model):
    rng = np.random.default_rng(1)
    A, B = model()
    checked = 0
    for trial in range(60):
        horizon = int(rng.choice([1, 2, 5, 8, 20]))
        obstacles = random_obstacles(rng, int(rng.integers(0, 4)))
        _, ctrl = make(horizon=horizon, kernels="numpy")
        params = ctrl.params
        goal = np.concatenate([rng.uniform(-1, 1, 2), np.zeros(2)])
        theta = rng.uniform(0.01, 1.0, len(obstacles))
        args = (A, B, goal, obstacles, params, theta)
        plain, compiled = _Condensed(*args), _Condensed(*args, kernels=cbf_kernels)
        for _ in range(5):
            x = np.concatenate([rng.uniform(-5, 1, 2), rng.normal(0, 1, 2)])
            reference = rng.uniform(-5, 1, (horizon, 2)) if rng.random() < 0.7 else None
            if rng.random() < 0.3:  # θ retuned mid-run
                theta = rng.uniform(0.01, 1.0, len(obstacles))
                plain.set_theta(theta)
                compiled.set_theta(theta)
            plain.load(x, reference)
            compiled.load(x, reference)
            want = [np.array(a, copy=True) for a in plain.data()[:3]] + [plain.data()[3]]
            got = compiled.data()
            for w, g in zip(want, got):
                assert_close(g, w)
            # The plan's states for the same inputs (the solvers' answers aside).
            u = rng.uniform(-1, 1, plain.nvar)
            expected = plain._Gam @ u + plain._free
            assert cbf_kernels.states(compiled._Gam, u, compiled._free, compiled._z)
            assert_close(compiled._z, expected)
            checked += 1
        u = np.full(plain.nvar, np.nan)
        assert not cbf_kernels.states(compiled._Gam, u, compiled._free, compiled._z)
    assert checked == 300


@pytest.mark.parametrize("model", [double_integrator, damped_model])
def test_braking_check_matches_the_numpy_path(model):
    A, B = model()
    rng = np.random.default_rng(2)
    verdicts, tails = [], 0
    for trial in range(600):
        obstacles = random_obstacles(rng, int(rng.integers(1, 4)))
        centers = np.array([o.center for o in obstacles])
        radii = np.array([o.radius for o in obstacles]) + 0.05
        horizon = int(rng.choice([5, 12, 20]))
        plain = _Braking(A, B, centers, radii, horizon, 1.0)
        compiled = _Braking(A, B, centers, radii, horizon, 1.0, cbf_kernels)
        near = trial % 3 != 0
        x = np.concatenate([rng.uniform(-4.5, 0.5, 2) if near else rng.uniform(25, 40, 2), rng.normal(0, 1.5, 2)])
        length = int(rng.integers(1, horizon + 3))
        inputs = rng.uniform(-1, 1, (length, 2))
        states = np.empty((A.shape[0], length))  # the model's rollout, as the condensed QP gives it
        state = x
        for i in range(length):
            state = A @ state + B @ inputs[i]
            states[:, i] = state
        verdict = plain.can_stop(x, inputs, states)
        assert compiled.can_stop(x, inputs, states) == verdict
        assert plain.can_stop(x, inputs) == verdict
        verdicts.append(verdict)
        tails += length < horizon and np.abs(plain._brake_inputs[: plain.nu] @ states[:, min(length, horizon) - 1]).max() > 1
    assert set(verdicts) == {True, False} and tails > 20


@pytest.mark.parametrize("env", ["A", "B"])
@pytest.mark.parametrize("horizon, rescue_horizon", [(20, 20), (8, 20), (6, 20)])
def test_compiled_and_numpy_closed_loops_are_the_same(env, horizon, rescue_horizon):
    runs = {}
    for kernels in ("numba", "numpy"):
        plant, ctrl = make(env, horizon=horizon, rescue_horizon=rescue_horizon, kernels=kernels)
        assert ctrl.kernels == kernels
        x = plant.reset()
        ctrl.reset(x)
        inputs, events = [], []
        for k in range(120):
            if k == 30:
                ctrl.set_theta({"vase": 0.05, "toy": 0.05}, x)
            action = ctrl.act(x)
            inputs.append(action.u)
            events.append((action.fallback, action.status, len(action.plan) if action.plan is not None else 0))
            x = plant.step(action.u)
        runs[kernels] = (np.array(inputs), events, ctrl.rescues, ctrl.relinearisations)
    (u1, e1, r1, l1), (u2, e2, r2, l2) = runs["numba"], runs["numpy"]
    np.testing.assert_allclose(u1, u2, rtol=0, atol=1e-9)
    assert e1 == e2 and (r1, l1) == (r2, l2)


def test_kernels_apply_to_the_condensed_solvers_only():
    assert make(kernels="auto")[1].kernels == "numba"
    assert make(kernels="numpy")[1].kernels == "numpy"
    assert make(solver="clarabel", kernels="numba")[1].kernels == "numpy"
    assert make(backend="cvxpy", kernels="numba")[1].kernels == "numpy"


def test_bad_state_shape_is_a_clear_error():
    _, ctrl = make(kernels="numba")
    ctrl.reset(np.array(ENVS["A"]["x0"]))
    with pytest.raises(ValueError, match=r"state must have shape \(4,\)"):
        ctrl._qp.load(np.zeros(3), None)
    with pytest.raises(ValueError, match=r"reference \(20, 2\)"):
        ctrl._qp.load(np.zeros(4), np.zeros((5, 2)))


def run(code: str, **env: str) -> subprocess.CompletedProcess:
    sys_path = os.pathsep.join([str(Path(__file__).parent), *sys.path])
    full = {**os.environ, "PYTHONPATH": sys_path, **env}
    for key in [k for k, v in env.items() if v is None]:
        full.pop(key)
    return subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, check=False)


NO_NUMBA = "import sys; sys.modules['numba'] = None; "  # importing numba now fails


def test_numpy_kernels_never_import_numba_and_auto_falls_back_without_it():
    code = ("import sys, test_cbf_mpc as t; _, c = t.make(kernels='numpy'); c.reset(c.goal_state); c.act(c.goal_state); "
            "assert c.kernels == 'numpy' and 'numba' not in sys.modules, sorted(sys.modules)")
    done = run(code)
    assert done.returncode == 0, done.stderr
    code = NO_NUMBA + "import test_cbf_mpc as t; _, c = t.make(kernels='auto'); assert c.kernels == 'numpy'"
    done = run(code)
    assert done.returncode == 0, done.stderr
    code = NO_NUMBA + "import test_cbf_mpc as t; t.make(kernels='numba')"
    done = run(code)
    assert done.returncode != 0
    assert "kernels 'numba' needs a working numba" in done.stderr and "kernels: numpy" in done.stderr


def test_the_cache_is_the_users_not_the_packages(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cbf_kernels.cache_dir() == tmp_path / "xdg" / "chatmpc" / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert cbf_kernels.cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert cbf_kernels.cache_dir() == Path.home() / ".cache" / "chatmpc" / "numba"
    # A fresh process with an empty cache compiles into XDG_CACHE_HOME, never beside the code.
    before = {p for p in PLUGINS.rglob("*") if p.suffix in (".nbi", ".nbc")}
    code = ("import os, test_cbf_mpc as t; _, c = t.make(kernels='numba'); "
            "import numba; print(numba.config.CACHE_DIR)")
    done = run(code, XDG_CACHE_HOME=str(tmp_path / "xdg"), NUMBA_CACHE_DIR=None)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(tmp_path / "xdg" / "chatmpc" / "numba")
    cached = list((tmp_path / "xdg" / "chatmpc" / "numba").rglob("*.nbi"))
    assert len(cached) >= 4
    assert {p for p in PLUGINS.rglob("*") if p.suffix in (".nbi", ".nbc")} == before == set()
