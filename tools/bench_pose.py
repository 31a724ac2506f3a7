"""Benchmark pose estimation with ground-truth masks: MeshPose vs a textbook dense CPD (tools/cpd_reference.py).

    .venv/bin/python tools/bench_pose.py --data data/pose_ds --split val --ref-objects 15 --noise heavy

Both get the same inputs: the ground-truth visible masks of the split's images, back-projected and cleaned by the
same statistical outlier removal (``mask_points_without_outliers``). MeshPose runs on every image (all instances of
an image in one batched call), on the clean depth and, with ``--noise``, on the same images with that test-time
depth noise (drawn exactly as ``tablesim evaluate --noise`` draws it, so the numbers match the harness). The
reference runs on ``--ref-objects`` objects spread evenly over the split (it takes about a second per object and
initial rotation), from the single initial rotation MeshPose's winning hypothesis started from (so it is spared the
search over initial rotations, and its time is per one start), on the 1000-point model and up to 500 observed
points; MeshPose's accuracy and time on exactly those objects stand beside it. Writes "## Pose estimation" into
docs/benchmarks.md.

With ``--baseline-src DIR`` (the ``src`` folder of another commit, e.g. ``git archive REV src | tar -x -C DIR``)
the same run also times that commit's ``MeshPose()`` against this one's: ``--rounds`` alternating passes over the
split's clean images, the baseline's in a child process (this script with ``--mesh-only``, that ``src`` first on
the path), CPU time per object, medians; a "before / after" table is added to the section.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

import cpd_reference  # noqa: E402
from tablesim import metrics  # noqa: E402
from tablesim.catalog import load_catalog  # noqa: E402
from tablesim.dataset.reader import DatasetReader  # noqa: E402
from tablesim.perception.pointcloud import downsample_to  # noqa: E402
from tablesim.perception.pose import MaskPose, MeshPose  # noqa: E402
from tablesim.perception.types import Detection  # noqa: E402

from bench_render import machine, write_section  # noqa: E402

SECTION = "## Pose estimation"


def _adds(cls, T, T_gt):
    return metrics.adds(T[:3, :3], T[:3, 3], T_gt[:3, :3], T_gt[:3, 3], cls.model_points)


def mesh_pass(split, n: int, est, cat) -> tuple[float, float]:
    """One pass of ``est`` over the first ``n`` images (ground-truth masks, clean depth): (CPU ms per object,
    mean per-class ADD-S AUC)."""
    cpu, count, err = 0.0, 0, {}
    for s in range(n):
        smp = split[s]
        gts = [g for g in smp.gts if g.mask_visib.any()]
        dets = [Detection(g.label, g.category_id, 1.0, g.mask_visib) for g in gts]
        c0 = time.process_time()
        res = est(dets, smp.depth, smp.camera)
        cpu += time.process_time() - c0
        count += len(dets)
        for g, e in zip(gts, res):
            err.setdefault(g.label, []).append(_adds(cat.get(g.label), e.T_cam_obj, g.T_cam_obj))
    auc = float(np.mean([metrics.adds_auc(np.array(v)) for v in err.values()]))
    return 1000 * cpu / max(1, count), auc


def _baseline_pass(args) -> tuple[float, float]:
    """:func:`mesh_pass` of the ``--baseline-src`` commit's ``MeshPose()``, in a child process."""
    env = {**os.environ, "PYTHONPATH": str(Path(args.baseline_src).resolve()),
           "TABLESIM_ROOT": str(Path(__file__).resolve().parent.parent)}
    cmd = [sys.executable, __file__, "--mesh-only", "--data", args.data, "--split", args.split]
    if args.limit is not None:
        cmd += ["--limit", str(args.limit)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout.split()
    return float(out[-2]), float(out[-1])


def compare_baseline(args, split, n: int, est, cat) -> list[str]:
    """``--rounds`` alternating passes of the baseline's and this ``MeshPose()``: the section's lines."""
    base, new = [], []
    for _ in range(args.rounds):
        base.append(_baseline_pass(args))
        new.append(mesh_pass(split, n, est, cat))
    b, a = (np.median([r[0] for r in x]) for x in (base, new))
    return [
        f"Before / after (`--baseline-src {args.baseline_src}`, another commit's `src` folder, made by `git archive "
        f"REV src | tar -x -C DIR`: its `MeshPose()` in a child process, "
        f"{args.rounds} alternating passes over the {n} images, clean depth, CPU time per object, medians):",
        "",
        "| MeshPose() | CPU ms per object | ADD-S AUC (mean of classes) |",
        "|---|---|---|",
        f"| before (baseline) | {b:.1f} | {base[0][1]:.2f} |",
        f"| after (this commit) | {a:.1f} | {new[0][1]:.2f} |",
        "",
        f"After / before: {b / max(a, 1e-9):.2f}x faster (passes: before {', '.join(f'{r[0]:.1f}' for r in base)}; "
        f"after {', '.join(f'{r[0]:.1f}' for r in new)} ms).",
        "",
    ]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/pose_ds")
    ap.add_argument("--split", default="val")
    ap.add_argument("--ref-objects", type=int, default=15, help="objects the reference CPD runs on")
    ap.add_argument("--noise", default="heavy", help="also run MeshPose under this test-time depth noise "
                    "(none: skip)")
    ap.add_argument("--seed", type=int, default=0, help="the noise seed (tablesim evaluate --seed)")
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--baseline-src", default=None, help="also time this src folder's MeshPose() (before / after)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating passes with --baseline-src")
    ap.add_argument("--mesh-only", action="store_true", help=argparse.SUPPRESS)  # the baseline's child process
    args = ap.parse_args(argv)
    if args.mesh_only:
        cat = load_catalog()
        split = DatasetReader(args.data).split(args.split)
        est = MeshPose(catalog=cat)
        est.warmup()
        print(*mesh_pass(split, len(split) if args.limit is None else min(args.limit, len(split)), est, cat))
        return
    load_start = os.getloadavg()[0]
    from tablesim.eval.harness import EvalConfig, prepare_inputs

    cat = load_catalog()
    split = DatasetReader(args.data).split(args.split)
    n = len(split) if args.limit is None else min(args.limit, len(split))
    noise_cfg = EvalConfig(data=args.data, split=args.split, noise=args.noise, seed=args.seed, check=False)
    est = MeshPose(catalog=cat)
    est.warmup()
    mask_b = MaskPose(bias="ray_class", catalog=cat)
    err = {"mesh": {}, "mask_ray": {}, "noisy": {}}
    secs = {"mesh": 0.0, "noisy": 0.0, "mesh_cpu": 0.0}
    count = 0
    objs = []  # (label, sample index, detection index, MeshPose error, MeshPose ms per object in that frame, R0,
    #            MeshPose CPU ms per object in that frame)
    for s in range(n):
        smp = split[s]
        gts = [g for g in smp.gts if g.mask_visib.any()]
        dets = [Detection(g.label, g.category_id, 1.0, g.mask_visib) for g in gts]
        t0, c0 = time.perf_counter(), time.process_time()
        res = est(dets, smp.depth, smp.camera)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        inits = list(est.last_initial_rotations)
        secs["mesh"] += dt
        secs["mesh_cpu"] += dc
        count += len(dets)
        for k, (g, e, m) in enumerate(zip(gts, res, mask_b(dets, smp.depth, smp.camera))):
            cls = cat.get(g.label)
            d = _adds(cls, e.T_cam_obj, g.T_cam_obj) if e.status != "too_few_points" else np.inf
            err["mesh"].setdefault(g.label, []).append(d)
            dm = metrics.adds(g.T_cam_obj[:3, :3], m.T_cam_obj[:3, 3], g.T_cam_obj[:3, :3], g.T_cam_obj[:3, 3],
                              cls.model_points) if m.status == "ok" else np.inf
            err["mask_ray"].setdefault(g.label, []).append(dm)
            objs.append((g.label, s, k, d, 1000 * dt / len(dets), inits[k], 1000 * dc / len(dets)))
        if args.noise != "none":
            _, depth, gts_n, _ = prepare_inputs(noise_cfg, smp)
            dets_n = [Detection(g.label, g.category_id, 1.0, g.mask_visib) for g in gts_n]
            t0 = time.perf_counter()
            res = est(dets_n, depth, smp.camera)
            secs["noisy"] += time.perf_counter() - t0
            for g, e in zip(gts_n, res):
                d = _adds(cat.get(g.label), e.T_cam_obj, g.T_cam_obj) if e.status != "too_few_points" else np.inf
                err["noisy"].setdefault(g.label, []).append(d)
    # ---- the reference on objects spread evenly over the split, from MeshPose's winning initial rotation
    pick = np.unique(np.linspace(0, len(objs) - 1, min(args.ref_objects, len(objs))).round().astype(int))
    from tablesim.perception.pointcloud import mask_points_without_outliers

    ref = []  # (label, reference error, reference ms, MeshPose error, MeshPose ms, reference / MeshPose CPU ms)
    for j in pick:
        label, s, k, d_mesh, ms_mesh, R0, cpu_mesh = objs[j]
        if R0 is None:
            continue
        smp = split[s]
        g = [g for g in smp.gts if g.mask_visib.any()][k]
        cls = cat.get(label)
        t1, c1 = time.perf_counter(), time.process_time()
        pts = mask_points_without_outliers(smp.depth, smp.camera.K, g.mask_visib, est.outlier_k, est.outlier_ratio)
        X = downsample_to(pts, 500, cls.diameter)
        Y = cls.model_points[np.linspace(0, len(cls.model_points) - 1, 1000).round().astype(int)]
        T = cpd_reference.register(X, Y, R0[None])
        ref.append((label, _adds(cls, T, g.T_cam_obj), 1000 * (time.perf_counter() - t1), d_mesh, ms_mesh,
                    1000 * (time.process_time() - c1), cpu_mesh))
    names = [c for c in cat.names if c in err["mesh"]]

    def row(kind, label):
        e = np.array(err[kind].get(label, []))
        if e.size == 0:
            return "–", "–"
        return f"{metrics.adds_auc(e):.1f}", f"{metrics.fraction_below(e):.1f}"

    def mean_auc(kind):
        v = [metrics.adds_auc(np.array(err[kind][lb])) for lb in names if lb in err[kind]]
        return f"{np.mean(v):.1f}" if v else "–"

    all_mesh = np.concatenate([np.array(err["mesh"][lb]) for lb in names])
    ms_mesh = 1000 * secs["mesh"] / max(1, count)
    ms_noisy = 1000 * secs["noisy"] / max(1, count)
    noisy = args.noise != "none"
    base = f" --baseline-src {args.baseline_src} --rounds {args.rounds}" if args.baseline_src else ""
    cmd = (f"`.venv/bin/python tools/bench_pose.py --data {args.data} --split {args.split} --ref-objects "
           f"{args.ref_objects} --noise {args.noise}{base}`")
    lines = [
        SECTION, "",
        f"Command: {cmd} (dataset: `.venv/bin/tablesim generate --out data/pose_ds --num 200 --workers 2 --seed 7`, "
        f"thesis preset, 640x480). Machine: {machine()}; 1-minute load average {load_start:.2f} at the start, "
        f"{os.getloadavg()[0]:.2f} at the end (the 2 cores are shared with other work, so times are upper bounds).",
        "",
        f"Ground-truth visible masks, {len(all_mesh)} objects in {n} images. ADD-S AUC (YCB-Video, up to 10 cm) and "
        "% ADD-S < 2 cm per class. `mesh_pose`: `MeshPose()` defaults (numpy float32, stable poses x 6 yaws + 24 "
        "cube rotations, successive-halving CPD, point-to-plane ICP; masked depth smoothing when the depth is "
        "noisy). `mask_pose ray_class`: `MaskPose(bias='ray_class')`, position-only ADD-S."
        + (f" `mesh_pose {args.noise}`: the same images with test-time depth noise `{args.noise}` (seed "
           f"{args.seed}, as `tablesim evaluate --noise {args.noise}`)." if noisy else ""),
        "",
        "| class | mesh_pose AUC | < 2 cm | mask_pose ray_class AUC (t only) |"
        + (f" mesh_pose {args.noise} AUC | < 2 cm |" if noisy else ""),
        "|---|---|---|---|" + ("---|---|" if noisy else ""),
    ]
    for lb in names:
        a, b = row("mesh", lb)
        line = f"| {lb} | {a} | {b} | {row('mask_ray', lb)[0]} |"
        if noisy:
            line += " {} | {} |".format(*row("noisy", lb))
        lines.append(line)
    line = (f"| **mean** | **{mean_auc('mesh')}** | **{metrics.fraction_below(all_mesh):.1f}** (all) | "
            f"{mean_auc('mask_ray')} |")
    if noisy:
        all_noisy = np.concatenate([np.array(err["noisy"][lb]) for lb in names if lb in err["noisy"]])
        line += f" **{mean_auc('noisy')}** | {metrics.fraction_below(all_noisy):.1f} (all) |"
    lines.append(line)
    lines += [
        "",
        f"Time per object (wall clock, whole frame batched, incl. back-projection, outlier removal and smoothing): "
        f"mesh_pose {ms_mesh:.1f} ms clean" + (f", {ms_noisy:.1f} ms under `{args.noise}`" if noisy else "")
        + f" (CPU time of the process, less disturbed by other work on the shared cores: "
        f"{1000 * secs['mesh_cpu'] / max(1, count):.1f} ms clean). Thesis: 1-16 s per scene (probreg CPD).",
        "",
    ]
    if ref:
        e_ref = np.array([r[1] for r in ref])
        e_mesh = np.array([r[3] for r in ref])
        t_ref = np.mean([r[2] for r in ref])
        t_mesh = np.mean([r[4] for r in ref])
        c_ref, c_mesh = np.mean([r[5] for r in ref]), np.mean([r[6] for r in ref])
        lines += [
            f"Reference: textbook dense CPD (tools/cpd_reference.py: full P matrix, uniform priors, at most 50 "
            f"iterations) on {len(ref)} objects spread evenly over the split, clean depth, started from the one "
            "initial rotation MeshPose's returned hypothesis started from (MeshPose searches all of its initial "
            "rotations; the reference gets the winning one for free), 1000 model points, up to 500 observed.",
            "",
            "| on these objects | ADD-S AUC | mean ADD-S (mm) | max ADD-S (mm) | ms per object | CPU ms per object |",
            "|---|---|---|---|---|---|",
            f"| mesh_pose (all initial rotations, batched) | {metrics.adds_auc(e_mesh):.1f} | "
            f"{1000 * e_mesh.mean():.2f} | {1000 * e_mesh.max():.1f} | {t_mesh:.1f} | {c_mesh:.1f} |",
            f"| reference CPD (one initial rotation) | {metrics.adds_auc(e_ref):.1f} | {1000 * e_ref.mean():.2f} | "
            f"{1000 * e_ref.max():.1f} | {t_ref:.0f} | {c_ref:.0f} |",
            "",
            f"The reference takes {t_ref / max(t_mesh, 1e-9):.0f}x MeshPose's time per object from a single start "
            f"({c_ref / max(c_mesh, 1e-9):.0f}x in CPU time); "
            f"with MeshPose's whole initial set (up to 50 rotations for a class) it would take that many times "
            f"longer again. Classes: {', '.join(sorted({r[0] for r in ref}))}.",
            "",
        ]
    if args.baseline_src:
        lines += compare_baseline(args, split, n, est, cat)
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        print(f"updated {write_section(text, SECTION)}")


if __name__ == "__main__":
    main()
