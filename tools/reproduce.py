"""Every table and figure of the two seeds beside tablesim's own numbers: writes docs/reproduction.md.

    python tools/reproduce.py [--run] [--only KEY[,KEY...]] [--list]

Per seed table or figure (thesis Tables 4.1-4.7 and Fig. 4.4; paper Tables 1 and 2, the timing, Figs. 3, 7 and 8)
this file holds its rows: the published numbers, transcribed from the seed text (``THESIS_TABLES`` and
``PAPER_TABLES``: the lines as the seed prints them, parsed here), the steps that make ours (each a ``tablesim
generate/train/evaluate`` command, or this tool's ``--unlabelled`` step for the paper's DoN-only and Euclidean
rows, with its output under ``data/``) and an extractor that reads our number from the step's output
(``report.json``, ``instances.csv``, a dataset's COCO files). Steps reuse the datasets and checkpoints of
docs/benchmarks.md and tools/lowdata_finetune.py (``data/lowdata/test`` is the benchmarks' 200-image thesis test
set, seed 202). A row whose output does not exist yet shows "not run" and its command; nothing is copied from
elsewhere.

``--run`` runs the missing steps (those of ``--only`` tables, else all) in order, skipping a step whose output
exists (a training run is done when its ``<stem>_classifier.csv`` exists, written after the last epoch), so an
interrupted run continues; ``--list`` prints the steps with their state and estimated time. What each step's
output gave is kept in docs/reproduction_results.json (with the code version, machine and run time, from
``data/repro/provenance``), so the document keeps its cells on a checkout without ``data/``; a cached step is not
run again (``--no-cache`` ignores the file) until its command, a command it needs or the shipped checkpoint
changes. The figures (Fig.
4.4 curves, Fig. 8 per-sample IoU, Figs. 3 and 7 overlays) are PNGs written under docs/ from our outputs.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))  # bench_render (machine), bench_refine (Hungarian matching)
DOC = ROOT / "docs" / "reproduction.md"
#: what each step's output gave (its cells, with the commands, inputs, code version and machine that made them):
#: committed beside the document, so a cell stays ours on a checkout without data/ until its command changes
CACHE = "docs/reproduction_results.json"
PROVENANCE = "data/repro/provenance"  # per step: <name>.json, written by run_step when the command succeeds
THESIS = "thesis (seed 001, Schaefer, *Advanced Object Localization Pipeline for Robot Manipulation*)"
PAPER = "paper (seed 000, Hoang & Tran, Appl. Sci. 2021, 11, 4248)"
NOT_RUN = "not run"
CANNOT = "cannot be repeated here"
CLASSES = ("cube", "sphere", "lego_toy", "teapot", "cup", "jug", "bowl")
#: the paper's four classes and ours that stand for them (our boxes differ in size; colours are random per scene)
PAPER_CLASSES = {"cup": "cup", "blue box": "box", "cylinder": "cylinder", "white box": "box_small"}

# ---------------------------------------------------------------------------------------------------------------
# The published numbers, as the seed text prints them (tab-separated lines, copied verbatim).

THESIS_TABLES = {
    # Table 4.1 (Section 4.2.1): X = used, x = lighter application; "rarely used" begins at "blur"
    "4.1": """flip horizontal\tX\tX
flip vertical\tx\tX
chop & fill\tX\tX
affine trans.\tX\tX
light contrast\tX\t
multiply color\tX\t
blur\tX\tX
sharpen\tX\tX
emboss\tX\tX
edge detection\tx\tX
noise\tx\tX
dropout\tx\tX
invert color\tx\tX
add color\tX\tX
multiply color\t\tX
contrast\t\tX
grayscale\tX\tX
elastic trans.\t\tX
piece affine trans.\t\tX""",
    # Table 4.2 (Section 4.2.1): heads 8 epochs + fine-tuning 8 epochs; AP in % on 200 samples
    "4.2": """training1\tflip only\tflip only\t99.072\t94.975\t88.406
training2\tmed aug\tmed aug\t98.206\t94.953\t87.720
training3\theavy aug\tmed aug\t97.789\t94.589\t93.844
training4\tmed aug\theavy aug\tdiverged\t\t""",
    # Table 4.3 upper (Section 4.3.2): mask t, mesh t R, particle 1s t R, gaussian 1s t R, particle 3s, gaussian 3s
    "4.3 t/R": """cube\t89.1\t90.3\t96.0\t97.4\t97.0\t93.9\t97.0\t97.7\t97.2\t90.7\t96.9
sphere\t76.1\t79.2\t97.0\t97.9\t97.0\t97.5\t97.0\t97.9\t97.0\t98.0\t97.0
lego_toy\t66.7\t80.2\t90.2\t85.0\t92.2\t84.8\t92.3\t84.9\t92.4\t83.0\t92.3
teapot\t77.8\t80.0\t90.7\t91.7\t93.3\t86.5\t92.8\t94.0\t95.2\t91.2\t94.8
cup\t90.9\t90.2\t95.0\t94.0\t95.9\t85.1\t95.6\t94.3\t96.2\t77.1\t95.7
jug\t69.8\t77.3\t90.2\t93.6\t92.4\t74.8\t92.8\t95.1\t95.3\t89.9\t96.2
bowl\t69.3\t70.4\t84.4\t81.0\t87.7\t86.6\t84.9\t81.1\t88.7\t80.8\t85.6
mean\t77.1\t81.1\t91.9\t91.5\t93.7\t87.0\t93.2\t92.1\t94.6\t87.2\t94.1""",
    # Table 4.3 lower: AUC and <2cm for mesh, particle 1s, gaussian 1s, particle 3s, gaussian 3s
    "4.3 AUC": """cube\t93.8\t100.0\t96.8\t100.0\t95.6\t99.7\t97.0\t100.0\t94.3\t98.8
sphere\t88.6\t100.0\t96.1\t100.0\t96.0\t100.0\t96.1\t100.0\t96.1\t100.0
lego_toy\t90.8\t99.3\t93.3\t98.1\t93.4\t96.7\t93.4\t97.3\t92.3\t88.4
teapot\t88.2\t100.0\t93.7\t100.0\t91.3\t94.0\t95.2\t100.0\t93.8\t95.2
cup\t92.9\t100.0\t95.1\t99.0\t92.0\t92.7\t95.3\t98.9\t87.8\t86.4
jug\t84.6\t98.8\t91.8\t99.6\t86.6\t82.7\t95.2\t99.6\t93.3\t94.5
bowl\t80.4\t78.7\t83.6\t80.2\t85.5\t78.1\t82.9\t80.2\t83.9\t75.0
mean\t88.5\t96.7\t92.9\t96.7\t91.5\t92.0\t93.6\t96.6\t91.6\t91.2""",
    # Table 4.4 (Section 4.3.2): offset, mask t, mesh t, R
    "4.4": """-0.01m\t56.2\t\t
-0.005m\t62.1\t\t
0.00m\t66.0\t77.0\t91.9
0.015m\t\t79.4\t91.9
0.02m\t77.1\t81.1\t91.9
0.03m\t77.6\t80.8\t91.9""",
    # Table 4.5 (Section 4.3.2): mesh AUC and <2cm for 40 ep, 80 ep, 40 ep (ld), 20 ep (ld), 40 ep (noise)
    "4.5": """cube\t93.8\t100.0\t93.8\t100.0\t93.5\t100.0\t93.6\t100.0\t93.7\t100.0
sphere\t88.6\t100.0\t88.9\t100.0\t89.1\t100.0\t89.3\t100.0\t88.3\t100.0
lego_toy\t90.8\t99.3\t90.6\t98.7\t90.6\t98.9\t90.7\t98.8\t90.6\t98.8
teapot\t88.2\t100.0\t88.0\t99.9\t87.9\t99.8\t87.9\t100.0\t88.1\t100.0
cup\t92.9\t100.0\t92.9\t100.0\t92.9\t100.0\t92.9\t100.0\t92.9\t100.0
jug\t84.6\t98.8\t84.5\t98.3\t84.4\t98.7\t84.7\t98.7\t84.2\t96.9
bowl\t80.4\t78.7\t80.3\t77.9\t80.6\t78.8\t80.8\t78.9\t80.3\t78.4
mean\t88.5\t96.7\t88.4\t96.4\t88.5\t96.6\t88.6\t96.6\t88.3\t96.3""",
    # Table 4.5's captions: Mask R-CNN detection / error rate per network, left to right
    "4.5 rates": """detection rate: 92.73% ; error rate:0.16%
detection rate: 94.33% ; error rate:0.13%
detection rate: 95.16% ; error rate:0.68%
detection rate: 95.14% ; error rate:0.74%
detection rate: 94.00% ; error rate:0.70%""",
    # Table 4.6 (Section 4.3.3): occurrences per class, val and train
    "4.6": """cube\t4\t46
sphere\t7\t54
lego_toy\t7\t56
teapot\t5\t54
cup\t8\t51
jug\t6\t51
bowl\t7\t55""",
    # Table 4.7 (Section 4.5): PoseCNN AUC <2cm, DenseFusion AUC <2cm, own class, mesh AUC <2cm, particle 3s
    "4.7": """potted meat can\t92.7\t93.6\t91.3\t93.1\tcube\t93.8\t100.0\t97.0\t100.0
