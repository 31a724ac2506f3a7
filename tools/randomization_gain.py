"""Does training on randomized scenes survive a shifted test set? Train the learned segmenter twice, the same way
on the same number of images (plain ``thesis`` scenes; ``randomized`` scenes), and test both on plain thesis
test scenes and on the ``shifted`` preset (another K, the head turned, warm lamp light, checker textures; no
training preset draws that combination).

    python tools/randomization_gain.py [--train 300] [--test 100] [--epochs 12] [--size 320x240] [--out data/gain]
        [--init assets/models/segmenter.pt --lr 0.001]

With ``--init`` both trainings start from the same checkpoint (the shipped weights, trained on plain thesis and
clutter scenes) and fine-tune on their own images, as the thesis fine-tuned from COCO weights: the plain model then
starts converged, and the budget buys the randomized one its adaptation. That run writes its own section,
"Randomized fine-tuning gain".

Every step is a ``tablesim`` command (printed, and written into the section); a step whose output exists is
skipped, so an interrupted run continues. Writes the section "Randomization gain" of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_render import command_line, machine, publish  # noqa: E402

TABLESIM = str(Path(sys.executable).parent / "tablesim")
#: what each shifted test preset changes (the section says it)
SHIFTS = {"shifted": "another K, the head turned, warm lamp light, checker textures",
          "shifted_far": "every randomized axis beyond both training presets' ranges: the head turned further, the "
                         "camera tilted, rolled and shifted more, another K, dim very warm light, noise textures, "
                         "glossier objects, 2-4 distractors",
          "shifted_sensor": "the `shifted` scenes seen through a real Kinect v1's K (TUM RGB-D Freiburg 1: fx 517.3, "
                            "fy 516.5 px, a 20 % longer focal length than the thesis camera's)"}


#: what each randomized training preset draws (the section says it)
RANDOMIZED = {"randomized": "head pan, camera tilt/roll/shift, 1-4 lights of random colour temperature, procedural "
                            "textures, distractors",
              "randomized_k": "as `randomized`, and a focal length 0.85-1.3x the thesis camera's per image"}


def run(cmd: list[str], done: Path, log: list[str]) -> None:
    log.append(" ".join(shlex.quote(c) for c in ["tablesim", *cmd[1:]]))
    if done.exists():
        print(f"skip (exists): {log[-1]}")
        return
    print(f"run: {log[-1]}", flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    print(f"  {time.perf_counter() - t0:.0f} s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=int, default=300)
    ap.add_argument("--test", type=int, default=100)
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--classifier-epochs", type=int, default=6)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="data/gain")
    ap.add_argument("--shifted", default="shifted", help="the preset of the shifted test set (e.g. shifted_far)")
    ap.add_argument("--randomized", default="randomized",
                    help="the randomized training preset (e.g. randomized_k: also a focal length per image)")
    ap.add_argument("--skip-check", action="store_true", help="evaluate the shifted set without `tablesim check` "
                    "(its depth-coverage test refuses images an arm nearer than the sensor's range mostly covers)")
    ap.add_argument("--init", default=None, metavar="CHECKPOINT", help="fine-tune both from this checkpoint")
    ap.add_argument("--lr", type=float, default=None, help="learning rate of both trainings (train's default)")
    args = ap.parse_args()
    out = Path(args.out)
    w, h = args.size.split("x")
    size = ["--width", w, "--height", h]
    log: list[str] = []
    sets = {"train_thesis": ("thesis", args.train, 201, "train=0.9,val=0.1"),
            f"train_{args.randomized}": (args.randomized, args.train, 201, "train=0.9,val=0.1"),
            "test_thesis": ("thesis", args.test, 202, "test=1"),
            f"test_{args.shifted}": (args.shifted, args.test, 203, "test=1")}
    for name, (preset, num, seed, split) in sets.items():
        run([TABLESIM, "generate", "--out", str(out / name), "--preset", preset, "--num", str(num), "--seed",
             str(seed), "--split", split, "--workers", str(args.workers), "--quiet", *size],
            out / name / "dataset.json", log)
    start = (["--init", args.init] if args.init else []) + (["--lr", str(args.lr)] if args.lr is not None else [])
    trainings = ("thesis", args.randomized)
    for train in trainings:
        ckpt = out / f"seg_{train}.pt"
        # --resume: a run stopped mid-way continues from its last epoch; done once the classifier is written
        run([TABLESIM, "train", "--data", str(out / f"train_{train}"), "--out", str(ckpt), "--epochs",
             str(args.epochs), "--augment", "medium", "--resolution", args.size, "--classifier-epochs",
             str(args.classifier_epochs), "--seed", "0", "--resume", *start],
            ckpt.with_name(ckpt.stem + "_classifier.csv"), log)
    cells = {}
    for train in trainings:
        for test in ("thesis", args.shifted):
            report = out / f"eval_{train}_on_{test}"
            run([TABLESIM, "evaluate", "--data", str(out / f"test_{test}"), "--split", "test", "--segmenter",
                 "learned", "--checkpoint", str(out / f"seg_{train}.pt"), "--pose", "mask", "--quiet", "--out",
                 str(report), *(["--skip-check"] if args.skip_check and test != "thesis" else [])],
                report / "report.json", log)
            seg = json.loads((report / "report.json").read_text())["segmentation"]
            cells[(train, test)] = (seg["detection_rate"], seg["error_rate"], seg["mask_ap"]["mAP"])
    how = (f"fine-tuned twice from `{args.init}`" + (f" (learning rate {args.lr:g})" if args.lr is not None else "")
           + " the same way" if args.init else "trained twice the same way")
    title = "## Randomized fine-tuning gain" if args.init else "## Randomization gain"
    tail = [name for name, default in ((args.randomized, "randomized"), (args.shifted, "shifted")) if name != default]
    lines = [title + "".join(f", {t}" for t in tail), "",
             f"`{command_line(__file__, sys.argv[1:])}`, on {machine()}. The learned segmenter {how} "
             f"({args.epochs} epochs, augment medium, {args.classifier_epochs} classifier epochs, seed 0) on "
             f"{args.train} images of {args.size} (90 % train): plain `thesis` scenes, or `{args.randomized}` ones "
             f"({RANDOMIZED.get(args.randomized, 'scenes/presets/' + args.randomized + '.yaml')}); tested on "
             f"{args.test} new plain thesis scenes and on {args.test} `{args.shifted}` "
             f"scenes ({SHIFTS.get(args.shifted, 'scenes/presets/' + args.shifted + '.yaml')}). Detection and error "
             f"rate in %, mask mAP (COCO, 0..1):", "",
             "| trained on | tested on | detected % | wrong class % | mask mAP |", "|---|---|---:|---:|---:|"]
    for (train, test), (det, err, ap_) in cells.items():
        lines.append(f"| {train} | {test} | {det:.1f} | {err:.1f} | {ap_:.3f} |")
    drop = {t: cells[(t, "thesis")][0] - cells[(t, args.shifted)][0] for t in trainings}
    lines += ["", f"Detection lost on the shifted set against the plain test set: trained on thesis "
              f"{drop['thesis']:+.1f} points, trained on {args.randomized} {drop[args.randomized]:+.1f} points "
              "(the goal: at "
              "most 2 for randomized, and less than plain training loses). Read it with the plain-scene rows: a model "
              "that finds little loses little, so the goal counts only where the randomized model is as good as the "
              "plain one on plain scenes.", "", "Commands:", "", "```bash",
              *log, "```"]
    publish("\n".join(lines) + "\n", write=True)


if __name__ == "__main__":
    main()
