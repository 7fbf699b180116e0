"""MuJoCo as environment A's plant: its per-step cost beside the built-in double integrator, the
cost of a frame, and the model mismatch the CBF-MPC lives with.

    python benchmarks/bench_mujoco.py                  # 300 steps, 5 alternating repeats
    python benchmarks/bench_mujoco.py --steps 200 --repeats 3 --json out.json

Per-step cost: ``plant.step(u)`` alone (CPU time of the thread, and wall time) for the built-in
``double_integrator`` of configs/navigation_env_a.yaml and ``mujoco_navigation`` of
configs/mujoco_env_a.yaml, fed the same bounded random inputs from the same start, alternating
plant by plant in each repeat so that both see the same machine load; then one closed-loop step
with the config's CBF-MPC (``act`` + ``step``), and one frame (``plant.render()``, software
OpenGL where there is no GPU) with and without shadows.

Model mismatch: the paper's three trials (θ as after each prompt) and the careless θ of
configs/mujoco_env_a_careless.yaml, closed loop; at every step the controller's one-step
prediction of the position, A x(k) + B u(k) from its ``linear_model()``, is compared with where
MuJoCo put the robot, and its plan's last position (H steps ahead) with where the robot was
then. Steps in which the robot touched an object are counted apart. Both controller models are
measured: ``euler`` (the paper's, the default) and ``exact`` (zero-order hold); and the built-in
plant, where the one-step error is zero by construction and the plan's end still misses by what
receding-horizon replanning changes (the baseline for the plan-end column).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
QUIET = ["user.type=scripted", "user.prompts=[]", "output.figures=false",
         "extractor={type: regex, intents: intents/navigation.yaml}", "runtime.trials=1"]
PLANTS = {
    "double_integrator (built-in)": CONFIGS / "navigation_env_a.yaml",
    "mujoco_navigation": CONFIGS / "mujoco_env_a.yaml",
}
TRIALS = {
    "trial 1 (θ0)": {"vase": 0.4, "toy": 0.4},
    "trial 2 (vase 0.2)": {"vase": 0.2, "toy": 0.4},
    "trial 3 (toy 0.8)": {"vase": 0.2, "toy": 0.8},
}


def load(config: Path, extra=()):
    from chatmpc_core.runtime.experiment import load_experiment

    return load_experiment(config, [*QUIET, *extra])


def plant_steps(plant, inputs: np.ndarray) -> tuple[float, float]:
    """CPU and wall milliseconds per ``plant.step`` over ``inputs``."""
    plant.reset()
    cpu = wall = 0.0
    for u in inputs:
        c, w = time.thread_time(), time.perf_counter()
        plant.step(u)
        cpu += time.thread_time() - c
        wall += time.perf_counter() - w
    return cpu / len(inputs) * 1e3, wall / len(inputs) * 1e3


def closed_loop(exp, steps: int) -> float:
    plant, controller = exp.plant, exp.controller
    x = plant.reset()
    controller.reset(x)
    controller.set_theta(exp.interpreter.theta, x)
    start = time.thread_time()
    for _ in range(steps):
        x = plant.step(controller.act(x).u)
    return (time.thread_time() - start) / steps * 1e3


def render_cost(shadows: bool, frames: int = 10) -> float | None:
    plant = load(PLANTS["mujoco_navigation"], [f"plant.shadows={str(shadows).lower()}"]).plant
    plant.reset()
    if plant.render() is None:  # the first frame makes the OpenGL context
        print(f"  no frames: {plant.render_error}")
        return None
    start = time.perf_counter()
    for _ in range(frames):
        plant.step(np.array([0.5, 0.5]))
        plant.render()
    elapsed = (time.perf_counter() - start) / frames * 1e3
    plant.close()
    return elapsed


def mismatch(model: str | None, theta: dict, extra=()) -> dict:
    """One closed-loop trial: the controller's predictions against the plant's positions
    (``model`` None: the built-in double integrator, else MuJoCo with that controller model)."""
    if model is None:
        exp = load(PLANTS["double_integrator (built-in)"], extra)
    else:
        exp = load(PLANTS["mujoco_navigation"], [f"plant.model={model}", *extra])
    events = getattr(exp.plant, "events", lambda: {})
    plant, controller = exp.plant, exp.controller
    A, B = plant.linear_model()
    x = plant.reset()
    controller.reset(x)
    controller.set_theta(theta, x)
    free, contact, plans, path = [], [], [], [x[:2].copy()]
    for _ in range(exp.config.runtime.max_steps):
        action = controller.act(x)
        predicted = A @ x + B @ np.asarray(action.u)
        x = plant.step(action.u)
        error = float(np.linalg.norm(x[:2] - predicted[:2]))
        (contact if (events() or {}).get("collided_with") else free).append(error)
        plans.append(action.plan)
        path.append(x[:2].copy())
        if np.linalg.norm(x[:2] - exp.environment.goal) <= exp.environment.goal_tolerance:
            break
    far = [float(np.linalg.norm(path[k + len(p)] - p[-1]))
           for k, p in enumerate(plans) if p is not None and k + len(p) < len(path)]
    objects = (events() or {}).get("objects", {})
    q = lambda a: {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),  # noqa: E731
                   "max": float(np.max(a))} if a else None
    return {"steps": len(free) + len(contact), "contact_steps": len(contact),
            "one_step_m": q(free + contact), "one_step_free_m": q(free), "one_step_contact_m": q(contact),
            "plan_end_m": q(far), "toppled": [n for n, o in objects.items() if o["toppled"]]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    exps = {name: load(path) for name, path in PLANTS.items()}
    inputs = np.clip(0.5 * np.random.default_rng(0).standard_normal((args.steps, 2)), -1.0, 1.0)
    cpu = {name: [] for name in exps}
    wall = {name: [] for name in exps}
    for _ in range(args.repeats):
        for name, exp in exps.items():
            c, w = plant_steps(exp.plant, inputs)
            cpu[name].append(c)
            wall[name].append(w)
    results = {"steps": args.steps, "repeats": args.repeats, "load_average": os.getloadavg()[0], "plants": {}}
    base = statistics.median(cpu["double_integrator (built-in)"])
    for name, exp in exps.items():
        entry = {"step_cpu_ms": statistics.median(cpu[name]), "step_wall_ms": statistics.median(wall[name]),
                 "ratio_to_double_integrator": statistics.median(cpu[name]) / base,
                 "closed_loop_cpu_ms": closed_loop(exp, 100)}
        if hasattr(exp.plant, "render_error"):
            entry["render_ms"] = render_cost(shadows=False)
            entry["render_shadows_ms"] = render_cost(shadows=True)
        results["plants"][name] = entry
        frames = "".join(f"; frame {entry[k]:.0f} ms{label}" for k, label in
                         (("render_ms", ""), ("render_shadows_ms", " with shadows")) if entry.get(k))
        print(f"{name:30s} step {entry['step_cpu_ms']:.4f} ms CPU ({entry['step_wall_ms']:.4f} wall), "
              f"×{entry['ratio_to_double_integrator']:.0f} the double integrator; with the CBF-MPC "
              f"{entry['closed_loop_cpu_ms']:.2f} ms{frames}")
    results["mismatch"] = {}
    careless = ["controller.margin=0"]
    for model in (None, "euler", "exact"):
        runs = {**{k: (t, []) for k, t in TRIALS.items()},
                "careless (vase 1.0, toy 0.05)": ({"vase": 1.0, "toy": 0.05}, careless)}
        for label, (theta, extra) in runs.items():
            m = results["mismatch"][f"{model or 'built-in'}: {label}"] = mismatch(model, theta, extra)
            o, f, c = m["one_step_m"], m["plan_end_m"], m["one_step_contact_m"]
            touch = (f"; {m['contact_steps']} steps in contact: median {c['median'] * 100:.1f} cm, "
                     f"max {c['max'] * 100:.1f} cm" if c else "")
            print(f"{model or 'built-in':8s} {label:30s} {m['steps']:3d} steps: one step median "
                  f"{o['median'] * 100:.2f} cm, p95 {o['p95'] * 100:.2f} cm, max {o['max'] * 100:.2f} cm; plan end median "
                  f"{f['median'] * 100:.1f} cm, max {f['max'] * 100:.1f} cm{touch}"
                  + (f"; toppled: {', '.join(m['toppled'])}" if m["toppled"] else ""))
    for exp in exps.values():
        close = getattr(exp.plant, "close", None)
        if close:
            close()
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
