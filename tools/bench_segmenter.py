"""Benchmark the learned segmenter's inference per 640x480 frame on CPU (issue 6 target: <= 100 ms).

    .venv/bin/python tools/bench_segmenter.py --frames 20 --write

Frames are rendered from the thesis and clutter presets (seeded); each is segmented by the shipped checkpoint
(or ``--checkpoint``): the network on the resized frame (``predict``), then grouping and upsampling every mask
to full resolution. The bare ``mujoco.Renderer`` rgb pass of the same scenes is timed in the same run, so the
ratio is comparable across machines. The checkpoint's own training record (command, data, epochs, seconds) is
printed beside. Writes "## Learned segmenter" into docs/benchmarks.md with ``--write``.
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)

    import torch

    seg = LearnedSegmenter(args.checkpoint)
    frames, bare = [], []
    with Renderer(640, 480) as r:
        for k in range(args.frames):
            scene = sample_scene(load_preset("thesis" if k % 2 else "clutter"), sample_rng(args.seed, k))
            frames.append(r.render(scene, amodal=False))
            if k < 4:
                bare.append(bare_rgb_ms(scene, 640, 480))
    seg(frames[0].rgb, frames[0].depth)  # warm-up
    total, net = [], []
    for f in frames:
        t0 = time.perf_counter()
        seg.predict(f.rgb, f.depth)
        t1 = time.perf_counter()
        seg(f.rgb, f.depth)
        t2 = time.perf_counter()
        net.append(t1 - t0)
        total.append(t2 - t1)
    ms, net_ms, bare_ms = np.array(total) * 1000, np.array(net) * 1000, float(np.median(bare))
    lines = [SECTION, "",
             f"`python tools/bench_segmenter.py --frames {args.frames}` on {machine()}, torch {torch.__version__} "
             f"({torch.get_num_threads()} threads), network input {seg.config.width}x{seg.config.height}:", "",
             "| per 640x480 frame | median ms | p90 ms | x bare rgb render |", "|---|---:|---:|---:|",
             f"| network (resize + forward) | {np.median(net_ms):.1f} | {np.percentile(net_ms, 90):.1f} | "
             f"{np.median(net_ms) / bare_ms:.2f} |",
             f"| segmenter call (+ grouping, instance classifier, full-resolution masks) | {np.median(ms):.1f} | "
             f"{np.percentile(ms, 90):.1f} | {np.median(ms) / bare_ms:.2f} |", "",
             f"Bare `mujoco.Renderer` rgb pass of the same scenes: {bare_ms:.1f} ms.", ""]
    rec = training_record(seg)
    if rec:
        lines += rec + [""]
    text = "\n".join(lines)
    return publish(text, args.write)


if __name__ == "__main__":
    raise SystemExit(main())
