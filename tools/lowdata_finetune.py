"""Low data, thesis Table 4.6: fine-tune the learned segmenter on 91 training images and score it as Tables 4.5/4.6 do.

    python tools/lowdata_finetune.py [--init assets/models/segmenter.pt] [--epochs 20] [--lr 1e-3] [--out data/lowdata]

The thesis fine-tuned Mask R-CNN from COCO weights on 107 images (91 train, 16 val) and tested on new scenes. Here
the same split is trained twice, the same number of epochs: from scratch and from ``--init`` (``tablesim train
--init``: the network and, for the same classes, the instance classifier start from that checkpoint); both are
scored on 200 new thesis test scenes (segmentation: detection, error rate, mask mAP, IoU; pose: mask and mesh
pose from the predicted masks, ADD-S AUC and < 2 cm, the Table 4.5 row). Every step is a ``tablesim`` command
(printed, and written into the section); a step whose output exists is skipped, so an interrupted run continues.
Writes the section "Low data: fine-tuning" of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from randomization_gain import TABLESIM, run  # noqa: E402

from bench_render import machine, publish  # noqa: E402

SECTION = "## Low data: fine-tuning"


def cells(report: Path) -> dict:
    """The numbers of one evaluate run's report.json that the section's table shows."""
    r = json.loads((report / "report.json").read_text())
    seg, pose = r["segmentation"], r["pose"]
    row = {"det": seg["detection_rate"], "err": seg["error_rate"], "map": seg["mask_ap"]["mAP"],
           "iou": seg["iou"]["mean"]}
    for name, key in (("mask_pose", "t_auc"), ("mesh_pose", "adds_auc")):  # mask pose: a position only
        row[name] = (pose[name]["all"][key], pose[name]["all"]["lt_2cm"])
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--init", default="assets/models/segmenter.pt")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--lr", type=float, default=1e-3, help="learning rate of the fine-tuning run")
    ap.add_argument("--classifier-epochs", type=int, default=12)
    ap.add_argument("--test", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scratch", action="store_true", help="also train from scratch for the same epochs")
    ap.add_argument("--out", default="data/lowdata")
    args = ap.parse_args()
    out = Path(args.out)
    log: list[str] = []
    run([TABLESIM, "generate", "--out", str(out / "train"), "--preset", "thesis", "--num", "107", "--seed", "103",
         "--split", "train=0.85,val=0.15", "--workers", str(args.workers), "--quiet"], out / "train" / "dataset.json",
        log)
    run([TABLESIM, "generate", "--out", str(out / "test"), "--preset", "thesis", "--num", str(args.test), "--seed",
         "202", "--split", "test=1", "--workers", str(args.workers), "--quiet"], out / "test" / "dataset.json", log)
    models = {"fine-tuned from " + Path(args.init).name: ("finetune", ["--init", args.init, "--lr", str(args.lr)])}
    if args.scratch:
        models["from scratch"] = ("scratch", [])
    models["reference: " + Path(args.init).name + " as shipped"] = ("init", None)
    rows = {}
    for name, (tag, extra) in models.items():
        ckpt = Path(args.init) if extra is None else out / f"seg_{tag}.pt"
        if extra is not None:
            run([TABLESIM, "train", "--data", str(out / "train"), "--out", str(ckpt), "--epochs", str(args.epochs),
                 "--augment", "medium", "--classifier-epochs", str(args.classifier_epochs), "--seed", "0", *extra,
                 "--resume"], ckpt.with_name(ckpt.stem + "_classifier.csv"), log)  # done: its classifier written
        report = out / f"eval_{tag}"
        run([TABLESIM, "evaluate", "--data", str(out / "test"), "--split", "test", "--segmenter", "learned",
             "--checkpoint", str(ckpt), "--pose", "mask,mesh", "--quiet", "--out", str(report)],
            report / "report.json", log)
        rows[name] = cells(report)
    lines = [SECTION, "",
             f"`python tools/lowdata_finetune.py --init {args.init} --epochs {args.epochs} --lr {args.lr}"
             f"{' --scratch' if args.scratch else ''} --out {args.out}`, on {machine()}. Thesis Table 4.6's low-data "
             f"protocol: 107 thesis scenes (91 train, 16 val, seed 103), {args.epochs} network epochs (augment "
             f"medium) and {args.classifier_epochs} classifier epochs; tested on {args.test} new thesis scenes (seed "
             "202). Segmentation in % (detected, wrong class among the detected), COCO mask mAP, mean IoU of the "
             "matched masks; pose from the predicted masks (thesis Table 4.5): the mask pose's position AUC (it has "
             "no rotation) and the mesh pose's ADD-S AUC, each with its share < 2 cm.", "",
             "| network | detected % | wrong class % | mask mAP | IoU | mask pose position AUC / <2cm | mesh pose "
             "ADD-S AUC / <2cm |", "|---|---:|---:|---:|---:|---:|---:|"]
    for name, c in rows.items():
        lines.append(f"| {name} | {c['det']:.1f} | {c['err']:.2f} | {c['map']:.3f} | {c['iou']:.3f} | "
                     f"{c['mask_pose'][0]:.1f} / {c['mask_pose'][1]:.1f} | {c['mesh_pose'][0]:.1f} / "
                     f"{c['mesh_pose'][1]:.1f} |")
    lines += ["", "Thesis (Mask R-CNN fine-tuned from COCO weights on the 91 images): 95.16 % detected, 0.68 % wrong. "
              "The goal (issue 22 item 5): >= 97 % detected and <= 1 % wrong. The shipped weights were trained on "
              "1890 thesis-style scenes of other seeds, a nearer start than COCO's photographs: this measures what "
              "tablesim's own transfer recipe gives a user with a few images, not the thesis' domain gap.", "",
              "Commands:", "", "```bash", *log, "```"]
    publish("\n".join(lines) + "\n", write=True)


if __name__ == "__main__":
    main()
