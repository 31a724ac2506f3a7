"""The constraints file that `make setup` installs with pins the stack the golden bytes were recorded on."""

from __future__ import annotations

import json
import re
from pathlib import Path

import tomllib

from tablesim import versions

ROOT = Path(__file__).resolve().parents[1]


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    return pins


def _name(requirement: str) -> str:
    return re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.-]+", requirement).group(0)).lower()


def test_every_line_is_an_exact_pin():
    lines = [x.split("#")[0].strip() for x in (ROOT / "constraints.txt").read_text().splitlines()]
    assert [x for x in lines if x and not re.fullmatch(r"[A-Za-z0-9_.-]+==[A-Za-z0-9_.+]+", x)] == []


def test_every_declared_dependency_is_pinned():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = [*project["dependencies"], *project["optional-dependencies"]["dev"]]
    assert [r for r in declared if _name(r) not in _pins()] == []


def test_the_golden_record_was_made_on_the_pinned_stack():
    pins = _pins()
    records = json.loads((ROOT / "tests" / "golden" / "golden.json").read_text())["records"]
    dist = {key: next((d for d in names if _name(d) in pins), names[0]) for key, names in versions.DECIDING.items()}
    for record in records:
        recorded = record["stack"]["versions"]
        differ = {k: (v, pins.get(_name(dist.get(k, k)))) for k, v in recorded.items()
                  if k != "python" and v is not None and pins.get(_name(dist.get(k, k))) != v.split("+")[0]}
        assert differ == {}, record["cpu"]