pitcher base\t97.8\t100.0\t97.1\t100.0\tjug\t84.6\t98.8\t95.2\t99.6
bowl\t81.0\t54.9\t88.2\t98.8\tbowl\t80.4\t78.7\t82.9\t80.2
mug\t95.0\t99.8\t97.1\t100.0\tcup\t92.9\t100.0\t95.3\t98.9
wood block\t87.6\t80.2\t89.7\t94.6\tcube\t93.8\t100.0\t97.0\t100.0
MEAN\t93.0\t93.2\t93.1\t96.8\t\t\t\t\t""",
}

PAPER_TABLES = {
    # Table 1 (Section 4.2): IoU per class: cup, blue box, cylinder, white box
    "T1": """Mask RCNN (Resnet 101)\t0.835\t0.772\t0.825\t0.812
Mask RCNN (Resnet 50)\t0.821\t0.768\t0.826\t0.792
DoN\t0.264\t0.209\t0.314\t0.195
Euclidean Cluster Extraction\t0.310\t0.287\t0.257\t0.358
Ours (Resnet 101)\t0.872\t0.837\t0.865\t0.881
Ours (Resnet 50)\t0.870\t0.834\t0.859\t0.879""",
    # Table 2 (Section 4.2): mAP, then per class cup, blue box, cylinder, white box
    "T2": """Mask RCNN (Resnet 101)\t0.39\t0.399\t0.336\t0.465\t0.365
Mask RCNN (Resnet 50)\t0.38\t0.387\t0.345\t0.448\t0.365
Ours (Resnet 101)\t0.46\t0.446\t0.429\t0.524\t0.437
Ours (Resnet 50)\t0.46\t0.456\t0.421\t0.534\t0.447""",
}

#: numbers the seeds give in their text, not in a table: (what, value, where)
SEED_TEXT = {
    "fig4.4": {"mask_pose": ("76.69", "Fig. 4.4 caption"), "mesh_pose": ("88.49", "Fig. 4.4 caption"),
               "particle@3s": ("93.60", "Fig. 4.4 caption")},
    "noise heavy": ("87.2 / 95.1", "Section 4.4: 60 mm noise, mean AUC / <2cm"),
    "timing": {"segment": ("about 1 s (GTX 1650)", "Section 5"), "refine": ("about 2 s", "Section 5"),
               "total": ("about 3 s", "Section 5")},
    # Section 4.2, on Fig. 8: how often Mask R-CNN's IoU exceeds 0.9 over the 50 overlapping-object experiments
    "fig8 > 0.9": {"cup": 4, "cylinder": 4, "white box": 2, "blue box": 0},
}


def parse(text: str) -> list[list[str]]:
    """The rows of a transcribed table: cells of each tab-separated line (empty cells kept as "")."""
    return [line.split("\t") for line in text.strip("\n").split("\n")]


def numbers(text: str) -> dict[str, list[float | None]]:
    """``{row label: [value or None per column]}`` of a transcribed table of numbers (first cell: the label)."""
    out = {}
    for cells in parse(text):
        out[cells[0]] = [float(c) if _is_number(c) else None for c in cells[1:]]
    return out


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def seed_rates() -> list[tuple[str, str]]:
    """Table 4.5's (detection rate, error rate) per network, as printed."""
    out = []
    for line in THESIS_TABLES["4.5 rates"].splitlines():
        det, err = line.split(";")
        out.append((det.split(":")[1].strip().rstrip("%"), err.split(":")[1].strip().rstrip("%")))
    return out


# ---------------------------------------------------------------------------------------------------------------
# Steps: the commands that make our numbers.


@dataclass(frozen=True)
class Step:
    """One command: ``argv`` (starting with ``tablesim`` or ``python``), the folder or file it writes (``out``),
    the path whose existence marks it done (``done``), and a rough guess of its run time on the benchmarks'
    2-core CPU (``minutes``: the full trainings from the README's times, the rest as measured on an AMD EPYC
    2-core machine on 2026-12-16)."""

    argv: tuple[str, ...]
    out: str
    done: str
    minutes: float

    @property
    def command(self) -> str:
        return " ".join(shlex.quote(a) for a in self.argv)


def generate(out: str, preset: str, num: int, seed: int, split: str, *extra: str, minutes: float) -> Step:
    return Step(("tablesim", "generate", "--out", out, "--preset", preset, "--num", str(num), "--seed", str(seed),
                 "--split", split, *extra, "--workers", "2", "--quiet"), out, f"{out}/dataset.json", minutes)


def train(out: str, data: tuple[str, ...], *extra: str, minutes: float) -> Step:
    stem = out.rsplit(".", 1)[0]
    return Step(("tablesim", "train", "--data", *data, "--out", out, *extra), out, f"{stem}_classifier.csv", minutes)


def evaluate(out: str, data: str, *flags: str, minutes: float) -> Step:
    return Step(("tablesim", "evaluate", "--data", data, "--split", "test", *flags, "--quiet", "--out", out), out,
                f"{out}/report.json", minutes)


THESIS_TEST = "data/lowdata/test"  # = docs/benchmarks.md's seg_test_thesis (200 thesis scenes, seed 202)
LOWDATA_TRAIN = "data/lowdata/train"  # tools/lowdata_finetune.py's 107 images (91 train, 16 val), seed 103
GRASP4_TEST = "data/repro/test_grasp4"
SHIPPED = "assets/models/segmenter.pt"
SEG_DATA = ("data/segA", "data/segB")  # the shipped model's training sets (README, "Training the learned segmenter")
LEARNED = ("--segmenter", "learned")

STEPS: dict[str, Step] = {
    # datasets
    "thesis_test": generate(THESIS_TEST, "thesis", 200, 202, "test=1", minutes=1),
    "lowdata_train": generate(LOWDATA_TRAIN, "thesis", 107, 103, "train=0.85,val=0.15", minutes=0.5),
    "segA": generate("data/segA", "clutter", 1400, 101, "train=0.9,val=0.1", minutes=8),
    "segB": generate("data/segB", "thesis", 700, 102, "train=0.9,val=0.1", "--noise", "kinect", minutes=3),
    "grasp4_test": generate(GRASP4_TEST, "grasp4", 50, 204, "test=1", "--noise", "kinect", minutes=0.5),
    # checkpoints (the shipped one is in git: its recipe is the README's, 15 epochs augment medium, ~70 min)
    "seg_flip": train("data/repro/seg_flip.pt", SEG_DATA, "--epochs", "15", "--augment", "flip", "--seed", "0",
                      "--classifier-epochs", "24", minutes=70),
    "seg_heavy": train("data/repro/seg_heavy.pt", SEG_DATA, "--epochs", "15", "--augment", "heavy", "--seed", "0",
                       "--classifier-epochs", "24", minutes=70),
    "seg_30ep": train("data/repro/seg_30ep.pt", SEG_DATA, "--epochs", "30", "--augment", "medium", "--seed", "0",
                      "--classifier-epochs", "24", minutes=125),
    "seg_ld20": train("data/lowdata/seg_finetune.pt", (LOWDATA_TRAIN,), "--epochs", "8", "--augment", "medium",
                      "--classifier-epochs", "12", "--seed", "0", "--init", SHIPPED, "--lr", "0.001", minutes=3),
    "seg_ld40": train("data/repro/seg_ld40.pt", (LOWDATA_TRAIN,), "--epochs", "40", "--augment", "medium",
                      "--classifier-epochs", "12", "--seed", "0", "--init", SHIPPED, "--lr", "0.001", minutes=12),
    # thesis evaluations on the 200 thesis test scenes
    "t43": evaluate("data/repro/t43", THESIS_TEST, *LEARNED, "--pose", "mask,mesh", "--tracker", "particle,gaussian",
                    "--limit", "100", minutes=10),
    "t44": evaluate("data/repro/t44", THESIS_TEST, *LEARNED, "--pose", "mask,mesh",
                    "--offset=-0.01,-0.005,0,0.015,0.02,0.03", minutes=18),  # "=": the value starts with "-"
    "shipped": evaluate("data/lowdata/eval_init", THESIS_TEST, *LEARNED, "--checkpoint", SHIPPED, "--pose",
                        "mask,mesh", minutes=4),
    "e30ep": evaluate("data/repro/t45_30ep", THESIS_TEST, *LEARNED, "--checkpoint", "data/repro/seg_30ep.pt",
                      "--pose", "mask,mesh", minutes=4),
    "ld20": evaluate("data/lowdata/eval_finetune", THESIS_TEST, *LEARNED, "--checkpoint",
                     "data/lowdata/seg_finetune.pt", "--pose", "mask,mesh", minutes=4),
    "ld40": evaluate("data/repro/t45_ld40", THESIS_TEST, *LEARNED, "--checkpoint", "data/repro/seg_ld40.pt",
                     "--pose", "mask,mesh", minutes=4),
    "noise": evaluate("data/repro/t45_noise", THESIS_TEST, *LEARNED, "--pose", "mask,mesh", "--noise", "thesis",
                      minutes=5),
    "noise_heavy": evaluate("data/repro/t45_noise_heavy", THESIS_TEST, *LEARNED, "--pose", "mask,mesh", "--noise",
                            "heavy", minutes=5),
    **{f"t42_{tr}_{te}": evaluate(f"data/repro/t42_{tr}_{te}", THESIS_TEST, *LEARNED, "--checkpoint", ckpt,
                                  "--augment", te, minutes=1)
       for tr, ckpt in (("flip", "data/repro/seg_flip.pt"), ("medium", SHIPPED), ("heavy", "data/repro/seg_heavy.pt"))
       for te in ("none", "medium", "heavy") if (tr, te) != ("medium", "none")},  # that one is "shipped"
    # paper evaluations on 50 scenes of its four classes, close together (Kinect-like depth noise)
    **{f"p_{seg}_{ref}": evaluate(f"data/repro/p_{seg}_{ref}", GRASP4_TEST, "--segmenter", seg, "--refine", ref,
                                  "--pose", "mask", "--overlays", "4", minutes=0.5)
       for seg in ("learned", "degraded") for ref in ("none", "don", "grabcut")},
    "p_unlabelled": Step(("python", "tools/reproduce.py", "--unlabelled", GRASP4_TEST, "--out",
                          "data/repro/p_unlabelled"), "data/repro/p_unlabelled", "data/repro/p_unlabelled/report.json",
                         0.5),
}

