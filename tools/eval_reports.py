"""Reading `tablesim evaluate` reports back for the docs tools (report_segmenter.py, report_tracking.py)."""

from __future__ import annotations

import json
from pathlib import Path

# EvalConfig field -> evaluate flag; a field at its default value is left out of the command
FLAGS = {"segmenter": "--segmenter", "checkpoint": "--checkpoint", "refine": "--refine", "pose": "--pose",
         "tracker": "--tracker", "track_seconds": "--track-seconds", "motion": "--motion", "noise": "--noise",
         "augment": "--augment", "offsets": "--offset", "seed": "--seed", "limit": "--limit"}


def load_report(folder) -> dict:
    """The report.json of one evaluate run."""
    path = Path(folder) / "report.json"
    if not path.is_file():
        raise SystemExit(f"expected an evaluate report at {path}, found none")
    return json.loads(path.read_text())


def evaluate_command(report: dict, out) -> str:
    """The `tablesim evaluate` command that wrote ``report`` into ``out``, from its stored config."""
    from dataclasses import fields

    from tablesim.eval.harness import EvalConfig

    c = report["config"]
    defaults = {f.name: f.default for f in fields(EvalConfig) if f.name in FLAGS}
    parts = [f".venv/bin/tablesim evaluate --data {c['data']} --split {c['split']}"]
    for name, flag in FLAGS.items():
        value = c.get(name)
        default = defaults.get(name)
        if isinstance(value, list):
            value, default = tuple(value), tuple(default) if default is not None else None
        if value is None or value == default:
            continue
        text = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value) if isinstance(value, tuple) \
            else str(value)
        parts.append(f"{flag}={text}" if text.startswith("-") else f"{flag} {text}")
    if c.get("reinit") is False:
        parts.append("--no-reinit")
    return " ".join(parts) + f" --out {out}"
