"""Dataset generation throughput against the render floor, scaling with workers, and memory over a long run.

    python tools/bench_generate.py [--num 200] [--memory-num 2000] [--preset thesis] [--no-write]

1. floor: ``sample_scene`` + ``Renderer.render`` in this process, nothing written (what bench_render.py
   times per stage), over the same samples (same seed, first ``--floor-num``, default ``--num``);
2. ``generate`` with 1 worker and with 2 workers over ``--num`` samples (files written, annotations merged);
3. resident memory of one in-process worker sampled once a second over ``--memory-num`` samples.
Writes the results with the command and machine to docs/benchmarks.md (section "Dataset generation").
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tablesim.dataset.generate import GenerateConfig, generate  # noqa: E402
from tablesim.presets import load_preset  # noqa: E402
from tablesim.render import Renderer  # noqa: E402
from tablesim.scene import sample_scene  # noqa: E402
from tablesim.seeding import sample_rng  # noqa: E402

from bench_render import command_line, machine, write_section  # noqa: E402

SECTION = "## Dataset generation"
NOTES = """
Notes. The floor and the 1-worker run render in this process, where Mesa's llvmpipe uses its default of one
rasterizer thread per core, so a single worker already keeps part of the second core busy; parallel workers
run with `LP_NUM_THREADS=1` each. That is why 2 workers give about 1.6x, not 2x, on a 2-core machine, and why
2 workers beat the single-process floor. Per sample, the 1-worker run adds PNG encoding of rgb, 16-bit depth
and two masks per object, the record and the merge to the floor. Memory is RSS only; other work sharing the
machine changes the memory run's duration, not its RSS.
"""


def floor_seconds(preset_name: str, num: int, seed: int) -> float:
    """Mean seconds per sample to draw, settle and render (rgb, ids+depth, amodal), writing nothing."""
    preset = load_preset(preset_name)
    intr = preset.intrinsics()
    with Renderer(intr.width, intr.height) as r:
        r.render(sample_scene(preset, sample_rng(seed + 1, 0)))  # warm-up
        t0 = time.perf_counter()
        for i in range(num):
            r.render(sample_scene(preset, sample_rng(seed, i)))
        return (time.perf_counter() - t0) / num


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def timed_generate(cfg: GenerateConfig, workers: int) -> float:
    out = Path(tempfile.mkdtemp(prefix="tablesim-bench-", dir=os.environ.get("TMPDIR")))
    try:
        result = generate(out / "ds", cfg, workers=workers, show_progress=False)
        return result["run"]["seconds"] / cfg.num
    finally:
        shutil.rmtree(out, ignore_errors=True)


def memory_run(cfg: GenerateConfig) -> list[tuple[float, float]]:
    """(seconds, RSS MB) samples of this process while it generates ``cfg`` with one in-process worker."""
    trace, done = [], threading.Event()

    def sample():
        t0 = time.perf_counter()
        while not done.is_set():
            trace.append((time.perf_counter() - t0, rss_mb()))
            done.wait(1.0)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        timed_generate(cfg, workers=1)
    finally:
        done.set()
        thread.join()
    return trace


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="thesis")
    ap.add_argument("--num", type=int, default=200)
    ap.add_argument("--floor-num", type=int, default=None, help="samples for the floor (default: --num)")
    ap.add_argument("--memory-num", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)

    args.floor_num = args.floor_num or args.num
    floor = floor_seconds(args.preset, args.floor_num, args.seed)
    cfg = GenerateConfig(num=args.num, preset=args.preset, seed=args.seed)
    one = timed_generate(cfg, 1)
    two = timed_generate(cfg, 2)
    rows = [
        "| run | s / sample | samples / s | vs floor |",
        "|---|---:|---:|---:|",
        f"| floor: draw + settle + render, nothing written ({args.floor_num} samples) | {floor:.3f} | "
        f"{1 / floor:.2f} | 1.00 |",
        f"| generate, 1 worker ({args.num} samples, all files + merge) | {one:.3f} | {1 / one:.2f} | "
        f"{one / floor:.2f} |",
        f"| generate, 2 workers ({args.num} samples) | {two:.3f} | {1 / two:.2f} | {two / floor:.2f} |",
    ]
    speedup = one / two
    mem_text = ""
    if args.memory_num:
        trace = memory_run(GenerateConfig(num=args.memory_num, preset=args.preset, seed=args.seed + 7))
        n = len(trace)
        pick = [trace[min(n - 1, int(k * (n - 1) / 10))] for k in range(11)]
        after_warmup = [mb for t, mb in trace if t > 0.1 * trace[-1][0]]
        mem_text = (
            f"\nResident memory of one in-process worker over {args.memory_num} samples "
            f"({trace[-1][0]:.0f} s; RSS in MB at each tenth of the run): "
            + ", ".join(f"{mb:.0f}" for _, mb in pick)
            + f". After the first tenth: min {min(after_warmup):.0f} MB, max {max(after_warmup):.0f} MB.\n"
        )
    per_core_50k = 50_000 * two * 2 / 3600
    cmd = command_line(__file__, argv)
    text = (
        f"{SECTION}\n\n`{cmd.strip()}` — preset `{args.preset}`, 640x480, seed {args.seed}, on {machine()}.\n\n"
        + "\n".join(rows)
        + f"\n\n2 workers vs 1: {speedup:.2f}x. A thesis-size run of 50,000 samples takes about "
        f"{per_core_50k:.1f} core-hours here ({50_000 * two / 3600:.1f} h on these 2 cores with 2 workers).\n"
        + mem_text
        + NOTES
    )
    print(text)
    if not args.no_write:
        print(f"updated {write_section(text, SECTION)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
