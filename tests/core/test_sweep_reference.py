"""The bundled sweeps give the same rows as the saved reference, row for row (fixed seeds)."""

import importlib.util

from conftest import ROOT

spec = importlib.util.spec_from_file_location("sweep_rows", ROOT / "benchmarks" / "sweep_rows.py")
sweep_rows = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sweep_rows)


def test_bundled_sweeps_match_the_reference_row_for_row():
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
