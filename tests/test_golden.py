"""No change of behaviour: two fixed generations give the recorded bytes and fixed evaluations the recorded numbers.

The record (``tests/golden/golden.json``, written by ``python tests/golden.py --write``) holds one record per CPU
kind, each with the library versions and GL renderer it was made with; on another stack the bytes may legitimately
differ, so the comparison is skipped there with the differing versions named, and so it is on a CPU kind that has
no record when the outputs match no other kind's (numpy's and OpenBLAS's kernels differ in the last bits).
"""

from __future__ import annotations

import pytest

from golden import (
    EVALUATIONS,
    GENERATIONS,
    cpu_signature,
    differences,
    evaluate_case,
    file_digests,
    generate_case,
    load_records,
    stack,
)


@pytest.fixture(scope="module")
def golden():
    """The records made on this stack (skipped, naming the differences, when there are none)."""
    records, have = load_records(), stack()
    same = [r for r in records if r["stack"] == have]
    if not same:
        want = records[-1]["stack"]
        diff = {k: (want["versions"].get(k), v) for k, v in have["versions"].items() if want["versions"].get(k) != v}
        pytest.skip(f"golden record made on another stack (recorded, installed): {diff or have['gl_renderer']}; "
                    "install with -c constraints.txt")
    return same


def check(records: list[dict], kind: str, name: str, got) -> None:
    """``got`` equals the ``kind`` ("generate" / "evaluate") output ``name`` of one of ``records``; else fail with
    the differences from this CPU kind's record, or skip when this CPU kind has none (a record may leave out
    a case whose output changed on purpose where that CPU kind could not record it again)."""
    if any(name in r[kind] and differences(r[kind][name], got) == [] for r in records):
        return
    cpu = cpu_signature()
    mine = [r for r in records if r["cpu"] == cpu and name in r[kind]]
    if not mine:
        pytest.skip(f"no golden record of {kind} {name!r} for this CPU kind {cpu} (recorded: "
                    f"{[r['cpu'] for r in records if name in r[kind]]}), and the outputs match no other kind's; "
                    f"record one with: python tests/golden.py --add")
    assert differences(mine[0][kind][name], got) == []


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    out = tmp_path_factory.mktemp("golden")
    return out, {name: generate_case(name, out) for name in GENERATIONS}


@pytest.mark.parametrize("name", sorted(GENERATIONS))
def test_generation_bytes_are_unchanged(golden, datasets, name):
    _, roots = datasets
    check(golden, "generate", name, file_digests(roots[name]))


@pytest.mark.parametrize("name", sorted(EVALUATIONS))
def test_evaluation_numbers_are_unchanged(golden, datasets, name):
    out, roots = datasets
    check(golden, "evaluate", name, evaluate_case(name, roots[EVALUATIONS[name][0]], out))
