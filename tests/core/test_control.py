"""Steering a run from other threads (RunControl), watching it (RunListener), and run_session."""

import json
import threading
import time
from pathlib import Path

import pytest

from chatmpc_core.runtime.experiment import load_experiment
from chatmpc_core.records.writer import RunRecord
from chatmpc_core.runtime.runner import RunControl, Runner, RunListener, StepFrame
from chatmpc_core.runtime.session import run_session

DATA = Path(__file__).parents[1] / "data"
QUIET = ["user.prompts=[]"]
FAST_REALTIME = ["runtime.realtime=true", "plant.dt=0.01", "runtime.stop_at_goal=false"]


def experiment(registry, overrides=()):
    return load_experiment(DATA / "fake_env.yaml", list(overrides), registry=registry)


def events(out):
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


class Frames(RunListener):
    """Keeps every frame; calls ``at(frame)`` for each (on the control thread)."""

    def __init__(self, at=None):
        self.frames: list[StepFrame] = []
        self.interpretations = []
        self.kinds = []
        self.ends = []
        self.run_end = None
        self.interpreted = threading.Event()
        self.at = at

    def on_step(self, frame):
        self.frames.append(frame)
        if self.at:
            self.at(frame)

    def on_interpretation(self, trial, step, result):
        self.interpretations.append((trial, step, result))
        self.interpreted.set()

    def on_trial_end(self, stats):
        self.ends.append(stats)

    def on_event(self, kind, data):
        self.kinds.append(kind)

    def on_run_end(self, summary):
        self.run_end = summary


def start(runner):
    box = {}
    thread = threading.Thread(target=lambda: box.setdefault("summary", runner.run()), daemon=True)
    thread.start()
    return thread, box


def wait_for(condition, timeout=20.0):
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.005)


def test_pause_holds_the_loop_and_resume_goes_on(tmp_path, registry):
    exp = experiment(registry, [*QUIET, *FAST_REALTIME, "runtime.trials=1", "runtime.max_steps=30"])
    control = RunControl()
    listener = Frames(at=lambda f: f.step == 5 and f.u is not None and control.pause())
    thread, box = start(Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), control=control, listener=listener))
    wait_for(lambda: control.state == "paused" and control.step == 6)
    time.sleep(0.15)  # fifteen steps' worth of wall time
    assert len(listener.frames) == 6 and control.paused and control.step == 6
    control.resume()
    thread.join(10)
    assert box["summary"]["trials"][0]["steps"] == 30 and control.state == "finished"
    after = listener.frames[6]
    assert after.step == 6 and after.interval_ms >= 140
    # Pacing starts afresh after the pause: one step per Δt, not a burst of catch-up steps.
    assert sum(f.interval_ms for f in listener.frames[7:30]) >= 0.9 * 23 * 10


def test_speed_scales_realtime_pacing_and_is_clamped(tmp_path, registry):
    control = RunControl()
    assert control.set_speed(100) == 4.0 and control.set_speed(0.01) == 0.25
    assert control.set_speed(4) == control.speed == 4.0
    exp = experiment(registry, [*QUIET, *FAST_REALTIME, "plant.dt=0.04", "runtime.trials=1", "runtime.max_steps=26"])
    listener = Frames()
    Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), control=control, listener=listener).run()
    elapsed = sum(f.interval_ms for f in listener.frames[1:26]) / 1e3
    assert 0.9 * 0.25 <= elapsed < 0.7  # 25 steps of 0.04 s at ×4: 0.25 s (×1 would be 1 s)


def test_next_trial_ends_the_trial_now(tmp_path, registry):
    exp = experiment(registry, QUIET)
    control = RunControl()
    listener = Frames(at=lambda f: f.trial == 1 and f.step == 10 and f.u is not None and control.next_trial())
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), control=control, listener=listener).run()
    t1, t2, t3 = summary["trials"]
    assert t1["ended_by"] == "user" and t1["steps"] == 11 and not t1["reached_goal"] and t1["complete"]
    assert t2["ended_by"] == t3["ended_by"] == "goal" and t2["steps"] > 11
    assert [e["ended_by"] for e in events(tmp_path) if e["event"] == "trial_end"] == ["user", "goal", "goal"]
    assert len((tmp_path / "trajectories" / "trial_01.csv").read_text().splitlines()) == 12
    last = [f for f in listener.frames if f.trial == 1][-1]
    assert last.step == 11 and last.u is None  # the final sample, with no input applied


