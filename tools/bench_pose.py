"""Benchmark pose estimation with ground-truth masks: MeshPose vs a textbook dense CPD (tools/cpd_reference.py).

    .venv/bin/python tools/bench_pose.py --data data/pose_ds --split val --ref-images 4

Both get the same inputs: the ground-truth visible masks of the split's images, back-projected and cleaned by
the same statistical outlier removal. MeshPose runs on every image (all instances of an image in one batched
call); the reference runs on the first ``--ref-images`` images (it takes seconds per object) with the same
initial rotations, on the 1000-point model and up to 500 observed points. Writes "## Pose estimation" into
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

import cpd_reference  # noqa: E402
from tablesim.catalog import load_catalog  # noqa: E402
from tablesim.dataset.reader import DatasetReader  # noqa: E402
from tablesim.eval import metrics  # noqa: E402
from tablesim.perception.pointcloud import downsample_to, mask_points, remove_statistical_outliers  # noqa: E402
from tablesim.perception.pose import MaskPose, MeshPose  # noqa: E402
from tablesim.perception.types import Detection  # noqa: E402

from bench_render import machine, write_section  # noqa: E402

SECTION = "## Pose estimation"


def _adds(cls, T, T_gt):
    return metrics.adds(T[:3, :3], T[:3, 3], T_gt[:3, :3], T_gt[:3, 3], cls.model_points)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/pose_ds")
    ap.add_argument("--split", default="val")
    ap.add_argument("--ref-images", type=int, default=4)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    cat = load_catalog()
    split = DatasetReader(args.data).split(args.split)
    n = len(split) if args.limit is None else min(args.limit, len(split))
    est = MeshPose(catalog=cat)
    est.warmup()
    mask_b = MaskPose(bias="ray_class", catalog=cat)
    err = {"mesh": {}, "mask_ray": {}, "mesh_sub": {}, "ref": {}}
    secs = {"mesh": 0.0, "ref": 0.0, "mesh_sub": 0.0}
    count = {"mesh": 0, "ref": 0}
    for s in range(n):
        smp = split[s]
        gts = [g for g in smp.gts if g.mask_visib.any()]
        dets = [Detection(g.label, g.category_id, 1.0, g.mask_visib) for g in gts]
        t0 = time.perf_counter()
        res = est(dets, smp.depth, smp.camera)
        dt = time.perf_counter() - t0
        secs["mesh"] += dt
        count["mesh"] += len(dets)
        for g, e, m in zip(gts, res, mask_b(dets, smp.depth, smp.camera)):
            cls = cat.get(g.label)
            d = _adds(cls, e.T_cam_obj, g.T_cam_obj) if e.status != "too_few_points" else np.inf
            err["mesh"].setdefault(g.label, []).append(d)
            dm = metrics.adds(g.T_cam_obj[:3, :3], m.T_cam_obj[:3, 3], g.T_cam_obj[:3, :3], g.T_cam_obj[:3, 3],
                              cls.model_points) if m.status == "ok" else np.inf
            err["mask_ray"].setdefault(g.label, []).append(dm)
            if s < args.ref_images:
                err["mesh_sub"].setdefault(g.label, []).append(d)
        if s < args.ref_images:
            secs["mesh_sub"] += dt
            R_cam_world = smp.camera.T_world_cam[:3, :3].T
            for g, det in zip(gts, dets):
                cls = cat.get(g.label)
                pts = mask_points(smp.depth, smp.camera.K, det.mask)
                if len(pts) < est.min_points:
                    err["ref"].setdefault(g.label, []).append(np.inf)
                    continue
                t1 = time.perf_counter()
                pts, _ = remove_statistical_outliers(pts, est.outlier_k, est.outlier_ratio)
                X = downsample_to(pts, 500, cls.diameter)
                Y = cls.model_points[np.linspace(0, len(cls.model_points) - 1, 1000).round().astype(int)]
                T = cpd_reference.register(X, Y, R_cam_world[None] @ est.model(g.label).R_world)
                secs["ref"] += time.perf_counter() - t1
                count["ref"] += 1
                err["ref"].setdefault(g.label, []).append(_adds(cls, T, g.T_cam_obj))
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
    n_sub = sum(len(err["mesh_sub"].get(lb, [])) for lb in names)
    ms_mesh = 1000 * secs["mesh"] / max(1, count["mesh"])
    ms_sub = 1000 * secs["mesh_sub"] / max(1, n_sub)
    ms_ref = 1000 * secs["ref"] / max(1, count["ref"])
    lines = [
        SECTION, "",
        f"Command: `.venv/bin/python tools/bench_pose.py --data {args.data} --split {args.split} "
        f"--ref-images {args.ref_images}` (dataset: `.venv/bin/tablesim generate --out data/pose_ds --num 200 "
        f"--workers 2 --seed 7`, thesis preset, 640x480). Machine: {machine()}; other work shared the 2 cores "
        f"during this run, so times are upper bounds.",
        "",
        f"Ground-truth visible masks, {len(all_mesh)} objects in {n} images. ADD-S AUC (YCB-Video, up to 10 cm) and "
        "% ADD-S < 2 cm per class. `mesh_pose`: `MeshPose()` defaults (numpy float32, stable poses x 6 yaws + 24 "
        "cube rotations, successive-halving CPD, point-to-plane ICP). `mask_pose ray_class`: `MaskPose(bias="
        "'ray_class')`, position-only ADD-S. Reference: textbook dense CPD (tools/cpd_reference.py) from the same "
        f"initial rotations on the first {args.ref_images} images, MeshPose on the same subset beside it.",
        "",
        "| class | mesh_pose AUC | < 2 cm | mask_pose ray_class AUC (t only) | mesh_pose (subset) AUC | reference CPD "
        "(subset) AUC |",
        "|---|---|---|---|---|---|",
    ]
    for lb in names:
        a, b = row("mesh", lb)
        lines.append(f"| {lb} | {a} | {b} | {row('mask_ray', lb)[0]} | {row('mesh_sub', lb)[0]} | "
                     f"{row('ref', lb)[0]} |")
    lines.append(f"| **mean** | **{mean_auc('mesh')}** | **{metrics.fraction_below(all_mesh):.1f}** (all) | "
                 f"{mean_auc('mask_ray')} | {mean_auc('mesh_sub')} | {mean_auc('ref')} |")
    lines += [
        "",
        f"Time per object (wall clock, whole frame batched, incl. back-projection and outlier removal): "
        f"mesh_pose {ms_mesh:.1f} ms over all images ({ms_sub:.1f} ms on the subset); reference CPD "
        f"{ms_ref:.0f} ms, {ms_ref / max(ms_sub, 1e-9):.0f}x slower. Thesis: 1-16 s per scene (probreg CPD).",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        print(f"updated {write_section(text, SECTION)}")


if __name__ == "__main__":
    main()
