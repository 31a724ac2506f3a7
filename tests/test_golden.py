"""No change of behaviour: two fixed generations give the recorded bytes and fixed evaluations the recorded numbers.

The record (``tests/golden/golden.json``, written by ``python tests/golden.py --write``) holds the library
versions and GL renderer it was made with; on another stack the bytes may legitimately differ, so the comparison
is skipped there with the differing versions named.
"""

from __future__ import annotations

import json

import pytest

from golden import EVALUATIONS, GENERATIONS, GOLDEN_FILE, differences, evaluate_case, file_digests, generate_case, stack


@pytest.fixture(scope="module")
def golden():
    want = json.loads(GOLDEN_FILE.read_text())
    have = stack()
    if have != want["stack"]:
        diff = {k: (want["stack"]["versions"].get(k), v) for k, v in have["versions"].items()
                if want["stack"]["versions"].get(k) != v}
        pytest.skip(f"golden record made on another stack (recorded, installed): {diff or have['gl_renderer']}; "
                    "install with -c constraints.txt")
    return want


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    out = tmp_path_factory.mktemp("golden")
    return out, {name: generate_case(name, out) for name in GENERATIONS}


@pytest.mark.parametrize("name", sorted(GENERATIONS))
def test_generation_bytes_are_unchanged(golden, datasets, name):
    _, roots = datasets
    assert differences(golden["generate"][name], file_digests(roots[name])) == []


@pytest.mark.parametrize("name", sorted(EVALUATIONS))
def test_evaluation_numbers_are_unchanged(golden, datasets, name):
    out, roots = datasets
    got = evaluate_case(name, roots[EVALUATIONS[name][0]], out)
    assert differences(golden["evaluate"][name], got) == []
