#!/usr/bin/env python3
"""Write pip constraints that pin every declared lower bound of ``pyproject.toml``.

For each requirement of ``[project] dependencies`` and of the extras named (by default the
ones CI installs, ``all`` and ``dev``) that has a lower bound (``>=X``, ``~=X`` or ``==X``),
one line ``name==X`` is written; a requirement without a lower bound is left free, for pip to
resolve. Installing the project with these constraints (``pip install -c FILE -e '.[all,dev]'``)
installs the lowest versions its declared ranges allow, so that running the tests there proves
the ranges true. Where several requirements name one package, the highest lower bound wins,
since all of them must hold. A requirement on the project itself (``chatmpc[web]``) brings in
those extras' requirements.

Usage: python .ci/lowest_constraints.py [OUTPUT] [--pyproject PATH] [--extras all,dev]
(no OUTPUT: the constraints go to standard output).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

# PEP 508, as far as needed here: a name, optional [extras], specifiers, an optional marker.
_REQUIREMENT = re.compile(
    r"""^\s*(?P<name>[A-Za-z0-9](?:[A-Za-z0-9._-]*[A-Za-z0-9])?)\s*
        (?:\[(?P<extras>[^\]]*)\])?\s*
        (?P<specs>[^;@]*?)\s*
        (?:;\s*(?P<marker>.+?))?\s*$""",
    re.VERBOSE,
)
_SPEC = re.compile(r"^\s*(?P<op>~=|===|==|!=|<=|>=|<|>)\s*(?P<version>[A-Za-z0-9][^\s,]*)\s*$")
_LOWER_OPS = (">=", "~=", "==")


def canonical(name: str) -> str:
    """The PEP 503 form of a distribution name (``Sentence_Transformers`` -> ``sentence-transformers``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _version_key(version: str) -> tuple:
    """A sort key for plain release versions (``1.10`` above ``1.9``); others sort as text."""
    parts = re.findall(r"\d+|[A-Za-z]+", version)
    return tuple((0, int(p)) if p.isdigit() else (-1, p) for p in parts)


def parse(requirement: str) -> tuple[str, list[str], str | None, str | None]:
    """``(name, extras, lower bound or None, marker or None)`` of one requirement string."""
    match = _REQUIREMENT.match(requirement)
    if match is None or "@" in requirement.split(";")[0]:
        raise ValueError(f"cannot read the requirement {requirement!r} (name, [extras], specifiers, ; marker)")
    extras = [e.strip() for e in (match["extras"] or "").split(",") if e.strip()]
    lower = None
    specs = match["specs"].strip()
    if specs.startswith("(") and specs.endswith(")"):
        specs = specs[1:-1]
    for spec in filter(None, (s.strip() for s in specs.split(","))):
        found = _SPEC.match(spec)
        if found is None:
            raise ValueError(f"cannot read the version specifier {spec!r} in {requirement!r}")
        op, version = found["op"], found["version"]
        if op in _LOWER_OPS and "*" not in version:
            if lower is None or _version_key(version) > _version_key(lower):
                lower = version
    return match["name"], extras, lower, match["marker"]


def lowest_constraints(pyproject: dict, extras: list[str]) -> list[str]:
    """The constraint lines ``name==X`` (sorted by name) for the dependencies and ``extras``."""
    project = pyproject.get("project")
    if not isinstance(project, dict):
        raise ValueError("pyproject.toml has no [project] table")
    self_name = canonical(project.get("name", ""))
    optional = project.get("optional-dependencies", {})
    bounds: dict[tuple[str, str | None], str] = {}
    seen_extras: set[str] = set()

    def take(requirements: list[str]) -> None:
        for requirement in requirements:
            name, req_extras, lower, marker = parse(requirement)
            if canonical(name) == self_name:
                for extra in req_extras:
                    add_extra(extra)
                continue
            if lower is None:
                continue
            key = (canonical(name), marker)
            if key not in bounds or _version_key(lower) > _version_key(bounds[key]):
                bounds[key] = lower

    def add_extra(extra: str) -> None:
        if extra in seen_extras:
            return
        if extra not in optional:
            known = ", ".join(sorted(optional)) or "none"
            raise ValueError(f"pyproject.toml has no extra {extra!r} (its extras: {known})")
        seen_extras.add(extra)
        take(optional[extra])

    take(project.get("dependencies", []))
    for extra in extras:
        add_extra(extra)
    lines = []
    for (name, marker), version in sorted(bounds.items(), key=lambda item: (item[0][0], item[0][1] or "")):
        lines.append(f"{name}=={version}" + (f"; {marker}" if marker else ""))
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("output", nargs="?", help="file to write (default: standard output)")
    parser.add_argument("--pyproject", default=str(Path(__file__).resolve().parent.parent / "pyproject.toml"))
    parser.add_argument("--extras", default="all,dev", help="comma-separated extras (default: all,dev)")
    args = parser.parse_args(argv)
    try:
        with open(args.pyproject, "rb") as handle:
            pyproject = tomllib.load(handle)
        extras = [e.strip() for e in args.extras.split(",") if e.strip()]
        lines = lowest_constraints(pyproject, extras)
    except (OSError, tomllib.TOMLDecodeError, ValueError) as error:
        print(f"lowest_constraints: {args.pyproject}: {error}", file=sys.stderr)
        return 2
    text = "".join(line + "\n" for line in lines)
    if args.output:
        Path(args.output).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
