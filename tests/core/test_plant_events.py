"""The runtime's side of simulator plants: ``Plant.events`` into the trial's statistics and
console line, ``Plant.render`` for listeners and the record's video, ``Plant.close`` at the end.

The plants here are the bundled double integrator with a few lines added, so that each contract
(and each way of breaking it) is exercised on its own; the real simulators are tested in
tests/plugins/test_gymnasium_plant.py and tests/e2e/test_highway.py."""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import pytest
from conftest import ROOT

from chatmpc_core.testing import chatmpc_plugins  # noqa: F401  (the fixture)
from chatmpc_core import hookimpl
from chatmpc_core.records.writer import RunRecord
from chatmpc_core.runtime.control import RunListener
from chatmpc_core.runtime.lines import trial_line
from chatmpc_core.runtime.runner import Runner
from chatmpc_core.runtime.session import run_session
from chatmpc_plugins.plants.double_integrator import DoubleIntegrator

FAKE = ROOT / "tests" / "data" / "fake_env.yaml"


class Reporting(DoubleIntegrator):
    """Says it knocked the vase over at step 5 and bumped into a 'wall' at step 3."""

    closed = 0

    def reset(self):
        self.k = 0
        return super().reset()

    def step(self, u):
        self.k += 1
        return super().step(u)

    def events(self):
        moved = 0.42 if self.k >= 5 else 0.0
        return {"collided_with": ["wall"] if self.k == 3 else [],
                "objects": {"vase": {"contact": self.k >= 5, "displacement_m": moved, "toppled": self.k >= 5}}}

    def render(self):
        frame = np.zeros((40, 60, 3), np.uint8)
        frame[:, : self.k % 60] = 200  # a bar that grows with the steps
        return frame

    def close(self):
        Reporting.closed += 1


class BadEvents(DoubleIntegrator):
    def events(self):
        return {"collided_with": "vase"}  # a name, not a list of names


class BrokenRender(DoubleIntegrator):
    calls = 0

    def render(self):
        BrokenRender.calls += 1
        raise RuntimeError("no display")


class SlowRender(Reporting):
    def render(self):
        time.sleep(0.05)
        return super().render()


@hookimpl
def register_plants(register):
    register("reporting", Reporting)
    register("slow_render", SlowRender)
    register("bad_events", BadEvents)
    register("broken_render", BrokenRender)


class Frames(RunListener):
    frames_hz = 1e9  # as often as there are steps

    def __init__(self):
        self.images = []

    def on_image(self, trial, step, image):
        self.images.append((trial, step, image))


@pytest.fixture
def plugins(chatmpc_plugins):  # noqa: F811
    import fakes

    chatmpc_plugins.register(fakes)
    chatmpc_plugins.register(sys.modules[__name__], name="simulated_plants")
    return chatmpc_plugins


def run(plugins, tmp_path, plant, *sets, listener=None):
    exp = plugins.load(FAKE, [f"plant.type={plant}", "runtime.trials=2", "runtime.max_steps=12",
                              "runtime.stop_at_goal=false", *sets])
    summary = run_session(exp, tmp_path / "rec", listener=listener, figures=False)
    events = [json.loads(line) for line in (tmp_path / "rec" / "events.jsonl").read_text().splitlines()]
    return summary, events


def test_events_join_the_collisions_and_the_objects_go_into_the_summary(plugins, tmp_path):
    Reporting.closed = 0
    summary, events = run(plugins, tmp_path, "reporting")
    trial = summary["trials"][0]
    assert trial["collided_with"] == ["wall"] and trial["collided"]
    assert trial["objects"] == {"vase": {"contact": True, "displacement_m": 0.42, "toppled": True}}
    assert "vase toppled (moved 0.42 m)" in trial_line(trial)
    end = next(e for e in events if e["event"] == "trial_end")
    assert end["objects"] == trial["objects"]
    assert Reporting.closed == 1  # released once the run is over


def test_a_plant_without_events_leaves_the_summary_as_it_was(plugins, tmp_path):
    summary, _ = run(plugins, tmp_path, "double_integrator")
    trial = summary["trials"][0]
    assert "objects" not in trial and "video" not in trial
    plant = plugins.load(FAKE).plant
    assert plant.events() is None and plant.render() is None and plant.close() is None


def test_bad_events_end_the_trial_with_an_error_and_the_run_goes_on(plugins, tmp_path):
    summary, _ = run(plugins, tmp_path, "bad_events")
    assert [t["ended_by"] for t in summary["trials"]] == ["error", "error"]
    assert "reported bad events" in summary["errors"][0]["error"]
    assert "list of names" in summary["errors"][0]["error"]


def test_frames_reach_a_listener_that_asks_and_the_video_is_written(plugins, tmp_path):
    listener = Frames()
    summary, events = run(plugins, tmp_path, "reporting", "output.video=true", "output.video_fps=5",
                          listener=listener)
    assert listener.images and all(img.shape == (40, 60, 3) for _, _, img in listener.images)
    assert [s for t, s, _ in listener.images if t == 1] == list(range(1, 13))  # every step
    import imageio.v3 as iio

    video = tmp_path / "rec" / summary["trials"][0]["video"]
    frames = iio.imread(video, index=None)
    # Δt = 0.2 s at 5 frames per second: every step, the trial's first picture included.
    assert frames.shape[:3] == (13, 40, 60)
    assert [e["path"] for e in events if e["event"] == "video"] == ["videos/trial_01.gif", "videos/trial_02.gif"]


def test_a_plant_that_cannot_render_gives_no_video_and_says_why(plugins, tmp_path):
    summary, events = run(plugins, tmp_path, "double_integrator", "output.video=true")
    assert "video" not in summary["trials"][0]
    assert {e["reason"] for e in events if e["event"] == "video"} == {"the plant gave no frames (it does not render)"}


def test_a_render_that_raises_is_reported_once_and_physics_goes_on(plugins, tmp_path):
    BrokenRender.calls = 0
    summary, events = run(plugins, tmp_path, "broken_render", listener=Frames())
    assert [t["ended_by"] for t in summary["trials"]] == ["max_steps", "max_steps"]
    errors = [e for e in events if e["event"] == "render_error"]
    assert len(errors) == 1 and "no display" in errors[0]["error"] and BrokenRender.calls == 1


def test_nobody_asking_means_no_frame_is_rendered(plugins, tmp_path):
    BrokenRender.calls = 0
    exp = plugins.load(FAKE, ["plant.type=broken_render", "runtime.trials=1", "runtime.max_steps=5"])
    Runner(exp, RunRecord(tmp_path / "rec", exp.raw.data, {})).run()
    assert BrokenRender.calls == 0


def test_a_slow_renderer_is_asked_less_often_than_the_listener_wants(plugins, tmp_path):
    # A frame that takes 50 ms is followed by the next live one 200 ms later at the earliest:
    # the twelve fast steps of a trial after the first frame get none.
    listener = Frames()
    run(plugins, tmp_path, "slow_render", listener=listener)
    assert [s for t, s, _ in listener.images] == [1, 1]
