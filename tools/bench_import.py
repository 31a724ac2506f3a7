"""Example meshes for ``tablesim objects add`` and the import time per mesh (docs/benchmarks.md).

    .venv/bin/python tools/bench_import.py --examples data/objects_example   # write the README's example meshes
    .venv/bin/python tools/bench_import.py --repeat 5                         # time imports, print a markdown table
    .venv/bin/python tools/bench_import.py --collision --seeds 10 --write     # decomposition and settle times

The example meshes are made with trimesh: ``crate_mm.ply`` (a 120 x 80 x 60 mm box in millimetres whose origin is
a corner, 10 cm off its centre), ``open_cup.stl`` (an 80 x 90 mm cup without a lid: not watertight, metres),
``ring.glb`` (a torus, 90 mm across, metres). The timed set adds denser meshes (an icosphere of 20k and 82k faces)
to show how import time grows with the face count. Each import goes into a fresh catalog folder; the time is the
whole ``add_objects`` call (read, scale, centre, stable poses, symmetry detection, write, load-and-check), the
median of ``--repeat`` runs after one untimed warm-up import.

``--collision``: per non-convex example (and a bowl) the CoACD decomposition time (``objects.collision.decompose``
alone, default ``CollisionConfig``) and the whole import with ``--collision decomposed``; then the settle time of
``--seeds`` thesis scenes (3 objects of those classes, ``sample_scene``'s ``settle`` timing) drawn from a catalog
imported with ``hull`` and from one with ``decomposed``, the same seeds, side by side in one run: the ratio is the
cost of the convex parts in physics. ``--write`` puts that section into docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")
from tablesim.objects import add_objects  # noqa: E402
from tablesim.objects.collision import CollisionConfig, decompose  # noqa: E402

from bench_render import machine, publish  # noqa: E402

COLLISION_SECTION = "## Collision by convex decomposition"
COLLISION_NOTES = """Two things make decomposed scenes settle slower: each step collides every part pair in contact
(convex-convex, about 10-15 parts an object here) instead of one hull pair, and objects placed in a pose that is
stable on the hull can rock off it on the parts (a bowl laid on its side sits on the hull's flat facet across its
rim, but on the curved parts of the rim it tips over: speeds of 0.1 m/s about 0.5 s after the drop, seen in seed
2), so they take longer to come to rest. Decomposition runs once, at import. CoACD's own defaults (150 MCTS
iterations, 20 nodes, depth 3, threshold 0.05, 2000 samples) took 12.3 s on this bowl in an earlier, not side by
side run on this machine under heavier load (load average about 12), 22 parts; ours give 15 parts, and the sphere
of tests/test_collision.py rests inside the bowl and the open cup with them (and with the tests' cheaper search)."""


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


def _bowl(folder: Path) -> tuple[Path, str]:
    """A watertight bowl, 140 mm across and 50 mm high with a 6 mm wall (the one tests/test_collision.py uses)."""
    profile = np.array([[0, 0], [0.03, 0], [0.07, 0.05], [0.064, 0.05], [0.026, 0.006], [0, 0.006]])
    path = folder / "bowl.stl"
    trimesh.creation.revolve(profile, sections=48).export(path)
    return path, "m"


def time_collision(meshes: dict[str, tuple[Path, str]], seeds: int) -> str:
    """The benchmark section: decomposition time per mesh, then settle time decomposed vs hull."""
    from tablesim.catalog import load_catalog
    from tablesim.objects.importer import read_mesh
    from tablesim.presets import load_preset
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    config = CollisionConfig()
    rows, catalogs = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("hull", "decomposed"):
            folder = Path(tmp) / mode
            t_import = {}
            for name, (path, units) in meshes.items():
                t0 = time.perf_counter()
                add_objects([path], folder, units=units, collision=CollisionConfig(mode=mode))
                t_import[name] = time.perf_counter() - t0
            catalogs[mode] = (folder, t_import)
        cat = load_catalog(catalogs["decomposed"][0])
        for name, (path, units) in meshes.items():
            mesh = read_mesh(path, units)
            t0 = time.perf_counter()
            decompose(mesh, config, str(path))
            seconds = time.perf_counter() - t0
            rows.append(f"| {name} | {len(mesh.faces)} | {len(cat.get(name).collision_parts)} | {seconds:.2f} | "
                        f"{catalogs['decomposed'][1][name]:.2f} | {catalogs['hull'][1][name]:.2f} |")
        settle, simulated, steps = {}, {}, {}
        for mode, (folder, _) in catalogs.items():
            preset = load_preset("thesis", catalog=str(folder), classes=tuple(meshes), num_objects=3, exact=True,
                                 repeats=True)
            scenes = [sample_scene(preset, sample_rng(seed, 0)) for seed in range(seeds)]
            settle[mode] = [s.timings["settle"] for s in scenes]
            simulated[mode] = float(np.median([s.data.time for s in scenes]))
            steps[mode] = _step_time(scenes[0])
    total = {mode: sum(v) for mode, v in settle.items()}
    return "\n".join([
        COLLISION_SECTION, "",
        f"`python tools/bench_import.py --collision --seeds {seeds} --write` on {machine()} (load average "
        f"{os.getloadavg()[0]:.1f} at the end; the machine is shared). CoACD {_version('coacd')}, default "
        f"`CollisionConfig` (threshold {config.coacd_threshold}, {config.mcts_iterations} MCTS iterations, "
        f"{config.part_vertices} vertices a part).", "",
        "| mesh | faces | parts | decompose (s) | import, decomposed (s) | import, hull (s) |",
        "|---|---:|---:|---:|---:|---:|",
        *rows, "",
        f"Settle time of {seeds} thesis scenes (3 of these objects each, the same seeds; the layouts differ once the "
        "shapes do): hull {:.2f} s, decomposed {:.2f} s in all, ratio decomposed / hull **{:.2f}x** in this run "
        "(per scene, median: {:.3f} s vs {:.3f} s).".format(total["hull"], total["decomposed"],
                                                            total["decomposed"] / total["hull"],
                                                            np.median(settle["hull"]), np.median(settle["decomposed"])),
        f"Simulated time until at rest, median: {simulated['hull']:.2f} s vs {simulated['decomposed']:.2f} s; one "
        f"physics step of the first scene: {steps['hull'] * 1e3:.2f} ms vs {steps['decomposed'] * 1e3:.2f} ms.",
        "", COLLISION_NOTES])


def _step_time(scene, n: int = 200) -> float:
    """Seconds per ``mj_step`` of a copy of the scene's state (objects at rest, their contacts active)."""
    import mujoco

    data = mujoco.MjData(scene.model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = scene.data.qpos, scene.data.qvel, scene.data.ctrl
    t0 = time.perf_counter()
    mujoco.mj_step(scene.model, data, nstep=n)
    return (time.perf_counter() - t0) / n


def _version(dist: str) -> str:
    from importlib.metadata import version

    return version(dist)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", default=None, help="only write the example meshes into this folder")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--collision", action="store_true", help="time decomposition and settling decomposed vs hull")
    parser.add_argument("--seeds", type=int, default=10, help="--collision: scenes settled per collision mode")
    parser.add_argument("--write", action="store_true", help="--collision: put the section into docs/benchmarks.md")
    args = parser.parse_args(argv)
    if args.examples:
        for name, (path, units) in write_examples(Path(args.examples)).items():
            print(f"wrote {path} ({name}, {units})")
        return 0
    if args.collision:
        with tempfile.TemporaryDirectory() as tmp:
            examples = write_examples(Path(tmp))
            meshes = {"open_cup": examples["open_cup"], "ring": examples["ring"], "bowl": _bowl(Path(tmp))}
            return publish(time_collision(meshes, args.seeds), args.write)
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