#: the steps each step needs first (datasets, checkpoints)
NEEDS: dict[str, tuple[str, ...]] = {
    "seg_flip": ("segA", "segB"), "seg_heavy": ("segA", "segB"), "seg_30ep": ("segA", "segB"),
    "seg_ld20": ("lowdata_train",), "seg_ld40": ("lowdata_train",),
    "t43": ("thesis_test",), "t44": ("thesis_test",), "shipped": ("thesis_test",), "e30ep": ("thesis_test", "seg_30ep"),
    "ld20": ("thesis_test", "seg_ld20"), "ld40": ("thesis_test", "seg_ld40"), "noise": ("thesis_test",),
    "noise_heavy": ("thesis_test",), "p_unlabelled": ("grasp4_test",),
    **{f"t42_{tr}_{te}": ("thesis_test", *(() if tr == "medium" else (f"seg_{tr}",)))
       for tr in ("flip", "medium", "heavy") for te in ("none", "medium", "heavy") if (tr, te) != ("medium", "none")},
    **{f"p_{s}_{r}": ("grasp4_test",) for s in ("learned", "degraded") for r in ("none", "don", "grabcut")},
}


def chain(name: str) -> list[str]:
    """``name`` and every step it needs, in the order they run (needs first, each once)."""
    out: list[str] = []
    for need in NEEDS.get(name, ()):
        out += [n for n in chain(need) if n not in out]
    return [*out, name]


def is_done(step: Step, root: Path = ROOT) -> bool:
    return (root / step.done).exists()


# ---------------------------------------------------------------------------------------------------------------
# Extractors: our number from a step's output folder.


def load(folder: Path) -> dict:
    return json.loads((folder / "report.json").read_text())


def fmt(x, digits: int = 1) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def pose_scores(stage: str, cls: str, keys: tuple[str, ...], digits: int = 1) -> Callable[[Path], str]:
    """``"a / b"`` of ``keys`` (``adds_auc``, ``lt_2cm``, ``t_auc``, ``r_auc``) of pose stage ``stage`` for class
    ``cls`` (``mean``: the mean of the classes, the thesis' mean row; ``all``: every object pooled)."""

    def get(folder: Path) -> str:
        pose = load(folder)["pose"].get(stage)
        if pose is None:
            return "–"
        sc = pose[cls] if cls in ("mean", "all") else pose["per_class"].get(cls)
        return " / ".join(fmt(None if sc is None else sc.get(k), digits) for k in keys)

    return get


def joined(*parts: tuple[str, Callable[[Path], str]]) -> Callable[[Path], str]:
    """An extractor giving ``prefix + value`` of each ``(prefix, extractor)``, joined by " · "."""
    return lambda folder: " · ".join(prefix + get(folder) for prefix, get in parts)


def seg_rates(folder: Path) -> str:
    s = load(folder)["segmentation"]
    return f"{fmt(s['detection_rate'], 2)} / {fmt(s['error_rate'], 2)}"


def seg_ap50(folder: Path) -> str:
    return fmt(100 * load(folder)["segmentation"]["mask_ap"]["AP50"], 3)


def paper_iou(folder: Path) -> str:
    per = load(folder)["segmentation"]["iou"]["per_class"]
    return " / ".join(fmt(per.get(ours), 3) for ours in PAPER_CLASSES.values())


def paper_map(folder: Path) -> str:
    ap = load(folder)["segmentation"]["mask_ap"]
    per = [ap["per_class"].get(ours) for ours in PAPER_CLASSES.values()]
    return f"{fmt(_mean(per), 3)} · " + " / ".join(fmt(v, 3) for v in per)


def unlabelled_iou(row: str) -> Callable[[Path], str]:
    def get(folder: Path) -> str:
        per = load(folder)[row]["iou"]["per_class"]
        return " / ".join(fmt(per.get(ours), 3) for ours in PAPER_CLASSES.values())

    return get


def timing(stage: str) -> Callable[[Path], str]:
    def get(folder: Path) -> str:
        t = load(folder)["timing"].get(stage)
        return "–" if t is None else f"{1000 * t['mean_s']:.0f} ms"

    return get


def total_time(folder: Path) -> str:
    t = load(folder)["timing"]
    return f"{1000 * sum(v['mean_s'] for v in t.values()):.0f} ms"


def mean_iou(folder: Path) -> str:
    return fmt(load(folder)["segmentation"]["iou"]["mean"], 3)


def class_counts(split: str, cls: str) -> Callable[[Path], str]:
    """Annotations of class ``cls`` in a dataset's COCO file of ``split`` (visible instances)."""

    def get(folder: Path) -> str:
        coco = json.loads((folder / "coco" / f"{split}.json").read_text())
        ids = {c["id"] for c in coco["categories"] if c["name"] == cls}
        return str(sum(a["category_id"] in ids for a in coco["annotations"]))

    return get


def lowdata_counts(cls: str) -> Callable[[Path], str]:
    val, tr = class_counts("val", cls), class_counts("train", cls)
    return lambda folder: f"{val(folder)} / {tr(folder)}"


def instance_ious(folder: Path, cls: str, n: int = 50) -> list[float]:
    """The segmentation IoU of the first ``n`` visible objects of class ``cls`` (0 where missed), image order."""
    from report_segmenter import segmentation_rows

    return [float(r["iou"] or 0.0) for r in segmentation_rows(str(folder)) if r["label"] == cls][:n]


def above(cls: str, threshold: float = 0.9) -> Callable[[Path], str]:
    def get(folder: Path) -> str:
        ious = instance_ious(folder, cls)
        return f"{sum(v > threshold for v in ious)} of {len(ious)}"

    return get


