"""Write the "## Learned segmenter accuracy" section of docs/benchmarks.md from `tablesim evaluate` reports.

    .venv/bin/python tools/report_segmenter.py --run "thesis test=data/eval_learned_thesis" \
        --run "thesis, medium TTA=data/eval_learned_thesis_medium" ... --write

Each ``--run NAME=FOLDER`` is one evaluate run (its report.json). The section gives, per run, the command (from
its stored config), detection rate, error rate, COCO mask mAP / AP50 / AP75 and mean IoU (the thesis' Table 4.2
layout: one row per run), then per class the mask AP and IoU of every run (thesis Table 4.6 layout).
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from eval_reports import evaluate_command, load_report  # noqa: E402

from bench_render import machine, publish  # noqa: E402

SECTION = "## Learned segmenter accuracy"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="append", required=True, help="NAME=FOLDER of one evaluate run")
    ap.add_argument("--note", action="append", default=[], help="a paragraph to add under the tables")
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)
    runs = []
    for spec in args.run:
        if "=" not in spec:
            raise SystemExit(f"expected --run NAME=FOLDER, found {spec!r}")
        name, folder = spec.split("=", 1)
        runs.append((name, folder, load_report(folder)))
    lines = [SECTION, "", f"Machine: {machine()}. Targets: detection rate >= 98 %, error rate <= 0.2 % (thesis "
             "Mask R-CNN: 92.7 % and 0.16 %). Detection = a visible object matched by a mask of IoU >= 0.5 (any "
             "class); error rate = matched objects given the wrong class.", "",
             "| run | images | objects | detection rate % | error rate % | mask mAP | AP50 | AP75 | mean IoU |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, _, r in runs:
        s = r["segmentation"]
        ap_ = s["mask_ap"]
        lines.append(f"| {name} | {r['images']} | {s['n_gt']} | {s['detection_rate']:.1f} | {s['error_rate']:.2f} | "
                     f"{ap_['mAP']:.3f} | {ap_['AP50']:.3f} | {ap_['AP75']:.3f} | {s['iou']['mean']:.3f} |")
    classes = []
    for _, _, r in runs:
        classes += [c for c in r["segmentation"]["iou"]["per_class"] if c not in classes]
    lines += ["", "Per class, mask AP / mean IoU:", "",
              "| class | " + " | ".join(name for name, _, _ in runs) + " |", "|---|" + "---:|" * len(runs)]
    for c in classes:
        cells = []
        for _, _, r in runs:
            s = r["segmentation"]
            a, i = s["mask_ap"]["per_class"].get(c), s["iou"]["per_class"].get(c)
            cells.append(" / ".join("-" if v is None else f"{v:.3f}" for v in (a, i)))
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", "Misses and wrong classes (from each run's instances.csv):", ""]
    lines += [f"- {name}: {errors_summary(folder)}" for name, folder, _ in runs]
    lines += ["", "By visible fraction of the object (objects / missed / wrong class):", "",
              "| run | " + " | ".join(f"{a:.2f}-{b:.2f}" for a, b in VISIBILITY_BINS) + " |",
              "|---|" + "---:|" * len(VISIBILITY_BINS)]
    lines += [f"| {name} | " + " | ".join(f"{n} / {m} / {w}" for n, m, w in by_visibility(folder)) + " |"
              for name, folder, _ in runs]
    lines += ["", "Commands:", ""] + [f"- {name}: `{evaluate_command(r, folder)}`" for name, folder, r in runs]
    for note in args.note:
        lines += ["", note]
    text = "\n".join(lines)
    return publish(text, args.write)


#: visible-fraction bins (BOP's visib_fract) of the breakdown; the last one closed at 1
VISIBILITY_BINS = ((0.0, 0.3), (0.3, 2 / 3), (2 / 3, 0.9), (0.9, 1.0))


def segmentation_rows(folder: str) -> list[dict]:
    """The segmentation rows of a run's instances.csv (one per visible object)."""
    with open(Path(folder) / "instances.csv") as f:
        return [r for r in csv.DictReader(f) if r["stage"] == "segmentation"]


def wrong_class(row: dict) -> bool:
    """A matched object given another class (``predicted`` is empty where nothing matched it)."""
    return row.get("predicted") not in ("", None, row["label"])


def by_visibility(folder: str) -> list[tuple[int, int, int]]:
    """Per ``VISIBILITY_BINS`` bin: (visible objects, missed, detected with the wrong class) of a run."""
    out = []
    rows = segmentation_rows(folder)
    for k, (lo, hi) in enumerate(VISIBILITY_BINS):
        last = k == len(VISIBILITY_BINS) - 1
        sel = [r for r in rows if lo <= float(r["visib_fract"]) < hi or (last and float(r["visib_fract"]) == hi)]
        missed = sum(r["detected"] != "True" for r in sel)
        wrong = sum(map(wrong_class, sel))
        out.append((len(sel), missed, wrong))
    return out


def errors_summary(folder: str, top: int = 4, visible: float = 2 / 3) -> str:
    """One line on a run's segmentation rows: the misses (and how many of them are under ``visible`` of their
    area visible) and the most frequent wrong classes (true -> predicted)."""
    rows = segmentation_rows(folder)
    if not rows or "predicted" not in rows[0]:
        return "instances.csv has no predicted classes (written by an older tablesim); evaluate again"
    missed = [r for r in rows if r["detected"] != "True"]
    hidden = sum(float(r["visib_fract"]) < visible for r in missed)
    wrong = Counter((r["label"], r["predicted"]) for r in rows if wrong_class(r))
    pairs = ", ".join(f"{a} -> {b} x{n}" for (a, b), n in wrong.most_common(top))
    return (f"{len(missed)} missed ({hidden} of them under {visible:.0%} visible); {sum(wrong.values())} wrong"
            + (f", most often {pairs}" if pairs else ""))


if __name__ == "__main__":
    raise SystemExit(main())
