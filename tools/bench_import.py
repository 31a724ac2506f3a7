"""Example meshes for ``tablesim objects add`` and the import time per mesh (docs/benchmarks.md).

    .venv/bin/python tools/bench_import.py --examples data/objects_example   # write the README's example meshes
    .venv/bin/python tools/bench_import.py --repeat 5                         # time imports, print a markdown table

The example meshes are made with trimesh: ``crate_mm.ply`` (a 120 x 80 x 60 mm box in millimetres whose origin is
a corner, 10 cm off its centre), ``open_cup.stl`` (an 80 x 90 mm cup without a lid: not watertight, metres),
``ring.glb`` (a torus, 90 mm across, metres). The timed set adds denser meshes (an icosphere of 20k and 82k faces)
to show how import time grows with the face count. Each import goes into a fresh catalog folder; the time is the
whole ``add_objects`` call (read, scale, centre, stable poses, symmetry detection, write, load-and-check), the
median of ``--repeat`` runs after one untimed warm-up import.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))
from tablesim.objects import add_objects  # noqa: E402


def write_examples(folder: Path) -> dict[str, tuple[Path, str]]:
    """The example meshes in ``folder``: name -> (path, units)."""
    folder.mkdir(parents=True, exist_ok=True)
    crate = trimesh.creation.box(extents=(120.0, 80.0, 60.0))
    crate.apply_translation([60.0, 40.0, 30.0])  # origin at a corner, as CAD exports often have it
    crate.export(folder / "crate_mm.ply")
    cup = trimesh.creation.cylinder(radius=0.04, height=0.09, sections=48)
    trimesh.Trimesh(cup.vertices, cup.faces[cup.face_normals[:, 2] < 0.5]).export(folder / "open_cup.stl")
    trimesh.creation.torus(major_radius=0.035, minor_radius=0.01, major_sections=48,
                           minor_sections=16).export(folder / "ring.glb")
    return {"crate_mm": (folder / "crate_mm.ply", "mm"), "open_cup": (folder / "open_cup.stl", "m"),
            "ring": (folder / "ring.glb", "m")}


def _dense(folder: Path) -> dict[str, tuple[Path, str]]:
    out = {}
    for subdivisions in (5, 6):
        sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.04)
        path = folder / f"sphere_{len(sphere.faces)}.ply"
        sphere.export(path)
        out[path.stem] = (path, "m")
    return out


def time_imports(meshes: dict[str, tuple[Path, str]], repeat: int) -> list[tuple[str, int, float]]:
    path, units = next(iter(meshes.values()))
    with tempfile.TemporaryDirectory() as tmp:  # warm up: first-use imports and caches are not an import's time
        add_objects([path], Path(tmp) / "catalog", units=units)
    rows = []
    for name, (path, units) in meshes.items():
        faces = len(trimesh.load(path, force="mesh").faces)
        seconds = []
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                add_objects([path], Path(tmp) / "catalog", units=units)
                seconds.append(time.perf_counter() - t0)
        rows.append((name, faces, float(np.median(seconds))))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", default=None, help="only write the example meshes into this folder")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    if args.examples:
        for name, (path, units) in write_examples(Path(args.examples)).items():
            print(f"wrote {path} ({name}, {units})")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        meshes = {**write_examples(Path(tmp)), **_dense(Path(tmp))}
        rows = time_imports(meshes, args.repeat)
    print(f"import time per mesh, median of {args.repeat} ({platform.processor() or platform.machine()}, "
          f"{platform.python_version()})\n")
    print("| mesh | faces | import (s) |\n|---|---:|---:|")
    for name, faces, seconds in rows:
        print(f"| {name} | {faces} | {seconds:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