def median_iou(cls: str) -> Callable[[Path], str]:
    def get(folder: Path) -> str:
        ious = sorted(instance_ious(folder, cls))
        return fmt(ious[len(ious) // 2], 3) if ious else "–"

    return get


def augment_presence(label: str, occurrence: int) -> Callable[[Path], str]:
    """Whether our medium / heavy presets hold the transform Table 4.1 names ``label`` (``occurrence``: the
    second "multiply color" row is the rarely used one). Reads the presets' albumentations pipelines."""

    def get(_folder: Path) -> str:
        return " / ".join(_transform_in(preset, label, occurrence) for preset in ("medium", "heavy"))

    return get


#: Table 4.1 row -> test on a transform (name, its init args) and whether it is a "rarely used" one (in SomeOf)
AUGMENTERS: dict[tuple[str, int], Callable[[str, dict, bool], bool]] = {
    ("flip horizontal", 0): lambda n, a, rare: n == "HorizontalFlip",
    ("flip vertical", 0): lambda n, a, rare: n == "VerticalFlip",
    ("chop & fill", 0): lambda n, a, rare: n == "CropAndPad",
    ("affine trans.", 0): lambda n, a, rare: n == "Affine",
    ("light contrast", 0): lambda n, a, rare: n == "ColorJitter" and tuple(a["contrast"]) == (0.75, 1.5),
    ("multiply color", 0): lambda n, a, rare: n == "MultiplicativeNoise" and not rare,
    ("blur", 0): lambda n, a, rare: n in ("GaussianBlur", "Blur", "MedianBlur"),
    ("sharpen", 0): lambda n, a, rare: n == "Sharpen",
    ("emboss", 0): lambda n, a, rare: n == "Emboss",
    ("edge detection", 0): lambda n, a, rare: n == "EdgeDetect",
    ("noise", 0): lambda n, a, rare: n == "GaussNoise",
    ("dropout", 0): lambda n, a, rare: n in ("PixelDropout", "CoarseDropout"),
    ("invert color", 0): lambda n, a, rare: n == "InvertImg",
    ("add color", 0): lambda n, a, rare: n in ("RGBShift", "HueSaturationValue"),
    ("multiply color", 1): lambda n, a, rare: n == "MultiplicativeNoise" and rare,
    ("contrast", 0): lambda n, a, rare: n == "ColorJitter" and tuple(a["contrast"]) not in ((1, 1), (0.75, 1.5)),
    ("grayscale", 0): lambda n, a, rare: n == "ColorJitter" and tuple(a["saturation"]) == (0.0, 1.0),
    ("elastic trans.", 0): lambda n, a, rare: n == "ElasticTransform",
    ("piece affine trans.", 0): lambda n, a, rare: n == "GridWarp",
}


#: albumentations containers (their ``transforms`` are members; ColorJitter's are functions)
COMPOSITIONS = ("Compose", "Sequential", "OneOf", "SomeOf")


def _transform_in(preset: str, label: str, occurrence: int) -> str:
    """The transforms of ``preset`` that Table 4.1's row stands for, and the probability that the row applies to
    an image once reached (a OneOf applies one member, picked by the members' p, with the OneOf's own p);
    "(rare)": a member of the SomeOf, applied only when SomeOf picks it."""
    from tablesim.augment import augmentation

    test = AUGMENTERS[(label, occurrence)]
    names: list[str] = []
    found = {"p": 0.0, "rare": False}

    def walk(t, reached: float, forced: bool, rare: bool) -> None:
        name = type(t).__name__
        if name in COMPOSITIONS:
            members = list(t.transforms)
            total = sum(m.p for m in members)
            for m in members:
                if name == "OneOf":
                    walk(m, reached * t.p * m.p / total, True, rare)
                else:
                    walk(m, reached * t.p, False, rare or name == "SomeOf")
            return
        if test(name, t.get_transform_init_args(), rare):
            names.append(name)
            found["p"] += reached if forced else reached * t.p
            found["rare"] = found["rare"] or rare

    walk(augmentation(preset, seed=0).compose, 1.0, False, False)
    if not names:
        return "–"
    return f"{', '.join(dict.fromkeys(names))} p {found['p']:.2g}{' (rare)' if found['rare'] else ''}"


def _mean(values) -> float | None:
    v = [x for x in values if x is not None and not math.isnan(x)]
    return sum(v) / len(v) if v else None


# ---------------------------------------------------------------------------------------------------------------
# Tables.


@dataclass(frozen=True)
class Row:
    """One row: its label, the seed's value as printed ("" where the seed has none), the step whose output gives
    ours (None: nothing here can repeat it) and the extractor reading it (None with ``step`` None)."""

    label: str
    seed: str
    step: str | None
    value: Callable[[Path], str] | None = None
    why_not: str = ""  # with step None: why it cannot be repeated here


@dataclass(frozen=True)
class Table:
    key: str
    title: str
    source: str
    cells: str  # what a cell holds
    rows: list[Row]
    notes: tuple[str, ...] = ()
    figure: Callable[[Path], Path | None] | None = None  # writes a PNG from our outputs (repository root given)
    figure_png: str = ""  # the PNG under docs/ that ``figure`` writes
    extra_steps: tuple[str, ...] = ()  # steps a figure reads besides the rows'
    misses: tuple[str, ...] = ()  # evaluate steps whose misses and wrong classes are summed up under the table


def _cells(values: list[float | None], digits: int = 1) -> str:
    return " / ".join("–" if v is None else f"{v:.{digits}f}" for v in values)


def table_41() -> Table:
    rows, seen = [], {}
    for cells in parse(THESIS_TABLES["4.1"]):
        label = cells[0]
        k = seen[label] = seen.get(label, -1) + 1
        mark = [c or "–" for c in cells[1:]]
        rows.append(Row(f"{label}{' (rarely used)' if k else ''}", f"{mark[0]} / {mark[1]}", "augment",
                        augment_presence(label, k)))
    return Table("4.1", "Medium and heavy augmentations", "thesis Table 4.1 (Section 4.2.1)",
                 "medium / heavy: X used, x lighter (seed); our presets' albumentations transform and probability",
                 rows, notes=(
                     "Ours follows the imgaug README pipeline the thesis' list mirrors (`tablesim.augment`); the "
                     "geometric and colour warps change the pixel-size/depth relation our instance classifier uses, "
                     "which Table 4.2's test-time rows show as wrong classes.",))


def table_42() -> Table:
    ours = {"training1": "flip", "training2": "medium", "training3": "heavy", "training4": None}
    rows = []
    for cells in parse(THESIS_TABLES["4.2"]):
        name, heads, fine, *ap = cells
        for te, seed in zip(("none", "medium", "heavy"), ap):
            tr = ours[name]
            label = f"{name} ({heads} / {fine}), test {te}"
            if tr is None:
                rows.append(Row(label, seed or "–", None, why_not="tablesim trains in one phase; heavy throughout "
                                "is the training3 row"))
            else:
                step = "shipped" if (tr, te) == ("medium", "none") else f"t42_{tr}_{te}"
                rows.append(Row(label + f" ↔ ours `--augment {tr}`", seed or "–", step, seg_ap50))
    return Table("4.2", "Augmentation in training × augmentation at test", "thesis Table 4.2 (Section 4.2.1)",
                 "mask AP at IoU 0.5, % (seed: Mask R-CNN, 200 samples; ours: COCO AP50 × 100, 200 thesis test "
                 "scenes)", rows, notes=(
                     "The thesis trained heads 8 epochs then all layers 8 epochs from COCO weights; tablesim trains "
                     "its network from scratch in one phase (15 epochs, the shipped recipe) on 1890 images "
                     "(data/segA + data/segB), so training3 (heavy heads, medium fine-tuning) maps to `--augment "
                     "heavy` and training4 has no counterpart.",
                     "The thesis does not say which AP it reports; matterport Mask R-CNN's `compute_ap` is AP at IoU "
                     "0.5, so ours is COCO AP50.",
                     "The medium row is the shipped checkpoint; the flip and heavy rows are trainings of their own "
                     "(the same data, seed and epochs, about 70 minutes each here).",
                     "Test-time augmentation also reaches our second stage, the instance classifier, which reads an "
                     "object's pixel size against its depth: the geometric warps of medium and heavy break that "
                     "relation (Table 4.1's note), so ours loses more to medium test images than the thesis' "
                     "Mask R-CNN, which reads the RGB image alone (Section 3.3).",
                     "Training on heavy augmentation buys the thesis' network 6 points on heavy test images (93.8 "
                     "against 87.7); ours gains on medium test images but not on heavy ones (compare the heavy and "
                     "medium rows' last cells): its second stage, the instance classifier, is trained on flip-only "
                     "images whatever the network's `--augment` (`tablesim.learn.classify.AUGMENT`), so heavy "
                     "training leaves it as unused to warped images as the medium one."))


T43_STAGES = {"mask_pose": ("mask", 0), "mesh_pose": ("mesh", 1), "particle@1s": ("particle 1s", 3),
              "gaussian@1s": ("gaussian 1s", 5), "particle@3s": ("particle 3s", 7), "gaussian@3s": ("gaussian 3s", 9)}


def table_43() -> Table:
    tr, auc = numbers(THESIS_TABLES["4.3 t/R"]), numbers(THESIS_TABLES["4.3 AUC"])
    rows = []
    for stage, (name, col) in T43_STAGES.items():
        for cls in (*CLASSES, "mean"):
            if stage == "mask_pose":
                rows.append(Row(f"{name} · {cls}", f"t {_cells(tr[cls][:1])}", "t43",
                                pose_scores(stage, cls, ("t_auc",))))
                continue
            k = (col - 1) // 2  # index of the stage in the lower table (mesh 0, particle 1s 1, ...)
            a = auc[cls][2 * k: 2 * k + 2]
            rows.append(Row(f"{name} · {cls}", f"t / R {_cells(tr[cls][col:col + 2])} · AUC / <2cm {_cells(a)}",
                            "t43", joined(("t / R ", pose_scores(stage, cls, ("t_auc", "r_auc"))),
                                          ("AUC / <2cm ", pose_scores(stage, cls, ("adds_auc", "lt_2cm"))))))
    rows.append(Row("Mask R-CNN / our segmenter: detection / error rate %", "92.726 / 0.16", "t43", seg_rates))
    return Table("4.3", "The standard pipeline: segmentation → mask / mesh pose → DBOT trackers after 1 s and 3 s",
                 "thesis Table 4.3 and its caption (Section 4.3.2)",
                 "ADD-S AUC (10 cm) and share < 2 cm, %; t / R = position-only / rotation-only AUC; mean = mean of "
                 "the classes", rows, notes=(
                     "Seed: 4,798 test samples, Mask R-CNN (40 epochs, COCO-pretrained), probreg CPD from one start, "
                     "DBOT's trackers; ours: the first 100 of 200 thesis test scenes (seed 202), the shipped learned "
                     "segmenter, `mesh_pose`'s search over initial rotations, our particle / Gaussian trackers "
                     "(depth only, 10 Hz, re-initialisation on).",
                     "The thesis' standard pipeline adds its 2 cm bias offset to both poses (Table 4.4's 0.02 m row "
                     "equals this table's mask and mesh t means); ours runs without one (the mesh pose needs none); "
                     "Table 4.4 below gives ours at +0.02 m.",
                     "The thesis' t and R are ADD-S AUCs with the rotation or the translation ignored; ours are "
                     "`t_auc` / `r_auc` of report.json, the same definition.",
                     "The thesis' sphere R is 97 where it should be 100 (its sampled point clouds); ours scores the "
                     "sphere's rotation as fully symmetric.",
                     "Objects do not move in the first 3 s in both (the static protocol).",
                     "Our trackers start from `mesh_pose`; with the objects still they can hold that pose but "
                     "hardly better it, so their rows sit at or just under the mesh rows. The thesis' DBOT trackers "
                     "started from a weaker CPD pose and improved on it (mesh mean 88.5, particle 92.9 / 93.6 "
                     "after 1 / 3 s)."), misses=("t43",))


def table_44() -> Table:
    rows = []
    for off, (mask_t, mesh_t, r) in numbers(THESIS_TABLES["4.4"]).items():
        o = float(off.rstrip("m"))
        seed = f"mask t {fmt(mask_t)} · mesh t {fmt(mesh_t)} · R {fmt(r)}"
        rows.append(Row(f"offset {off}", seed, "t44", joined(
            ("mask t ", pose_scores(f"mask_pose{o:+.3f}", "mean", ("t_auc",))),
            ("mesh t ", pose_scores(f"mesh_pose{o:+.3f}", "mean", ("t_auc",))),
            ("R ", pose_scores(f"mesh_pose{o:+.3f}", "mean", ("r_auc",))))))
    return Table("4.4", "Bias offset along the viewing direction", "thesis Table 4.4 (Section 4.3.2)",
                 "mean over the classes of position-only (t) and rotation-only (R) ADD-S AUC, %", rows, notes=(
                     "The thesis shifts along the camera's z axis; `--offset` shifts along each object's viewing "
                     "ray (the same for objects near the image centre). `mask` here is the plain centroid (`--pose "
                     "mask`, no class bias), as in the thesis; `mesh_pose` fits the whole model, so its bias is small "
                     "to begin with and the offset mostly moves it off.",
                     "Blank seed cells: the thesis did not run them; ours are measured anyway.",
                 "The plain centroid of the visible surface lies in front of the object's centre by up to its "
                 "radius, so in both the mask rows gain from a positive offset of about 1.5-2 cm."))


T45_NETWORKS = (("40 epochs", "shipped", "ours: shipped segmenter (15 epochs, 1890 images)"),
                ("80 epochs", "e30ep", "ours: 30 epochs, same data"),
                ("40 epochs (ld)", "ld40", "ours: fine-tuned 40 epochs on 91 images"),
                ("20 epochs (ld)", "ld20", "ours: fine-tuned 8 epochs on 91 images (tools/lowdata_finetune.py)"),
                ("40 epochs (noise)", "noise", "ours: shipped, `--noise thesis`"))


def table_45() -> Table:
    seed = numbers(THESIS_TABLES["4.5"])
    rates = seed_rates()
    rows = []
    for k, (name, step, ours) in enumerate(T45_NETWORKS):
        for cls in (*CLASSES, "mean"):
            rows.append(Row(f"{name} ({ours}) · {cls}", _cells(seed[cls][2 * k: 2 * k + 2]), step,
                            pose_scores("mesh_pose", cls, ("adds_auc", "lt_2cm"))))
        rows.append(Row(f"{name} ({ours}) · detection / error rate %", " / ".join(rates[k]), step, seg_rates))
    noise_seed, _ = SEED_TEXT["noise heavy"]
    rows.append(Row("60 mm noise (Section 4.4 text) ↔ ours `--noise heavy` · mean", noise_seed, "noise_heavy",
                    pose_scores("mesh_pose", "mean", ("adds_auc", "lt_2cm"))))
    return Table("4.5", "Mesh pose from the masks of different segmentation networks",
                 "thesis Table 4.5 and its captions (Section 4.3.2); 60 mm noise: Section 4.4", "mesh_pose ADD-S AUC / "
                 "< 2 cm, % (rate rows: detection / error rate, %)", rows, notes=(
                     "The thesis' networks are Mask R-CNN from COCO weights, 40 or 80 epochs on ~42,500 images; "
                     "ours is trained from scratch on 1890 images (15 epochs shipped, 30 for the longer row), so "
                     "'twice the epochs' is the comparison, not the epoch count.",
                     "Twice the epochs bought the thesis 1.6 points of detection (92.73 -> 94.33 %) and little "
                     "pose accuracy; ours is at the same level either way (the two networks' detection / error rate "
                     "rows and mean rows above): on thesis scenes our detection and pose are saturated at 15 "
                     "epochs (its masks still improve, and clutter gains much: docs/benchmarks.md \"Longer "
                     "training\"). The 30-epoch run's classifier was fit by newer code than the shipped one's "
                     "(the sizes measured on the mask as given, docs/benchmarks.md \"Classifier sizes\"); its "
                     "network was trained over three sessions, resumed from its saved epochs.",
                     "Low data: the thesis fine-tuned from COCO, ours from the shipped weights "
                     "(tools/lowdata_finetune.py's recipe), a nearer start; Table 4.5's caption says 10 epochs for "
                     "the fourth column, its header and Section 4.3.3 say 20.",
                     "Noise: the thesis added depth noise (0-7 mm) and RGB noise and blur; `--noise thesis` is the "
                     "depth part only (a test-time RGB `--augment` switches pose scoring off), and it reaches the "
                     "segmenter too, which reads depth.",
                     "Only objects the segmenter found are scored, in both."),
                 misses=tuple(step for _, step, _ in T45_NETWORKS))


def table_46() -> Table:
    rows = [Row(cls, f"{val} / {tr}", "lowdata_train", lowdata_counts(cls))
            for cls, (val, tr) in ((c[0], c[1:]) for c in parse(THESIS_TABLES["4.6"]))]
    return Table("4.6", "Occurrences per class in the small (low-data) dataset", "thesis Table 4.6 (Section 4.3.3)",
                 "val / train object count (ours: COCO annotations, visible objects)", rows, notes=(
                     "Thesis: 91 training and 15 validation images (Section 4.3.3; 107 samples in Table 4.5's "
                     "caption); ours: 107 thesis scenes, 91 train and 16 val (`--split train=0.85,val=0.15`, seed 103, "
                     "tools/lowdata_finetune.py's set).",))


def table_47() -> Table:
    why = ("YCB-Video (real RGB-D, 21 YCB objects) is not here: it needs the BOP `ycbv` test images and models "
           "(`tablesim evaluate --bop ROOT/ycbv --segmenter gt --pose mesh` scores ground-truth masks) and, to "
           "match PoseCNN / DenseFusion's setting, a segmenter for the YCB classes or PoseCNN's masks")
    rows = []
    for cells in parse(THESIS_TABLES["4.7"]):
        obj, pc_auc, pc_2, df_auc, df_2, own, *res = cells
        rows.append(Row(f"{obj}: PoseCNN / DenseFusion", f"{pc_auc} / {pc_2} · {df_auc} / {df_2}", None,
                        why_not=why))
        if own:
            rows.append(Row(f"{obj} ↔ {own}: mesh · particle 3s", f"{res[0]} / {res[1]} · {res[2]} / {res[3]}",
                            "t43", joined(*(("", pose_scores(s, own, ("adds_auc", "lt_2cm")))
                                            for s in ("mesh_pose", "particle@3s")))))
    return Table("4.7", "Against PoseCNN and DenseFusion on YCB-Video", "thesis Table 4.7 (Section 4.5; DenseFusion "
                 "paper Table 1)", "ADD-S AUC / < 2 cm, %", rows, notes=(
                     "The 'own results' columns are the thesis' Table 4.3 numbers for the classes it pairs with YCB "
                     "objects; ours are Table 4.3's run for the same classes. " + why + ".",))


FIG44, FIG3, FIG7, FIG8 = "repro_fig4_4.png", "repro_fig3.png", "repro_fig7.png", "repro_fig8.png"


def save_figure(fig, path: Path) -> Path:
    """Lay out, write and close a matplotlib figure; returns ``path``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def figure_44_curves(root: Path) -> Path | None:
    folder = root / STEPS["t43"].out
    if not (folder / "instances.csv").is_file():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tablesim.metrics import accuracy_curve

    with open(folder / "instances.csv") as f:
        rows = list(csv.DictReader(f))
    report = load(folder)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    for stage, (seed_auc, _) in SEED_TEXT["fig4.4"].items():
        key = "adds_t_m" if stage == "mask_pose" else "adds_m"
        errs = [float(r[key]) for r in rows if r["stage"] == stage and r[key]]
        if not errs:
            continue
        th, acc = accuracy_curve(errs, 0.1)
        sc = report["pose"][stage]["all"]
        auc = sc["t_auc"] if stage == "mask_pose" else sc["adds_auc"]
        ax.plot(th * 100, acc, label=f"{stage}: ours AUC {auc:.1f} (thesis {seed_auc})")
    ax.set(xlabel="threshold (cm)", ylabel="accuracy (%)", xlim=(0, 10), ylim=(0, 100.5),
           title="accuracy-threshold curve, all objects (thesis Fig. 4.4)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return save_figure(fig, root / "docs" / FIG44)


def table_fig44() -> Table:
    rows = []
    for stage, (seed, _) in SEED_TEXT["fig4.4"].items():
        key = ("t_auc",) if stage == "mask_pose" else ("adds_auc",)
        rows.append(Row(f"{stage} AUC, all objects", seed, "t43", pose_scores(stage, "all", key, 2)))
    return Table("fig4.4", "Accuracy-threshold curves", "thesis Fig. 4.4 and its caption (Section 4.3.1)",
                 "AUC of the curve up to 10 cm, %, all objects pooled (mask_pose: position-only ADD-S)", rows,
                 notes=("The seed's curves are not in the text (figures were not carried over): only its AUCs are "
                        "compared; the plot is ours.",), figure=figure_44_curves, figure_png=FIG44)


def _paper_rows(text: str, ours: dict[str, tuple[str | None, Callable | None]], map_: bool) -> list[Row]:
    rows = []
    for name, *vals in parse(text):
        step, get = ours[name]
        seed = (f"{vals[0]} · " + " / ".join(vals[1:])) if map_ else " / ".join(vals)
        label = name + (f" ↔ ours `{step}`" if step else "")
        rows.append(Row(label, seed, step, get, why_not="" if step else "tablesim has one segmentation network, "
                        "no backbone choice: the Resnet 101 row is ours"))
    return rows


PAPER_NOTES = (
    "Paper: 50 real Kinect V1 images of four overlapping objects (Section 4.2), Mask R-CNN from COCO weights on 1000 "
    "images; ours: 50 synthetic `grasp4` scenes (the paper's four classes close together, seed 204, `--noise "
    "kinect`) and the shipped learned segmenter, trained on other scenes. The real Kinect images cannot be repeated "
    "here: that needs the paper's images with instance labels (not published) or another real RGB-D set with masks "
    "(`--segmenter results` scores any detector's COCO masks on tablesim data; `--bop` takes real BOP datasets "
    "with ground-truth or degraded masks).",
    "The shipped segmenter never saw `grasp4` scenes: it was trained on clutter scenes of all ten classes and on "
    "thesis scenes (README), where few boxes and cylinders stand upright; here most objects stand, and it names "
    "ten classes where the paper's network knew four (the misses and wrong classes are listed under Table 1).",
    "`degraded` (ground truth eroded 3 px with a wandering border) stands in for a network whose masks miss the "
    "object edges, the paper's finding about Mask R-CNN; `don` is `--refine don` (RANSAC plane, DoN, Euclidean "
    "clusters), the paper's method.",
    "Our IoU is over the detected objects (matched at IoU >= 0.5); the paper does not say how it treats misses. "
    "Which of our boxes is the paper's blue or white box is a naming choice (colours are random per scene).",
)


def table_t1() -> Table:
    ours = {"Mask RCNN (Resnet 101)": ("p_learned_none", paper_iou), "Mask RCNN (Resnet 50)": (None, None),
            "DoN": ("p_unlabelled", unlabelled_iou("don")),
            "Euclidean Cluster Extraction": ("p_unlabelled", unlabelled_iou("euclidean")),
            "Ours (Resnet 101)": ("p_learned_don", paper_iou), "Ours (Resnet 50)": (None, None)}
    rows = _paper_rows(PAPER_TABLES["T1"], ours, False)
    rows += [Row(f"(tablesim only) `{s}`", "", s, paper_iou)
             for s in ("p_learned_grabcut", "p_degraded_none", "p_degraded_don", "p_degraded_grabcut")]
    return Table("T1", "IoU per class", "paper Table 1 (Section 4.2)",
                 "mask IoU: cup / blue box (our box) / cylinder / white box (our box_small)", rows, notes=(
                     *PAPER_NOTES,
                     "DoN and Euclidean rows are unlabelled segmentations (no classes), matched to the objects one "
                     "to one by IoU (Hungarian), 0 for an object left unmatched: the best any assignment of segments "
                     "to objects can score. The paper does not say how it matched its unlabelled segments (its "
                     "0.2-0.36 are far lower).",),
                 misses=("p_learned_none", "p_learned_don", "p_learned_grabcut"))


def table_t2() -> Table:
    ours = {"Mask RCNN (Resnet 101)": ("p_learned_none", paper_map), "Mask RCNN (Resnet 50)": (None, None),
            "Ours (Resnet 101)": ("p_learned_don", paper_map), "Ours (Resnet 50)": (None, None)}
    rows = _paper_rows(PAPER_TABLES["T2"], ours, True)
    rows += [Row(f"(tablesim only) `{s}`", "", s, paper_map)
             for s in ("p_learned_grabcut", "p_degraded_none", "p_degraded_don", "p_degraded_grabcut")]
    return Table("T2", "Mean average precision", "paper Table 2 (Section 4.2)",
                 "COCO mask mAP@[.50:.95] · per class cup / blue box / cylinder / white box (ours: mAP = mean of the "
                 "four)", rows, notes=PAPER_NOTES[:1])


def table_timing() -> Table:
    seed = SEED_TEXT["timing"]
    rows = [Row("segmentation network per image", seed["segment"][0], "p_learned_don", timing("segment")),
            Row("3D branch (plane, DoN, Euclidean clusters) per image", seed["refine"][0], "p_learned_don",
                timing("refine")),
            Row("whole per image (segment + refine + mask pose)", seed["total"][0], "p_learned_don", total_time),
            Row("(tablesim only) GrabCut refinement per image", "", "p_learned_grabcut", timing("refine"))]
    return Table("timing", "Time per image", "paper Section 5 (Discussion)", "mean time per 640x480 image", rows,
                 notes=("Paper: Intel i5 9th gen + GTX 1650 GPU; ours: the CPU named under Commands (no GPU), torch "
                        "with 2 threads; report.json `timing` (`mean_s`, the first image's model loading included). "
                        "A run that shared the CPU gives upper bounds (the load average before and after a run is in "
                        f"{CACHE} where it was recorded); docs/benchmarks.md times the same stages on a quiet "
                        "machine.",))


def object_box(root: Path, data: str, split: str, image_id: int, pad: int = 30,
               aspect: float = 4 / 3) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) px around every annotated object of one image of a dataset (its COCO file), padded and
    widened to width / height = ``aspect`` (within the image)."""
    coco = json.loads((root / data / "coco" / f"{split}.json").read_text())
    boxes = [a["bbox"] for a in coco["annotations"] if a["image_id"] == image_id]
    img = next(i for i in coco["images"] if i["id"] == image_id)
    x0, y0 = min(b[0] for b in boxes) - pad, min(b[1] for b in boxes) - pad
    x1, y1 = max(b[0] + b[2] for b in boxes) + pad, max(b[1] + b[3] for b in boxes) + pad
    w, h = max(x1 - x0, aspect * (y1 - y0)), max(y1 - y0, (x1 - x0) / aspect)  # widened to the aspect ratio
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    x0 = min(max(0, cx - w / 2), img["width"] - w)
    y0 = min(max(0, cy - h / 2), img["height"] - h)
    return max(0, int(x0)), max(0, int(y0)), min(img["width"], int(x0 + w)), min(img["height"], int(y0 + h))


def montage(root: Path, panels: list[tuple[str, str]], name: str, data: str = GRASP4_TEST, height: int = 260,
            images: int = 2) -> Path | None:
    """Overlay pictures side by side: per ``(step, caption)`` a column, per image (the first ``images`` overlays
    of each step) a row, each cropped to the image's objects and scaled to ``height`` px, as a palette PNG under
    docs/ (a few hundred kB at most)."""
    from PIL import Image, ImageDraw

    columns = []
    for step, caption in panels:
        files = sorted((root / STEPS[step].out / "overlays").glob("*.png"))[:images]
        if len(files) < images:
            return None
        column = []
        for k, f in enumerate(files):
            im = Image.open(f).convert("RGB").crop(object_box(root, data, "test", int(f.stem)))
            im = im.resize((round(im.width * height / im.height), height))
            if k == 0:
                ImageDraw.Draw(im).rectangle((0, 0, im.width, 13), fill=(0, 0, 0))
                ImageDraw.Draw(im).text((3, 1), caption, fill=(255, 255, 255))
            column.append(im)
        columns.append(column)
    out = Image.new("RGB", (sum(max(im.width for im in col) for col in columns), height * images), "white")
    x = 0
    for col in columns:
        for k, im in enumerate(col):
            out.paste(im, (x, k * height))
        x += max(im.width for im in col)
    path = root / "docs" / name
    out.quantize(colors=192).save(path, optimize=True)
    return path


def table_fig3() -> Table:
    rows = [Row(f"mean IoU, `{s}`", q, s, mean_iou) for s, q in (
        ("p_learned_none", ""), ("p_learned_grabcut", "GrabCut loses border regions"),
        ("p_learned_don", "DoN keeps more of them"), ("p_degraded_none", ""),
        ("p_degraded_grabcut", "GrabCut loses border regions"), ("p_degraded_don", "DoN keeps more of them"))]
    return Table("fig3", "GrabCut against DoN", "paper Fig. 3 (Section 3.2)",
                 "mean IoU over the classes (the seed's figure is qualitative)", rows, notes=(
                     "Paper: GrabCut (the Mask R-CNN + GrabCut method of its ref. 13) is limited by the low "
                     "resolution and contrast of the Kinect image and denies regions near the border. Ours: "
                     "`--refine grabcut` (cv2.grabCut from each mask's bands) beside `--refine don` on the same masks; "
                     "the picture shows the first scene (learned masks, GrabCut, DoN).",
                     "Here GrabCut scores above DoN on both kinds of masks, the opposite of the paper's reading: "
                     "our images are rendered with sharp colour edges between unique hues, which is what GrabCut's "
                     "colour model needs, where the paper's Kinect V1 images had low resolution and contrast; DoN "
                     "reads the depth, which `--noise kinect` gives a Kinect V1's noise model.",),
                 figure=lambda root: montage(root, [("p_learned_none", "learned"),
                                                    ("p_learned_grabcut", "learned + grabcut"),
                                                    ("p_learned_don", "learned + don")], FIG3,
                                            images=1, height=300), figure_png=FIG3)


def overlay_count(folder: Path) -> str:
    return f"{len(list((folder / 'overlays').glob('*.png')))} images in `.../{folder.name}/overlays/`"


def table_fig7() -> Table:
    rows = [Row(f"overlays written by `{s}`", "Fig. 7 (b) / (c)", s, overlay_count) for s in
            ("p_learned_none", "p_learned_don")]
    return Table("fig7", "Overlays: network masks against the refined ones", "paper Fig. 7 (Section 4.2)",
                 "pictures: masks tinted, boxes, class and score (`tablesim evaluate --overlays N`)", rows,
                 notes=("The seed's figure is qualitative (not carried over); ours: the first scene, learned masks "
                        "beside learned + DoN.",),
                 figure=lambda root: montage(root, [("p_learned_none", "learned (Fig. 7b)"),
                                                    ("p_learned_don", "learned + don (Fig. 7c)")], FIG7),
                 figure_png=FIG7)


def figure_8(root: Path) -> Path | None:
    a, b = root / STEPS["p_learned_none"].out, root / STEPS["p_learned_don"].out
    if not ((a / "instances.csv").is_file() and (b / "instances.csv").is_file()):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(8, 5), dpi=90, sharey=True)
    for ax, (paper, ours) in zip(axes.flat, PAPER_CLASSES.items()):
        for folder, name in ((a, "learned"), (b, "learned + don")):
            v = instance_ious(folder, ours)
            ax.plot(range(1, len(v) + 1), v, "o-", ms=2.5, lw=1, label=name)
        ax.set(title=f"{paper} (our {ours}) IoU", xlabel="sample", ylim=(0, 1.02))
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    return save_figure(fig, root / "docs" / FIG8)


def table_fig8() -> Table:
    rows = []
    for paper, ours in PAPER_CLASSES.items():
        rows.append(Row(f"{paper}: samples with IoU > 0.9, network masks", f"{SEED_TEXT['fig8 > 0.9'][paper]} of 50",
                        "p_learned_none", above(ours)))
        rows.append(Row(f"{paper}: samples with IoU > 0.9, refined (`don`)", "", "p_learned_don", above(ours)))
        rows.append(Row(f"{paper}: median IoU, refined (`don`)",
                        "around 0.8" if paper == "blue box" else "≥ or ≈ 0.85", "p_learned_don", median_iou(ours)))
    return Table("fig8", "IoU per sample", "paper Fig. 8 and its discussion (Section 4.2)",
                 "over the first 50 objects of the class (0 where missed)", rows, notes=(
                     "The seed's counts are read from its text about Fig. 8 (the plots were not carried over); a "
                     "paper sample is one of 50 experiments, ours one visible object of the class in image order.",),
                 figure=figure_8, figure_png=FIG8)


def tables() -> list[Table]:
    return [table_41(), table_42(), table_43(), table_44(), table_45(), table_46(), table_fig44(), table_47(),
            table_t1(), table_t2(), table_timing(), table_fig3(), table_fig7(), table_fig8()]


#: the pseudo-step of Table 4.1: our presets are read from the code, nothing is run
STEPS["augment"] = Step(("python", "-c", 'from tablesim.augment import augmentation; print(augmentation("medium")'
                         '.compose, augmentation("heavy").compose)'), "src/tablesim", "src/tablesim/augment.py", 0)

# ---------------------------------------------------------------------------------------------------------------
# The document.


def live_cell(row: Row, root: Path) -> str | None:
    """Our cell read from the output of ``row``'s step under ``root``; None when that output does not exist."""
    step = STEPS[row.step]
    if not is_done(step, root):
        return None
    try:
        return row.value(root / step.out)
    except (OSError, KeyError, ValueError) as e:
        return f"unreadable output ({type(e).__name__}: {e})"


def row_key(t: Table, row: Row) -> str:
    return f"{t.key} | {row.label}"


def code_version(root: Path) -> str:
    """The last commit that changed the code or the assets (what decides a step's output), "+changes" where the
    work tree differs from it there; "unknown" outside a git checkout."""
    try:
        head = subprocess.run(["git", "log", "-1", "--format=%h", "--", "src", "assets"], cwd=root, check=True,
                              capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src", "assets"], cwd=root, check=True,
                               capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return (head or "unknown") + ("+changes" if dirty else "")


def step_inputs(name: str, root: Path) -> dict[str, str]:
    """sha256 (first 16 hex digits) of each committed file (``assets/...``) that ``name``'s chain of steps reads:
    the files named in the commands, and the shipped checkpoint where the learned segmenter runs without
    ``--checkpoint``."""
    out = {}
    for n in chain(name):
        argv = STEPS[n].argv
        named = [a for a in argv if a.startswith("assets/")]
        if "learned" in argv and "--checkpoint" not in argv:
            named.append(SHIPPED)
        for a in named:
            if (root / a).is_file():
                out[a] = hashlib.sha256((root / a).read_bytes()).hexdigest()[:16]
    return out


class Results:
    """Our cells per step, ``live`` (read from the step's output under ``root``) or ``cached`` (``CACHE``, what
    an earlier run's output gave). A cached entry holds while the step's chain of commands and the committed files
    it reads are those of now; its provenance (code version, machine, date, run time) is listed under its table."""

    def __init__(self, root: Path, use_cache: bool = True):
        self.root = root
        path = root / CACHE
        self.cache: dict = json.loads(path.read_text())["steps"] if use_cache and path.is_file() else {}
        self.live: dict[str, dict] = {}
        self._identities: dict[str, dict] = {}  # per step, computed once (it hashes the checkpoint)

    def _identity(self, name: str) -> dict:
        if name not in self._identities:
            self._identities[name] = {"chain": [STEPS[n].command for n in chain(name)],
                                      "inputs": step_inputs(name, self.root)}
        return self._identities[name]

    def cached(self, name: str) -> dict | None:
        entry = self.cache.get(name)
        if entry is None or {k: entry.get(k) for k in ("chain", "inputs")} != self._identity(name):
            return None
        return entry

    def state(self, name: str) -> str | None:
        if is_done(STEPS[name], self.root):  # "augment" too: its output is the code
            return "live"
        return "cached" if self.cached(name) is not None else None

    def _live_entry(self, name: str) -> dict:
        if name not in self.live:
            prov = self.root / PROVENANCE / f"{name}.json"
            if prov.is_file():
                provenance = json.loads(prov.read_text())
            else:
                made = time.strftime("%Y-%m-%d", time.localtime((self.root / STEPS[name].done).stat().st_mtime))
                provenance = {"run": f"made {made}, before runs were recorded"}
            self.live[name] = {**self._identity(name), "provenance": provenance, "cells": {}}
        return self.live[name]

    def cell(self, t: Table, row: Row) -> str:
        if row.step is None:
            return CANNOT
        value = live_cell(row, self.root)
        if value is not None:
            if row.step != "augment" and not value.startswith("unreadable output"):
                self._live_entry(row.step)["cells"][row_key(t, row)] = value
            return value
        entry = self.cached(row.step)
        return entry["cells"].get(row_key(t, row), NOT_RUN) if entry else NOT_RUN

    def misses(self, name: str) -> str | None:
        """The step's misses and wrong classes (tools/report_segmenter.py's summary of its instances.csv)."""
        folder = self.root / STEPS[name].out
        if (folder / "instances.csv").is_file():
            from report_segmenter import errors_summary

            self._live_entry(name)["misses"] = text = errors_summary(str(folder))
            return text
        entry = self.cached(name)
        return entry.get("misses") if entry else None

    def provenance(self, name: str) -> str:
        """Code version, date, run time and CPU of the run that made step ``name``'s output (live steps are
        recorded in the cache from here); a resumed training's time and code are those of its last part."""
        entry = self._live_entry(name) if self.state(name) == "live" else self.cached(name)
        p = entry["provenance"]
        if "code" not in p:
            return p.get("run", "")
        cpu = p["machine"].split(", Python")[0]  # the software versions are in the cache file
        part = " for its last part (resumed)" if p.get("resumed") else ""
        return f"code {p['code']}, {p['finished'][:10]}, {p['seconds']:.0f} s{part} on {cpu}"

    def save(self) -> Path:
        """Writes ``CACHE``: the entries read live in this run, and the cached ones that still hold."""
        steps = {n: e for n, e in self.cache.items() if n not in self.live and self.cached(n) is not None}
        steps.update(self.live)
        path = self.root / CACHE
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"about": "written by tools/reproduce.py: per step, what its output gave",
                                    "steps": dict(sorted(steps.items()))}, indent=1, ensure_ascii=False) + "\n")
        return path