def test_restart_trial_runs_the_same_trial_again_from_x0(tmp_path, registry):
    plain = Runner(experiment(registry, QUIET), RunRecord(tmp_path / "plain", {}, {})).run()
    exp = experiment(registry, QUIET)
    control = RunControl()
    restarted = []

    def at(frame):
        if frame.trial == 2 and frame.step == 7 and not restarted:
            restarted.append(frame.step)
            control.restart_trial()

    out = tmp_path / "restarted"
    listener = Frames(at=at)
    summary = Runner(exp, RunRecord(out, exp.raw.data, {}), control=control, listener=listener).run()
    assert [t["index"] for t in summary["trials"]] == [1, 2, 3]
    assert [t["steps"] for t in summary["trials"]] == [t["steps"] for t in plain["trials"]]
    assert summary["trials"][1]["min_distance"] == plain["trials"][1]["min_distance"]
    kinds = [e["event"] for e in events(out)]
    assert kinds.count("trial_start") == 4 and kinds.count("trial_restart") == 1
    starts = [e for e in events(out) if e["event"] == "trial_start"]
    assert starts[1]["x0"] == starts[2]["x0"] and starts[1]["trial"] == starts[2]["trial"] == 2
    rows = (out / "trajectories" / "trial_02.csv").read_text().splitlines()
    assert len(rows) == summary["trials"][1]["steps"] + 1


def test_stop_ends_the_run_cleanly(tmp_path, registry):
    exp = experiment(registry, QUIET)
    control = RunControl()
    listener = Frames(at=lambda f: f.trial == 2 and f.step == 4 and control.stop())
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), control=control, listener=listener).run()
    assert summary["complete"] and not summary["interrupted"] and len(summary["trials"]) == 2
    assert summary["trials"][1]["ended_by"] == "stop" and summary["trials"][1]["steps"] == 5
    assert json.loads((tmp_path / "summary.json").read_text())["complete"]
    assert "interrupted" not in [e["event"] for e in events(tmp_path)]
    assert listener.run_end["complete"] and control.state == "finished"


def test_a_prompt_said_during_a_trial_is_submitted_at_the_next_step(tmp_path, registry):
    exp = experiment(registry, [*QUIET, "runtime.trials=1"])
    control = RunControl()
    listener = Frames(at=lambda f: f.step == 10 and f.u is not None and control.say("faster please"))
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), control=control, listener=listener).run()
    gains = exp.controller.calls
    assert gains[:12] == [0.5] * 12 and gains[12] == pytest.approx(0.7)
    [prompt] = [e for e in events(tmp_path) if e["event"] == "prompt"]
    assert prompt["step"] == 11 and prompt["source"] == "console" and prompt["trial"] == 1
    assert prompt["time"] == pytest.approx(11 * 0.2)
    [interp] = [e for e in events(tmp_path) if e["event"] == "interpretation"]
    assert interp["step"] == 12 and interp["theta_after"] == pytest.approx({"gain": 0.7})
    assert summary["trials"][0]["prompts_during"] == ["faster please"]
    assert listener.frames[12].theta == pytest.approx({"gain": 0.7})


def test_hold_between_trials_waits_and_interprets_prompts_at_once(tmp_path, registry):
    exp = experiment(registry, [*QUIET, "runtime.trials=3"])
    control = RunControl(hold_between_trials=True)
    listener = Frames()
    thread, box = start(Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), control=control, listener=listener))
    time.sleep(0.05)
    assert control.state == "waiting" and control.trial == 0 and not listener.frames
    control.say("faster please", source="page")
    assert listener.interpreted.wait(10)
    assert listener.interpretations[0][:2] == (1, None) and exp.interpreter.theta == pytest.approx({"gain": 0.7})
    assert control.state == "waiting" and not listener.frames  # interpreted, and still holding
    control.start()
    wait_for(lambda: len(listener.ends) == 1 and control.state == "waiting")
    control.next_trial()  # starts trial 2 when holding
    wait_for(lambda: len(listener.ends) == 2 and control.state == "waiting")
    control.stop()
    thread.join(10)
    summary = box["summary"]
    assert summary["complete"] and [t["index"] for t in summary["trials"]] == [1, 2]
    assert summary["trials"][0]["prompts"] == ["faster please"]
    assert summary["trials"][0]["theta"] == pytest.approx({"gain": 0.7})
    [prompt] = [e for e in events(tmp_path) if e["event"] == "prompt"]
    assert prompt["source"] == "page" and prompt["step"] is None and prompt["trial"] == 1


