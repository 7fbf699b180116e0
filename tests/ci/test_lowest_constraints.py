"""The constraints of CI's lowest-versions step (.ci/lowest_constraints.py)."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / ".ci" / "lowest_constraints.py"
spec = importlib.util.spec_from_file_location("lowest_constraints", SCRIPT)
lowest = importlib.util.module_from_spec(spec)
spec.loader.exec_module(lowest)


def project(dependencies, **extras):
    return {"project": {"name": "demo", "dependencies": dependencies, "optional-dependencies": extras}}


@pytest.mark.parametrize(
    "requirement, expected",
    [
        ("numpy>=1.24", ("numpy", [], "1.24", None)),
        ("numpy >= 1.24 , <3", ("numpy", [], "1.24", None)),
        ("Sentence_Transformers>=3", ("Sentence_Transformers", [], "3", None)),
        ("transformers[serving]", ("transformers", ["serving"], None, None)),
        ("uvicorn[standard]>=0.29", ("uvicorn", ["standard"], "0.29", None)),
        ("tomli>=1.1; python_version < '3.11'", ("tomli", [], "1.1", "python_version < '3.11'")),
        ("pkg~=2.3.1", ("pkg", [], "2.3.1", None)),
        ("pkg==1.2.*", ("pkg", [], None, None)),
        ("pkg<2,!=1.5", ("pkg", [], None, None)),
        ("pkg (>=1.0)", ("pkg", [], "1.0", None)),
    ],
)
def test_a_requirement_gives_its_lower_bound(requirement, expected):
    assert lowest.parse(requirement) == expected


@pytest.mark.parametrize("requirement", ["pkg @ https://example.org/pkg.whl", "pkg >>1", "[nope]"])
def test_an_unreadable_requirement_is_named(requirement):
    with pytest.raises(ValueError, match="cannot read"):
        lowest.parse(requirement)


def test_pins_each_lower_bound_leaves_the_rest_free_and_takes_the_highest_bound():
    data = project(
        ["numpy>=1.24", "rich"],
        all=["pandas>=2", "scipy>=1.10", "demo[web]"],
        web=["fastapi>=0.110", "pandas>=2.1"],
        dev=["pytest>=8", "transformers[serving]"],
        other=["never>=1"],
    )
    assert lowest.lowest_constraints(data, ["all", "dev"]) == [
        "fastapi==0.110", "numpy==1.24", "pandas==2.1", "pytest==8", "scipy==1.10",
    ]
    assert lowest.lowest_constraints(data, []) == ["numpy==1.24"]


def test_versions_compare_as_numbers_and_names_as_pep_503():
    data = project(["Foo_Bar>=1.9", "foo-bar>=1.10", "foo.bar>=1.2"])
    assert lowest.lowest_constraints(data, []) == ["foo-bar==1.10"]


def test_a_marker_is_kept_on_its_own_line():
    data = project(["tomli>=1.1; python_version < '3.11'", "tomli>=2"])
    assert lowest.lowest_constraints(data, []) == ["tomli==2", "tomli==1.1; python_version < '3.11'"]


def test_an_unknown_extra_or_a_missing_project_table_is_a_clear_error():
    with pytest.raises(ValueError, match="no extra 'gpu' \\(its extras: all\\)"):
        lowest.lowest_constraints(project([], all=[]), ["gpu"])
    with pytest.raises(ValueError, match=r"no \[project\] table"):
        lowest.lowest_constraints({}, [])


def test_the_projects_own_file_pins_every_declared_lower_bound():
    data = lowest.tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    lines = lowest.lowest_constraints(data, ["all", "dev"])
    pinned = dict(line.split("==") for line in lines)
    project_ = data["project"]
    wanted = project_["dependencies"] + project_["optional-dependencies"]["all"] + project_["optional-dependencies"]["dev"]
    for requirement in wanted:
        name, _, bound, _ = lowest.parse(requirement)
        if bound is not None:
            assert lowest._version_key(pinned[lowest.canonical(name)]) >= lowest._version_key(bound), requirement
    # torch is pinned to the build CI installs first, so that pip never swaps it for another one.
    assert pinned["torch"].split(".")[:2] == ["2", "13"]


def test_the_command_writes_the_file_or_standard_output(tmp_path):
    pyproject = tmp_path / "pyproject.toml"
    pyproject.write_text('[project]\nname = "demo"\ndependencies = ["numpy>=1.24", "rich"]\n')
    out = tmp_path / "c.txt"
    run = [sys.executable, str(SCRIPT), "--pyproject", str(pyproject), "--extras", ""]
    assert subprocess.run([*run, str(out)], check=True).returncode == 0
    assert out.read_text() == "numpy==1.24\n"
    done = subprocess.run(run, capture_output=True, text=True, check=True)
    assert done.stdout == "numpy==1.24\n"
    pyproject.write_text("[project\n")
    bad = subprocess.run(run, capture_output=True, text=True)
    assert bad.returncode == 2 and str(pyproject) in bad.stderr