def cell(row: Row, root: Path) -> str:
    """Our cell of ``row`` from the outputs under ``root`` only (no cache)."""
    if row.step is None:
        return CANNOT
    value = live_cell(row, root)
    return NOT_RUN if value is None else value


def table_steps(t: Table) -> list[str]:
    names: list[str] = []
    for s in [*(r.step for r in t.rows if r.step), *t.extra_steps]:
        names += [n for n in chain(s) if n not in names]
    return names


def render_figure(t: Table, results: Results) -> list[str]:
    root = results.root
    path = t.figure(root)
    if path is not None:
        return ["", f"![{t.title}]({path.relative_to(root / 'docs')})"]
    kept = root / "docs" / t.figure_png
    if t.figure_png and kept.is_file() and all(results.state(n) for n in table_steps(t)):
        return ["", f"![{t.title}]({t.figure_png}) (drawn from the cached runs' outputs)"]
    return ["", "Figure: not run (made from the outputs of the steps below)."]


def render_table(t: Table, root: Path, results: Results | None = None) -> list[str]:
    results = results or Results(root, use_cache=False)
    lines = [f"## {t.source}: {t.title}", "", f"Cells: {t.cells}.", "", "| row | seed | tablesim | command |",
             "|---|---|---|---|"]
    for r in t.rows:
        cmd = f"`{r.step}`" if r.step else "—"  # the reason is listed under Commands
        lines.append(f"| {r.label} | {r.seed or '—'} | {results.cell(t, r)} | {cmd} |")
    if t.figure is not None:
        lines += render_figure(t, results)
    lines += ["", "Differences that matter:", ""] + [f"- {n}" for n in t.notes]
    misses = [(n, results.misses(n)) for n in t.misses]
    if any(text for _, text in misses):
        lines += ["", "Misses and wrong classes (instances.csv):", ""]
        lines += [f"- `{n}`: {text}" for n, text in misses if text]
    lines += ["", "Commands:", ""]
    for name in table_steps(t):
        s, state = STEPS[name], results.state(name)
        if state is None:
            note = f"not run, about {s.minutes:g} min here"
        elif name == "augment":
            note = "read from the code"
        else:
            note = ("done" if state == "live" else f"cached in {CACHE}") + f"; {results.provenance(name)}"
        lines.append(f"- `{name}` ({note}): `{s.command}`")
    missing = [r.why_not for r in t.rows if r.step is None]
    for why in dict.fromkeys(missing):
        lines.append(f"- cannot be repeated here: {why}.")
    return lines + [""]


