"""Running an experiment: assembling it, the control loop, run control, trials, the session,
replay and the terminal chat."""

from chatmpc_core._lazy import lazy_exports

_EXPORTS = {
    "Experiment": "experiment",
    "environment_of": "experiment",
    "Builder": "experiment",
    "build": "experiment",
    "load_experiment": "experiment",
    "evaluate": "scoring",
    "ReplayPlan": "replay",
    "prepare": "replay",
    "ReplayRecord": "replay",
    "trial_line": "lines",
    "MAX_CONTROLLER_FAULTS": "runner",
    "SUMMARY_EVERY_S": "runner",
    "WorkerFault": "runner",
    "InterpreterWorker": "runner",
    "Runner": "runner",
    "RunControl": "runner",
    "RunListener": "runner",
    "StepFrame": "runner",
    "TrialStats": "runner",
    "ENDINGS": "trials",
    "ObstacleField": "trials",
    "obstacle_dicts": "trials",
    "TrajectorySchema": "trials",
    "plugin_distributions": "session",
    "sigterm_as_interrupt": "session",
    "run_session": "session",
    "QUIT": "chat",
    "NO_USER": "chat",
    "REPLY_WAIT_S": "chat",
    "terminal_chat": "chat",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = list(_EXPORTS)
