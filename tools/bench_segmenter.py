"""Benchmark the learned segmenter's inference per 640x480 frame on CPU (issue 6 target: <= 100 ms).

    .venv/bin/python tools/bench_segmenter.py --frames 20 --write

Frames are rendered from the thesis and clutter presets (seeded); each is segmented by the shipped checkpoint
(or each ``--checkpoint``, on the same frames): the network passes (timed inside the call), then grouping, the
classifier and every mask at full resolution. The bare ``mujoco.Renderer`` rgb pass of the same scenes is timed
in the same run, so the ratio is comparable across machines. Each checkpoint's own training record (command, data,
epochs, seconds) is printed beside. Writes "## Learned segmenter" into docs/benchmarks.md with ``--write``.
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

from tablesim.perception.learned import LearnedSegmenter  # noqa: E402
from tablesim.presets import load_preset  # noqa: E402
from tablesim.render import Renderer  # noqa: E402
from tablesim.scene import sample_scene  # noqa: E402
from tablesim.seeding import sample_rng  # noqa: E402

from bench_render import machine, publish  # noqa: E402

SECTION = "## Learned segmenter"


def bare_rgb_ms(scene, width: int, height: int, repeats: int = 5) -> float:
    import mujoco

    r = mujoco.Renderer(scene.model, height, width)
    r.update_scene(scene.data, camera="head_camera")
    r.render()
    t0 = time.perf_counter()
    for _ in range(repeats):
        r.update_scene(scene.data, camera="head_camera")
        r.render()
    ms = (time.perf_counter() - t0) / repeats * 1000
    r.close()
    return ms


def training_record(seg: LearnedSegmenter) -> list[str]:
    from tablesim.learn.checkpoint import load_checkpoint

    data = load_checkpoint(seg.path)
    cfg, hist = data.get("train_config") or {}, data.get("history") or []
    if not cfg:
        return []
    if not hist:  # --epochs 0: the network of --init as it was, a new classifier on it
        return [f"Checkpoint `{seg.path.name}`: the network of `{cfg.get('init')}` (no epoch of its own)."
                + classifier_record(data)]
    seconds = sum(float(r.get("seconds", 0)) for r in hist)
    data_dirs = cfg["data"] if isinstance(cfg["data"], list) else [cfg["data"]]
    return [f"Checkpoint `{seg.path.name}`: trained {len(hist)} epochs, augment `{cfg.get('augment')}`, seed "
            f"{cfg.get('seed')}, {cfg.get('width')}x{cfg.get('height')} input, on {', '.join(data_dirs)}; "
            f"{seconds / 60:.1f} min of training epochs; final train loss {hist[-1]['train_loss']:.3f}"
            + (f", val loss {hist[-1]['val_loss']:.3f}" if hist and hist[-1].get("val_loss") not in (None, "")
               else "") + "." + classifier_record(data)]


def classifier_record(data: dict) -> str:
    """The second stage's training (epochs, minutes, final accuracies) and the grouping calibration, if any."""
    out = ""
    hist = data.get("classifier_history") or []
    if hist:
        seconds = sum(float(r.get("seconds", 0)) for r in hist)
        val = f", val accuracy {hist[-1]['val_acc']:.3f}" if "val_acc" in hist[-1] else ""
        net = int(hist[-1].get("network_instances") or 0)
        seen = (f"{hist[-1]['instances'] - net} ground-truth and {net} imperfect network instances" if net
                else f"{hist[-1]['instances']} ground-truth instances")
        out += (f" Instance classifier: {len(hist)} epochs, {seconds / 60:.1f} min, {seen} per epoch, train "
                f"accuracy {hist[-1]['train_acc']:.3f}{val} (val: on ground-truth masks).")
    cal = (data.get("model_config") or {}).get("extra", {}).get("calibration")
    if cal:
        out += (f" Grouping calibrated on {cal['images']} val images: NMS kernel {cal['nms_kernel']}, centre "
                f"threshold {cal['centre_threshold']} (F1 {cal['f1']:.3f}).")
    return out


def timed_calls(seg: LearnedSegmenter, frames) -> tuple[np.ndarray, np.ndarray]:
    """(call ms, network ms) per frame: the whole segmenter call, and the network passes inside it (``image_heads``:
    input preparation + forward; one pass for a plain checkpoint, the coarse and the fine pass for a zoom one)."""
    import tablesim.learn.model as model

    real, spent = model.image_heads, []

    def timed(*a, **k):
        t0 = time.perf_counter()
        out = real(*a, **k)
        spent.append(time.perf_counter() - t0)
        return out

    model.image_heads = timed
    try:
        seg(frames[0].rgb, frames[0].depth)  # warm-up
        total, net = [], []
        for f in frames:
            spent.clear()
            t0 = time.perf_counter()
            seg(f.rgb, f.depth)
            total.append(time.perf_counter() - t0)
            net.append(sum(spent))
    finally:
        model.image_heads = real
    return np.array(total) * 1000, np.array(net) * 1000


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--checkpoint", nargs="+", default=[None],
                    help="one or more checkpoints, timed on the same frames (default: the shipped one)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)

    import torch

    segs = [LearnedSegmenter(c) for c in args.checkpoint]
    frames, bare = [], []
    with Renderer(640, 480) as r:
        for k in range(args.frames):
            scene = sample_scene(load_preset("thesis" if k % 2 else "clutter"), sample_rng(args.seed, k))
            frames.append(r.render(scene, amodal=False))
            if k < 4:
                bare.append(bare_rgb_ms(scene, 640, 480))
    bare_ms = float(np.median(bare))
    ckpts = " ".join(str(c) for c in args.checkpoint if c)
    lines = [SECTION, "",
             f"`python tools/bench_segmenter.py --frames {args.frames}" + (f" --checkpoint {ckpts}" if ckpts else "")
             + f"` on {machine()}, torch {torch.__version__} ({torch.get_num_threads()} threads); frames alternate "
             "clutter and thesis scenes:", "",
             "| checkpoint | network input | per 640x480 frame | median ms | p90 ms | x bare rgb render |",
             "|---|---|---|---:|---:|---:|"]
    for seg in segs:
        ms, net_ms = timed_calls(seg, frames)
        c = seg.config
        reads = (f"{c.coarse_scale:g}x coarse + objects' window at <= {c.fine_scale:g}x (<= {c.fine_pixels} px)"
                 if c.zoom else f"{c.width}x{c.height}")
        for what, t in (("network passes", net_ms), ("segmenter call (all stages, full-resolution masks)", ms)):
            lines.append(f"| `{seg.path.name}` | {reads} | {what} | {np.median(t):.1f} | {np.percentile(t, 90):.1f} "
                         f"| {np.median(t) / bare_ms:.2f} |")
    lines += ["", f"Bare `mujoco.Renderer` rgb pass of the same scenes: {bare_ms:.1f} ms.", ""]
    for seg in segs:
        rec = training_record(seg)
        if rec:
            lines += rec + [""]
    text = "\n".join(lines)
    return publish(text, args.write)


if __name__ == "__main__":
    raise SystemExit(main())