def document(root: Path = ROOT, results: Results | None = None) -> str:
    results = results or Results(root)
    lines = ["# Reproduction: the seeds' tables beside tablesim's", "",
             "Written by `python tools/reproduce.py` from the outputs of the commands listed under each table (run "
             f"the missing ones with `--run`). Seeds: the {THESIS} and the {PAPER}; their numbers are transcribed in "
             "tools/reproduce.py (`THESIS_TABLES`, `PAPER_TABLES`, `SEED_TEXT`). A cell is ours only when its "
             f"command's output exists, or when `{CACHE}` holds what that output gave (the same commands, the same "
             f"committed checkpoint); otherwise it reads \"{NOT_RUN}\". Under each table every step names the code "
             "version (the last commit that changed src/ or assets/), the machine, the date and the run time that "
             "made it. Each table ends with the differences in method or data that matter when reading the two "
             "columns side by side.", ""]
    todo = [n for n in STEPS if results.state(n) is None]
    if todo:
        lines += [f"Not run yet: {len(todo)} steps, about {sum(STEPS[n].minutes for n in todo):.0f} min here "
                  "(`python tools/reproduce.py --list`).", ""]
    for t in tables():
        lines += render_table(t, root, results)
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------------------------------------------------------------------
# Running the steps, and the paper's unlabelled baselines.


