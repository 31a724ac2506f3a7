"""Write the "## Tracking accuracy" section of docs/benchmarks.md from `tablesim evaluate --tracker` reports.

    .venv/bin/python tools/report_tracking.py --static data/eval_track_static \
        --moving data/eval_track_moving --moving-noreinit data/eval_track_moving_noreinit --write

Each folder is one evaluate run (its report.json); the section shows the command each was made with (from its
stored config), the static protocol per class in the thesis' Table 4.3 layout (ADD-S AUC and < 2 cm after 1 s
and 3 s, particle beside gaussian) and the moving protocol over time with and without re-initialisation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from eval_reports import evaluate_command, load_report  # noqa: E402

from bench_render import machine, publish  # noqa: E402

SECTION = "## Tracking accuracy"


def static_table(r: dict) -> list[str]:
    stages = [s for s in ("mesh_pose", "particle@1s", "particle@3s", "gaussian@1s", "gaussian@3s") if s in r["pose"]]
    head = "| class | " + " | ".join(f"{s} AUC | {s} <2cm" for s in stages) + " |"
    lines = [head, "|---|" + "---:|---:|" * len(stages)]
    for cls in r["classes"]:
        cells = []
        for s in stages:
            pc = r["pose"][s]["per_class"].get(cls)
            cells += [f"{pc['adds_auc']:.1f}", f"{pc['lt_2cm']:.1f}"] if pc else ["-", "-"]
        lines.append(f"| {cls} | " + " | ".join(cells) + " |")
    mean = []
    for s in stages:
        m = r["pose"][s]["mean"]
        mean += [f"**{m['adds_auc']:.1f}**", f"**{m['lt_2cm']:.1f}**"]
    lines.append("| **mean** | " + " | ".join(mean) + " |")
    return lines


def over_time(with_reinit: dict, without: dict, every: float = 0.5) -> list[str]:
    trackers = list(with_reinit["tracking"])
    head = "| t (s) | " + " | ".join(f"{t} AUC | {t} lost % | {t} AUC no re-init | {t} lost % no re-init"
                                       for t in trackers) + " |"
    lines = [head, "|---:|" + "---:|---:|---:|---:|" * len(trackers)]
    ts = with_reinit["tracking"][trackers[0]]["t"]
    for i, t in enumerate(ts):
        if abs(t / every - round(t / every)) > 1e-6:
            continue
        cells = []
        for name in trackers:
            a, b = with_reinit["tracking"][name], without["tracking"][name]
            cells += [f"{a['adds_auc'][i]:.1f}", f"{a['lost_rate'][i]:.1f}", f"{b['adds_auc'][i]:.1f}",
                      f"{b['lost_rate'][i]:.1f}"]  # lost_rate is in percent
        lines.append(f"| {t:.1f} | " + " | ".join(cells) + " |")
    lines += ["", f"Re-initialisations with re-init on: {reinits(with_reinit)}."]
    return lines


def reinits(r: dict) -> str:
    return ", ".join(f"{name} {t['reinitializations']}" for name, t in r["tracking"].items())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--static", required=True)
    ap.add_argument("--moving", required=True)
    ap.add_argument("--moving-noreinit", required=True)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)
    st, mv, mn = load_report(args.static), load_report(args.moving), load_report(args.moving_noreinit)
    text = "\n".join([
        SECTION, "",
        f"Machine: {machine()}. Segmenter `{st['config']['segmenter']}` + mesh pose initialise the tracks on the first "
        f"frame (with `gt` the tracking is measured, not the segmenter); the trackers then run at "
        f"{st['config']['hz']:g} Hz on depth alone.",
        "",
        f"**Static protocol** (thesis: objects at rest, poses after 1 s and 3 s), {st['images']} images: "
        f"`{evaluate_command(st, args.static)}`. ADD-S AUC (YCB-Video, up to 10 cm) and % ADD-S < 2 cm. Thesis (DBOT "
        "particle tracker after 3 s): AUC 93.6, < 2 cm 96.6; target >= 96 / >= 99 % after 1 s.", "",
        *static_table(st), "",
        f"Re-initialisations: {reinits(st)}.", "",
        f"**Moving protocol** (objects slide and turn, an arm sweeps through the view), {mv['images']} images: "
        f"`{evaluate_command(mv, args.moving)}` and `{evaluate_command(mn, args.moving_noreinit)}`. Lost % = share of "
        "tracks flagged lost at that time.", "",
        *over_time(mv, mn), "",
        f"Pose tables of the moving runs (per class, 1 s and 3 s): `{args.moving}/report.md`, "
        f"`{args.moving_noreinit}/report.md`.",
    ])
    return publish(text, args.write)


if __name__ == "__main__":
    raise SystemExit(main())
