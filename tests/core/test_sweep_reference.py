"""The bundled sweeps give the same rows as the saved reference, row for row, floats within a
relative 1e-9 (fixed seeds; any machine's numpy)."""

import importlib.util
import math

import numpy as np

from conftest import ROOT

spec = importlib.util.spec_from_file_location("sweep_rows", ROOT / "benchmarks" / "sweep_rows.py")
sweep_rows = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sweep_rows)


def test_bundled_sweeps_match_the_reference_row_for_row_within_1e_9():
    reference = sweep_rows.read_reference()
    assert {r["sweep"] for r in reference} == set(sweep_rows.SHRINK)
    assert {r["inputs"]["kind"] for r in reference} == {"updater_only", "closed_loop"}
    assert sweep_rows.compare(sweep_rows.record_rows(), reference) == []


def test_the_comparison_names_a_changed_row():
    reference = sweep_rows.read_reference()
    changed = [dict(r) for r in reference]
    changed[3]["prompts"] += 1
    assert sweep_rows.compare(changed, reference) == [
        f"row 3 ({reference[3]['sweep']}, {reference[3]['key']}): prompts differ"
    ]
    assert sweep_rows.compare(changed[:-1], reference)[0].startswith(f"{len(reference) - 1} rows")


def _floats(row, path=()):
    if isinstance(row, dict):
        for k, v in row.items():
            yield from _floats(v, (*path, k))
    elif isinstance(row, list):
        for i, v in enumerate(row):
            yield from _floats(v, (*path, i))
    elif isinstance(row, float) and math.isfinite(row) and row != 0:
        yield path


def _set(row, path, value):
    for part in path[:-1]:
        row = row[part]
    row[path[-1]] = value


def _get(row, path):
    for part in path:
        row = row[part]
    return row


def test_floats_that_differ_in_their_last_bits_still_match_and_larger_differences_do_not():
    import copy

    reference = sweep_rows.read_reference()
    row = next(r for r in reference if list(_floats(r)))
    path = next(_floats(row))
    value = _get(row, path)
    nudged = copy.deepcopy(row)
    _set(nudged, path, float(np.nextafter(value, np.inf)))
    assert sweep_rows.compare([nudged], [row]) == []
    moved = copy.deepcopy(row)
    _set(moved, path, value * (1 + 1e-6))
    assert sweep_rows.compare([moved], [row]) == [f"row 0 ({row['sweep']}, {row['key']}): {path[0]} differ"]


def test_run_keys_come_from_inputs_rounded_to_12_significant_digits():
    from chatmpc_core.sweep.keys import round_significant

    x = np.array([0.1 + 0.2, 12.575552480763491, -3.0e-7, 0.0, np.inf])
    last_bit = np.nextafter(x[:3], np.inf)
    assert (round_significant(x[:3]) == round_significant(last_bit)).all()
    assert round_significant(x)[3] == 0.0 and np.isinf(round_significant(x)[4])
    assert round_significant([1.23456789012345])[0] == 1.23456789012