def run_step(name: str, root: Path = ROOT) -> None:
    """Runs step ``name`` unless its output exists (a training whose checkpoint exists without its classifier
    record was interrupted: it goes on with ``--resume`` from its last saved epoch); on success writes its
    provenance (``PROVENANCE``; ``seconds`` then counts this run only)."""
    from bench_render import machine

    step = STEPS[name]
    if is_done(step, root):
        print(f"skip (exists): {step.command}")
        return
    argv = list(step.argv)
    argv[0] = str(Path(sys.executable).parent / "tablesim") if argv[0] == "tablesim" else sys.executable
    resumed = argv[1] == "train" and (root / step.out).exists()  # an interrupted training: its last epoch saved
    if resumed:
        argv.append("--resume")
    print(f"run: {step.command}{' --resume' if resumed else ''}", flush=True)
    code, load, t0 = code_version(root), os.getloadavg()[0], time.perf_counter()
    subprocess.run(argv, check=True, cwd=root)
    seconds = time.perf_counter() - t0
    prov = root / PROVENANCE / f"{name}.json"
    prov.parent.mkdir(parents=True, exist_ok=True)
    prov.write_text(json.dumps({"command": step.command, "code": code, "machine": machine(), "seconds": seconds,
                                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                "load_average": [round(load, 2), round(os.getloadavg()[0], 2)],
                                "resumed": resumed}, indent=1) + "\n")
    print(f"  {seconds:.0f} s", flush=True)


