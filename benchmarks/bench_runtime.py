"""What the runtime adds per control step, against a bare loop of the same components.

    python benchmarks/bench_runtime.py                  # both experiments, 5 repeats
    python benchmarks/bench_runtime.py --steps 400 --repeats 9 --json out.json

The reference is the bare loop ``u = controller.act(x); x = plant.step(u)`` over the same
steps, measured in the same process, alternating with the runtime so that both see the same
machine load. The runtime adds the θ queue, the user's observation, the accounting (distances,
continuous paths), the checks of every input and state, the trajectory row and the events; with
a listener also one :class:`StepFrame` per step. Reported: per-step CPU time of the control
thread (median over repeats; CPU time leaves out time the OS gave to other processes) and the
ratio runtime / bare loop. Threads are pinned to one before numpy loads.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CASES = {
    "navigation (cbf_mpc)": ROOT / "configs" / "navigation_env_a_regex.yaml",
    "driving (mppi)": ROOT / "configs" / "driving_case1.yaml",
}


def experiment(config: Path, steps: int):
    from chatmpc_core.runtime.experiment import load_experiment

    return load_experiment(config, [
        "runtime.trials=1", f"runtime.max_steps={steps}", "runtime.stop_at_goal=false",
        "user.type=scripted", "user.prompts=[]", "output.figures=false",
    ])


def bare(exp, steps: int) -> float:
    plant, controller = exp.plant, exp.controller
    x = plant.reset()
    controller.reset(x)
    controller.set_theta(exp.interpreter.theta, x)
    start = time.thread_time()
    for _ in range(steps):
        x = plant.step(controller.act(x).u)
    return (time.thread_time() - start) / steps


def runtime(exp, steps: int, listener: bool) -> float:
    from chatmpc_core.records.writer import RunRecord
    from chatmpc_core.runtime.runner import Runner, RunListener

    with tempfile.TemporaryDirectory() as out:
        runner = Runner(exp, RunRecord(Path(out), exp.raw.data, {}),
                        listener=RunListener() if listener else None)
        start = time.thread_time()
        summary = runner.run()
        elapsed = time.thread_time() - start
    return elapsed / summary["trials"][0]["steps"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    results = {}
    for name, config in CASES.items():
        exp = experiment(config, args.steps)
        times = {"bare loop": [], "runtime": [], "runtime + listener": []}
        bare(exp, 10)  # warm up solvers and caches
        for _ in range(args.repeats):
            times["bare loop"].append(bare(exp, args.steps))
            times["runtime"].append(runtime(exp, args.steps, listener=False))
            times["runtime + listener"].append(runtime(exp, args.steps, listener=True))
        ref = statistics.median(times["bare loop"])
        results[name] = {}
        print(f"{name}: {args.steps} steps, median of {args.repeats}")
        for label, values in times.items():
            per = statistics.median(values)
            results[name][label] = {"per_step_ms": per * 1e3, "ratio": per / ref}
            print(f"  {label:<20} {per * 1e3:8.3f} ms/step  ×{per / ref:.3f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
