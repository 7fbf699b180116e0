"""``chatmpc eval-intents``: the extractor of an experiment's config scored on a labelled set
(the scoring itself is :func:`chatmpc_core.language.evaluation.evaluate_extractor`)."""

from __future__ import annotations

import time
from pathlib import Path

from chatmpc_core.language.evaluation import evaluate_extractor, known_intents, read_dataset


def evaluate(config: Path, dataset: Path, overrides: list[str] | None = None, split: str | None = None) -> dict:
    """Build the experiment of ``config`` and score its extractor on ``dataset``.

    Returns a JSON-ready dict: ``config``, ``dataset``, ``extractor`` (class name),
    ``counts`` {prompts, in_scope, out_of_scope}, ``accuracy`` (in-scope prompts given their
    intent, or exactly their marker), ``rejection_rate`` (out-of-scope prompts rejected),
    ``false_rejection_rate`` (in-scope prompts rejected), ``question_rate`` (prompts answered
    with a question), ``failures`` (prompts on which the extractor raised: counted as not
    understood, the error in ``errors``), ``markers`` {n, exact_match, wrong_sign (any component moved against
    the label), spurious (a component moved that the label leaves at 0), single and multi:
    {n, exact_match, wrong_sign} over prompts with one or several labelled components},
    ``component_confusion`` {parameter: {expected sign: {predicted sign or "?" for a question:
    count}}}, ``per_intent`` {label: {n, correct, accuracy}}, ``confusion`` {label: {predicted,
    "none" or "question": count}}, ``errors`` [{line, prompt, expected, got, confidence,
    wrong_sign}], ``latency_ms`` {median, p50, p90, p95, mean, max} wall time per prompt after
    one warm-up call, ``cpu_ms`` {median, p90} the calling thread's processor time per prompt,
    ``build_seconds`` {experiment, extractor}. ``split``: only those rows of a corpus file
    (:func:`~chatmpc_core.language.evaluation.read_dataset`). Ratios are null when their set is empty;
    ``build_seconds.extractor`` is null for an extractor that does not time itself.
    """
    from chatmpc_core.runtime.experiment import load_experiment

    start = time.perf_counter()
    experiment = load_experiment(config, overrides)
    built = time.perf_counter() - start
    extractor = experiment.extractor
    parameters = [p.name for p in experiment.context.parameters]
    samples = read_dataset(dataset, known_intents(extractor), set(parameters), split)
    result = {
        "config": str(config), "dataset": str(dataset) + (f" ({split})" if split else ""),
        **evaluate_extractor(extractor, samples, parameters),
    }
    result["build_seconds"] = {"experiment": built, "extractor": extractor.build_seconds}
    return result