def to_run(names: list[str], results: Results) -> list[str]:
    """The steps among ``names`` that neither an output nor the cache answers, each after the steps it needs
    (whose outputs must exist to run it, cached or not)."""
    out: list[str] = []
    for n in names:
        if results.state(n) is None:
            out += [m for m in chain(n) if m not in out and not is_done(STEPS[m], results.root)]
    return out


def unlabelled(data: str, split: str, out: str) -> Path:
    """The paper's DoN-only and Euclidean-only rows of Table 1 on ``data``'s ``split``: each visible object's IoU
    with its one-to-one (Hungarian) match among the unlabelled segments, 0 where unmatched; per class means and
    seconds per image, into ``out/report.json``."""
    import numpy as np

    from bench_refine import hungarian_ious
    from tablesim.dataset.reader import DatasetReader
    from tablesim.perception.refine import RefineConfig, don_segmentation, euclidean_segmentation

    cfg, report = RefineConfig(), {}
    sp = DatasetReader(data).split(split)
    for row, fn in (("don", don_segmentation), ("euclidean", euclidean_segmentation)):
        ious: dict[str, list[float]] = {}
        secs = []
        for k in range(len(sp)):
            s = sp[k]
            gts = [g for g in s.gts if g.mask_visib.any()]
            t0 = time.perf_counter()
            masks = fn(s.depth, s.camera, cfg)
            secs.append(time.perf_counter() - t0)
            for g, v in zip(gts, hungarian_ious([g.mask_visib for g in gts], masks)):
                ious.setdefault(g.label, []).append(float(v))
        per = {c: float(np.mean(v)) for c, v in ious.items()}
        report[row] = {"iou": {"mean": float(np.mean(list(per.values()))), "per_class": per},
                       "timing": {"mean_s": float(np.mean(secs))}, "images": len(secs)}
    path = Path(out) / "report.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"config": {"data": data, "split": split}, **report}, indent=1))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="store_true", help="run the missing steps first (skip existing outputs)")
    ap.add_argument("--only", default=None, help="comma-separated table keys for --run/--list, e.g. 4.3,T1")
    ap.add_argument("--list", action="store_true", help="print the steps, their state and estimated minutes")
    ap.add_argument("--no-cache", action="store_true", help=f"ignore {CACHE}: run (with --run) and show only "
                    "what the outputs under data/ give")
    ap.add_argument("--unlabelled", metavar="DATA", help="(a step) the paper's DoN / Euclidean rows on DATA")
    ap.add_argument("--split", default="test")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if args.unlabelled:
        if not args.out:
            raise SystemExit("expected --out FOLDER with --unlabelled")
        print(f"wrote {unlabelled(args.unlabelled, args.split, args.out)}")
        return 0
    chosen = tables()
    if args.only:
        keys = {k.strip() for k in args.only.split(",")}
        unknown = keys - {t.key for t in chosen}
        if unknown:
            raise SystemExit(f"unknown table keys {sorted(unknown)}; expected some of {[t.key for t in chosen]}")
        chosen = [t for t in chosen if t.key in keys]
    names: list[str] = []
    for t in chosen:
        names += [n for n in table_steps(t) if n not in names]
    known = Results(ROOT, use_cache=not args.no_cache)
    if args.list:
        for n in names:
            print(f"{known.state(n) or f'{STEPS[n].minutes:g} min':>8}  {n}: {STEPS[n].command}")
        return 0
    if args.run:
        for n in to_run(names, known):
            run_step(n)
    results = Results(ROOT, use_cache=not args.no_cache)
    DOC.write_text(document(ROOT, results))
    print(f"wrote {DOC} and {results.save()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