def test_frames_carry_what_a_live_view_draws(tmp_path, registry):
    exp = experiment(registry, [*QUIET, "runtime.trials=1"])
    listener = Frames()
    Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), listener=listener).run()
    first, second = listener.frames[:2]
    assert first.heading is None and first.interval_ms is None  # at rest: no heading yet
    assert second.heading == pytest.approx(0.785398, abs=1e-3)  # off towards the goal, at 45°
    assert first.position == [-5.0, -5.0] and len(first.u) == 2 and first.theta == {"gain": 0.5}
    assert first.obstacles == [{"name": "vase", "center": [-1.0, -3.0], "radius": 0.5, "recognized": True}]
    assert second.interval_ms >= 0 and first.plan is None and first.fallback is None
    kinds = [e["event"] for e in events(tmp_path)]
    assert listener.kinds == kinds  # every record event, in order


def test_a_listener_that_raises_does_not_stop_the_run(tmp_path, registry):
    class Broken(RunListener):
        def on_step(self, frame):
            raise RuntimeError("view broke")

    exp = experiment(registry, [*QUIET, "runtime.trials=1"])
    summary = Runner(exp, RunRecord(tmp_path, exp.raw.data, {}), listener=Broken()).run()
    assert summary["complete"] and summary["trials"][0]["reached_goal"]
    [err] = [e for e in events(tmp_path) if e["event"] == "listener_error"]
    assert err["method"] == "on_step" and "view broke" in err["error"]


# --- run_session --------------------------------------------------------------------------------


def test_run_session_writes_the_whole_record(tmp_path, registry, monkeypatch):
    import chatmpc_core.records.figures as figures
    from chatmpc_core.records.writer import RECORD_FORMAT

    exp = experiment(registry, ["output.figures=true"])
    drawn = []
    real = figures.draw_all

    def draw_all(out, summary, trials, env, invert_y=False):
        drawn.append(json.loads((out / "summary.json").read_text())["complete"])
        return real(out, summary, trials, env, invert_y)

    monkeypatch.setattr(figures, "draw_all", draw_all)
    listener = Frames()
    summary = run_session(exp, tmp_path / "run", listener=listener)
    out = tmp_path / "run"
    assert drawn == [False]  # the summary says incomplete while the figures are drawn
    written = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and written == {"record_format": RECORD_FORMAT, **json.loads(json.dumps(summary))}
    assert listener.run_end is summary
    for name in ("config.yaml", "versions.json", "events.jsonl", "trajectories/trial_03.csv",
                 "figures/trajectories.png", "figures/theta.png"):
        assert (out / name).stat().st_size > 0, name
    versions = json.loads((out / "versions.json").read_text())
    assert versions["plugins"]["controller:proportional"] and versions["plugins"]["plant:double_integrator"] == "chatmpc"


def test_run_session_without_figures_and_with_a_kill_while_drawing(tmp_path, registry, monkeypatch):
    import chatmpc_core.records.figures as figures

    summary = run_session(experiment(registry), tmp_path / "plain", figures=False)
    assert summary["complete"] and not (tmp_path / "plain" / "figures").exists()

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(figures, "draw_all", killed)
    with pytest.raises(KeyboardInterrupt):
        run_session(experiment(registry, ["output.figures=true"]), tmp_path / "killed")
    assert not json.loads((tmp_path / "killed" / "summary.json").read_text())["complete"]


def test_run_session_into_a_record_of_the_same_protocol(registry):
    from chatmpc_core.records.writer import Record

    class Memory:
        def __init__(self):
            self.events, self.rows, self.summaries = [], [], []

        def event(self, kind, **data):
            self.events.append(kind)

        def start_trajectory(self, trial, columns):
            self.rows.append([columns])

        def row(self, values):
            self.rows[-1].append(values)

        def end_trajectory(self):
            pass

        def summary(self, data):
            self.summaries.append(data["complete"])

        def close(self):
            pass

    memory: Record = Memory()
    summary = run_session(experiment(registry), None, record=memory)
    assert summary["complete"] and memory.summaries[-1] is True and False in memory.summaries
    assert memory.events.count("trial_end") == 3 and len(memory.rows) == 3
    assert len(memory.rows[0]) == summary["trials"][0]["steps"] + 1
    with pytest.raises(ValueError):
        run_session(experiment(registry), None)
