"""A simulator as the plant: its per-step cost beside the built-in bicycle, and the model mismatch.

    python benchmarks/bench_sim_plants.py                 # 400 steps, 5 alternating repeats
    python benchmarks/bench_sim_plants.py --steps 200 --repeats 3 --json out.json

Per-step cost: ``plant.step(u)`` alone (CPU time of the thread, and wall time), for the built-in
``bicycle`` of configs/driving_case1.yaml and highway-env under the ``gymnasium`` plant of
configs/highway_case1.yaml, fed the same steering sequence, alternating plant by plant in each
repeat so that both see the same machine load; then the cost of one frame
(``plant.render()``), and of one closed-loop step with the config's MPPI (``act`` + ``step``).

Model mismatch: highway_case1's trial 2 (the report at 14 m) run closed loop with the plan
predicted; at every step the controller's one-step prediction of the position (its kinematic
bicycle from x(k) with u(k)) is compared with where highway-env put the car, and so is its plan's
position one second (``--ahead`` steps) ahead with where the car was then. The built-in plant,
the model itself, has zero error there by construction.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PLANTS = {
    "bicycle (built-in)": ROOT / "configs" / "driving_case1.yaml",
    "highway-env (gymnasium)": ROOT / "configs" / "highway_case1.yaml",
}
QUIET = ["user.type=scripted", "user.prompts=[]", "output.figures=false", "extractor.type=regex",
         "extractor.intents=intents/driving.yaml"]


def load(config: Path, extra: list[str] = ()):
    from chatmpc_core.runtime.experiment import load_experiment

    return load_experiment(config, [*QUIET, *extra])


def plant_steps(plant, steering: np.ndarray) -> tuple[float, float]:
    """CPU and wall milliseconds per ``plant.step`` over ``steering``; the trial restarts when
    the simulator's episode ends (a crash), so every step measured is a real one."""
    plant.reset()
    cpu = wall = 0.0
    for delta in steering:
        c, w = time.thread_time(), time.perf_counter()
        plant.step(np.array([delta]))
        cpu += time.thread_time() - c
        wall += time.perf_counter() - w
        if getattr(plant, "_done", False):
            plant.reset()
    return cpu / len(steering) * 1e3, wall / len(steering) * 1e3


def closed_loop(exp, steps: int) -> float:
    plant, controller = exp.plant, exp.controller
    x = plant.reset()
    controller.reset(x)
    start = time.thread_time()
    for _ in range(steps):
        x = plant.step(controller.act(x).u)
    return (time.thread_time() - start) / steps * 1e3


def render_cost(plant, frames: int = 20) -> float | None:
    plant.reset()
    if plant.render() is None:  # the first frame builds the viewer
        return None
    start = time.perf_counter()
    for _ in range(frames):
        plant.step(np.zeros(1))
        plant.render()
    return (time.perf_counter() - start) / frames * 1e3


def mismatch(ahead: int) -> dict:
    exp = load(PLANTS["highway-env (gymnasium)"], [
        "controller.predict_plan=true", "runtime.trials=1",
        "user.prompts=[{text: 'there is an obstacle on the right front!', "
        "when: {obstacle: unrecognized, distance_below: 14.0}}]",
    ])
    plant, controller = exp.plant, exp.controller
    model = plant.kinematic_model()
    x = plant.reset()
    controller.reset(x)
    theta = dict(exp.interpreter.theta)
    controller.set_theta(theta, x)
    one, far, plans, path = [], [], [], [x[:2].copy()]
    reported = False
    for k in range(exp.config.runtime.max_steps):
        unseen = next(o for o in exp.environment.obstacles if not o.recognized)
        if not reported and np.hypot(*(x[:2] - unseen.center)) < 14.0:
            theta["right_front"] = 1.0
            controller.set_theta(theta, x)
            reported = True
        action = controller.act(x)
        px, py, phi, v = x
        predicted = np.array([px + v * model.dt * math.cos(phi), py + v * model.dt * math.sin(phi)])
        x = plant.step(action.u)
        one.append(float(np.linalg.norm(x[:2] - predicted)))
        plans.append(action.plan)
        path.append(x[:2].copy())
        if np.hypot(*(x[:2] - exp.environment.goal)) <= exp.environment.goal_tolerance:
            break
    for k, plan in enumerate(plans):
        if plan is not None and k + ahead < len(path):
            far.append(float(np.linalg.norm(path[k + ahead] - plan[ahead - 1])))
    plant.close()
    q = lambda a, p: float(np.percentile(a, p))  # noqa: E731
    return {
        "steps": len(one), "reached_goal": bool(np.hypot(*(path[-1] - exp.environment.goal)) <= 2.0),
        "one_step_m": {"median": q(one, 50), "p95": q(one, 95), "max": max(one)},
        f"plan_{ahead}_steps_m": {"median": q(far, 50), "p95": q(far, 95), "max": max(far)},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--ahead", type=int, default=20, help="plan steps compared (20 = 1 s)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    exps = {name: load(path, ["runtime.trials=1"]) for name, path in PLANTS.items()}
    rng = np.random.default_rng(0)
    steering = np.clip(0.3 * rng.standard_normal(args.steps), -0.7, 0.7)
    cpu = {name: [] for name in exps}
    wall = {name: [] for name in exps}
    for _ in range(args.repeats):
        for name, exp in exps.items():
            c, w = plant_steps(exp.plant, steering)
            cpu[name].append(c)
            wall[name].append(w)
    results = {"steps": args.steps, "repeats": args.repeats, "plants": {}}
    base = statistics.median(cpu["bicycle (built-in)"])
    for name, exp in exps.items():
        entry = {
            "step_cpu_ms": statistics.median(cpu[name]), "step_wall_ms": statistics.median(wall[name]),
            "ratio_to_bicycle": statistics.median(cpu[name]) / base,
            "closed_loop_cpu_ms": closed_loop(exp, min(args.steps, 200)),
            "render_ms": render_cost(exp.plant) if hasattr(exp.plant, "render") else None,
        }
        results["plants"][name] = entry
        render = "no frames" if entry["render_ms"] is None else f"frame {entry['render_ms']:.2f} ms"
        print(f"{name:26s} step {entry['step_cpu_ms']:.4f} ms CPU ({entry['step_wall_ms']:.4f} wall), "
              f"×{entry['ratio_to_bicycle']:.0f} the bicycle; with MPPI {entry['closed_loop_cpu_ms']:.2f} ms; {render}")
    results["mismatch"] = m = mismatch(args.ahead)
    o, f = m["one_step_m"], m[f"plan_{args.ahead}_steps_m"]
    print(f"model mismatch over {m['steps']} steps (goal {m['reached_goal']}): one step median "
          f"{o['median'] * 100:.2f} cm, p95 {o['p95'] * 100:.2f} cm, max {o['max'] * 100:.2f} cm; "
          f"plan {args.ahead} steps ahead median {f['median']:.2f} m, p95 {f['p95']:.2f} m, max {f['max']:.2f} m")
    for exp in exps.values():
        close = getattr(exp.plant, "close", None)
        if close:
            close()
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
