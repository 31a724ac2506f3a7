"""Golden outputs: the sha256 of every file of two small fixed generations and the numbers of fixed evaluations.

A refactoring that must not change behaviour is checked against ``tests/golden/golden.json`` by
``tests/test_golden.py``. The bytes depend on the libraries that decide them (mujoco, numpy, opencv, ...) and on
the GL renderer, so the file records those too and the test only compares on the same stack (the one the
tested constraints file ``constraints.txt`` installs). They also depend on the CPU's kind: numpy picks its SIMD
kernels and OpenBLAS its BLAS kernels at run time (AVX-512 or AVX2), which round differently in the last bits of
poses and model normals, and physics settling carries those bits into layouts and images. So the file holds one
record per CPU kind (``cpu_signature``): the outputs must equal a record made on this stack, and where none of
them matches, the record of this CPU kind names the differences; a CPU kind without a record is skipped, named.

Record anew (only when a change of bytes is intended, and say why in the commit); ``--write`` keeps only this
machine's record (the others may be stale), ``--add`` adds or replaces this CPU kind's record and keeps the others
(when nothing but the CPU differs):

    .venv/bin/python tests/golden.py --write
    .venv/bin/python tests/golden.py --add
"""

from __future__ import annotations

import ctypes
import glob
import hashlib
import json
import math
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

from tablesim import versions
from tablesim.camera import DEFAULT_CAMERA

GOLDEN_FILE = Path(__file__).parent / "golden" / "golden.json"
CAMERA = {"width": 160, "height": 120, "fy": DEFAULT_CAMERA.scaled(160, 120).fy}  # 107.4 px

#: name -> GenerateConfig keywords (one worker; the worker count never changes the bytes, tested elsewhere).
GENERATIONS = {
    "clutter": dict(num=12, preset="clutter", seed=11, shard_size=5, split="train=0.5,val=0.5"),
    "thesis_kinect": dict(num=12, preset="thesis", seed=12, shard_size=5, noise="kinect", keep_clean_depth=True,
                          split="train=0.5,val=0.5"),
}
#: name -> (generation, EvalConfig keywords)
EVALUATIONS = {
    "degraded_don_poses_noise": ("clutter", dict(split="val", segmenter="degraded", refine="don",
                                                 pose=("mask", "mask_ray", "mesh"), noise="kinect", seed=3)),
    "learned_mesh": ("thesis_kinect", dict(split="val", segmenter="learned", pose=("mesh",), limit=3)),
    "color_augment": ("clutter", dict(split="train", segmenter="color", augment="medium", limit=3)),
    "gt_sweep": ("clutter", dict(split="train", pose=("mask",), offsets=(-0.01, 0.0, 0.02), limit=3)),
    "tracking": ("thesis_kinect", dict(split="val", pose=("mesh",), tracker="particle,gaussian",
                                       track_seconds=(0.3,), motion="moving", limit=1)),
}
def stack() -> dict:
    """The library versions and the GL backend/renderer that decide the bytes (tablesim's own record of them,
    with torch and matplotlib, which decide the learned stage's numbers and the PNG plots)."""
    return versions.stack(extra=("torch", "matplotlib"))


def cpu_signature() -> dict:
    """What of the CPU decides the last bits: the machine, numpy's dispatched SIMD targets that this CPU runs
    (e.g. ``X86_V3`` = AVX2, ``X86_V4`` = AVX-512) and the kernel set OpenBLAS chose (e.g. ``Haswell``)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    return {"machine": platform.machine(), "numpy_simd": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)],
            "blas_core": _openblas_core()}


def _openblas_core() -> str | None:
    """The core type numpy's bundled OpenBLAS runs with (None when it cannot be asked)."""
    for path in glob.glob(os.path.join(os.path.dirname(np.__file__) + ".libs", "*openblas*")):
        lib = ctypes.CDLL(path)
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode()
    return None


def load_records() -> list[dict]:
    """The golden records (one per CPU kind), each ``{"cpu", "stack", "generate", "evaluate"}``."""
    return json.loads(GOLDEN_FILE.read_text())["records"]


def file_digests(root: Path) -> dict[str, str]:
    """relative path -> sha256 of every file under ``root`` (sorted)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def without_timing(obj):
    """A report with its run-dependent entries (timings, seconds) removed, floats kept as they are."""
    if isinstance(obj, dict):
        return {k: without_timing(v) for k, v in obj.items()
                if k not in ("timing", "seconds", "time", "tablesim_version", "stack")}
    if isinstance(obj, list):
        return [without_timing(v) for v in obj]
    return obj


def generate_case(name: str, out: Path) -> Path:
    from tablesim.dataset.generate import GenerateConfig, generate

    root = out / name
    generate(root, GenerateConfig(camera=dict(CAMERA), **GENERATIONS[name]), show_progress=False)
    return root


def evaluate_case(name: str, data: Path, out: Path) -> dict:
    from tablesim.eval.harness import EvalConfig, evaluate

    _, kwargs = EVALUATIONS[name]
    evaluate(EvalConfig(data=str(data), **kwargs), out / f"eval_{name}", show_progress=False)
    report = without_timing(json.loads((out / f"eval_{name}" / "report.json").read_text()))
    report["config"]["data"] = EVALUATIONS[name][0]  # the temporary folder's name is not a result
    return report


def compute(out: Path, evaluations=tuple(EVALUATIONS)) -> dict:
    roots = {name: generate_case(name, out) for name in GENERATIONS}
    result = {"cpu": cpu_signature(), "stack": stack(), "generate": {n: file_digests(r) for n, r in roots.items()},
              "evaluate": {}}
    for name in evaluations:
        result["evaluate"][name] = evaluate_case(name, roots[EVALUATIONS[name][0]], out)
    return result


def differences(want, got, path: str = "") -> list[str]:
    """Human-readable differences between two JSON values (floats equal to 1e-9 relative)."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = [f"{path}/{k}: missing" for k in want if k not in got]
        out += [f"{path}/{k}: unexpected" for k in got if k not in want]
        for k in want:
            if k in got:
                out += differences(want[k], got[k], f"{path}/{k}")
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{path}: {len(want)} items expected, found {len(got)}"]
        return [d for i, (a, b) in enumerate(zip(want, got)) for d in differences(a, b, f"{path}[{i}]")]
    if isinstance(want, float) and isinstance(got, float | int) and not isinstance(got, bool):
        return [] if math.isclose(want, got, rel_tol=1e-9, abs_tol=1e-12) else [f"{path}: {want} expected, {got} found"]
    return [] if want == got else [f"{path}: {want!r} expected, {got!r} found"]


def main(argv: list[str]) -> None:
    if len(argv) != 1 or argv[0] not in ("--write", "--add"):
        sys.exit("usage: python tests/golden.py --write | --add   (records tests/golden/golden.json)")
    sys.path.insert(0, str(Path(__file__).parent))
    with tempfile.TemporaryDirectory() as tmp:
        result = compute(Path(tmp))
    kept = []
    if argv[0] == "--add" and GOLDEN_FILE.exists():
        kept = [r for r in load_records() if r["cpu"] != result["cpu"] and r["stack"] == result["stack"]]
    GOLDEN_FILE.parent.mkdir(exist_ok=True)
    GOLDEN_FILE.write_text(json.dumps({"records": [*kept, result]}, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN_FILE}: {sum(len(v) for v in result['generate'].values())} files, "
          f"{len(result['evaluate'])} evaluations, CPU {result['cpu']}; {len(kept)} other records kept")


if __name__ == "__main__":
    main(sys.argv[1:])
