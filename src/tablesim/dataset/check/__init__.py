"""Validate a dataset written by ``tablesim generate`` from its files alone (``tablesim check DIR``).

:func:`check_dataset` reads ``dataset.json``, the COCO files and the BOP tree (never ``records/``, which a user
may delete) and returns every :class:`Problem` it finds; a missing, corrupt or truncated file is a Problem, never
an exception. What it checks:

- **Manifest**: ``dataset.json`` parses, has the keys ``generate`` writes, a config ``GenerateConfig`` accepts;
  every path it lists exists; the counts per split and per class match the COCO and BOP contents.
- **COCO** (each split's file): loads in pycocotools (``coco.load_coco``: unique ids, no dangling references);
  categories are 1..K with the catalog's names; every image's ``file_name`` and ``depth_file`` exist, sit where
  the file plan puts them and decode to (height, width, 3) uint8 / (height, width) uint16; camera and depth scale
  agree with BOP. For every annotation ``annToMask`` equals the BOP ``mask_visib`` PNG of the same object (found
  from the image's split/scene_id/im_id and the annotation's gt_id; with ``--polygons`` the mask with its holes
  filled), ``area`` is that mask's pixel count and ``bbox`` its box, ``category_id`` is a catalog id equal to
  the BOP ``obj_id``, ``T_cam_obj``/``bbox_amodal``/``visib_fract`` agree with BOP, and every visible GT has
  exactly one annotation.
- **BOP**: ``camera.json``, ``models/models_info.json`` and each ``models/obj_*.ply`` load (model boxes and
  diameters agree with models_info). Per scene, ``scene_camera``/``scene_gt``/``scene_gt_info``/
  ``scene_gt_coco`` parse with the expected keys and list exactly the scene's images; every image has rgb and
  depth PNGs of the camera's size; every GT has ``mask`` and ``mask_visib`` PNGs (0/255, the image's size),
  ``mask_visib`` inside ``mask``; ``px_count_*``, ``bbox_*`` and ``visib_fract`` match the masks (and the depth,
  for ``px_count_valid``); poses reproject into their masks (>= 90 % of the model vertices that project inside
  the image land in the amodal mask dilated by 1 px), ``cam_t_m2c`` z lies in the sensor's depth range and
  agrees with the depth image; ``depth_scale`` is positive and sane and depth values are in (0, 10000] mm where
  nonzero; every ``obj_id`` is in models_info; no stray files in ``rgb/ depth/ mask/ mask_visib/``.
- **Content**: under each visible mask the stored depth agrees with the posed model's depth (a point-splat
  z-buffer of the model's surface with cam_K and the pose; the median of stored - model within 30 mm plus the
  config's noise std), and, in hue mode (annotations with ``hue``, on images not marked with another
  ``tablesim_appearance``), the rgb's mean hue is the annotation's (within 20 deg, most pixels coloured): a black,
  grey or swapped rgb and a constant, shifted or swapped depth are found.

Each PNG is decoded once (masks are shared between the COCO and BOP checks of an image). Every check appends to
one :class:`~tablesim.dataset.check.report.Problems` collector; the modules, by topic: ``manifest`` (dataset.json),
``coco`` (the COCO files), ``bop`` (camera, models and scene files of the BOP tree), ``images`` (PNGs, GT masks and
poses), ``content`` (depth against the posed model, hue under the masks), ``scenes`` (the walk over splits,
scenes and images), ``report`` (problems, tallies, the printed report), ``values`` (reading JSON values).
"""


from __future__ import annotations

import argparse
from pathlib import Path

from tablesim.dataset.check.bop import check_camera, check_models
from tablesim.dataset.check.coco import read_coco
from tablesim.dataset.check.images import Models, Sensor
from tablesim.dataset.check.manifest import (
    MANIFEST,
    Plan,
    check_class_counts,
    check_split_counts,
    discover,
    read_manifest,
)
from tablesim.dataset.check.report import Enough, Problem, Problems, Tally, format_problems, print_report
from tablesim.dataset.check.scenes import Reference, check_split
from tablesim.dataset.check.values import few
from tablesim.dataset.files import BOP_DIR, COCO_DIR, dataset_catalog
from tablesim.errors import TablesimError

__all__ = ["Problem", "check_dataset", "format_problems", "main", "run_check"]


def check_dataset(root: str | Path, max_problems: int | None = None) -> list[Problem]:
    """Every problem found in the dataset under ``root`` (at most ``max_problems``); [] when it is sound."""
    problems, _ = _check(Path(root), max_problems)
    return problems.items


def run_check(root: str | Path, max_problems: int | None = None) -> int:
    """``tablesim check``: print each problem, then a closing line; 0 when there are none, else 1."""
    problems, tally = _check(Path(root), max_problems)
    return print_report(root, problems, tally)


def _check(root: Path, max_problems: int | None) -> tuple[Problems, Tally]:
    problems, tally = Problems(root, max_problems), Tally()
    try:
        _check_all(problems, tally)
    except Enough:
        pass
    return problems, tally


def _check_all(problems: Problems, tally: Tally) -> None:
    root = problems.root
    if not root.is_dir():
        found = "a file" if root.exists() else "nothing"
        problems.add(".", f"expected a dataset folder written by 'tablesim generate' (with {MANIFEST}, "
                          f"{COCO_DIR}/ and {BOP_DIR}/), found {found} at {root}")
        return
    if not (root / MANIFEST).is_file() and not (root / COCO_DIR).is_dir() and not (root / BOP_DIR).is_dir():
        entries = sorted(p.name for p in root.iterdir())
        problems.add(MANIFEST, f"expected a dataset written by 'tablesim generate' ({MANIFEST}, {COCO_DIR}/, "
                               f"{BOP_DIR}/), found {'an empty folder' if not entries else few(entries)}")
        return
    catalog = _load_catalog(problems, root)
    sensor = Sensor()
    plan = problems.guarded(MANIFEST, read_manifest, problems, tally, sensor) or discover(root)
    camera, models = None, Models()
    if plan.bop:
        camera = problems.guarded(f"{BOP_DIR}/camera.json", check_camera, problems, sensor)
        problems.guarded(f"{BOP_DIR}/models/models_info.json", check_models, problems, tally, catalog, models)
    if camera is not None:
        camera["focal"] = sensor.focal  # per-image cam_K may scale camera.json's focal lengths by this range
    ref = Reference(catalog, plan, camera, models, sensor.range_mm, sensor.noise)
    for split, n in plan.splits.items():
        coco = _split_coco(problems, tally, catalog, plan, split)
        check_split(problems, tally, ref, split, n, coco)
        if plan.counts is not None:
            problems.guarded(MANIFEST, check_split_counts, problems, tally, plan, split, coco)
    if plan.counts is not None:
        problems.guarded(MANIFEST, check_class_counts, problems, tally, plan, catalog)


def _split_coco(problems: Problems, tally: Tally, catalog, plan: Plan, split: str):
    """The split's COCO file as read by :func:`read_coco` (None when it has none or it did not load)."""
    if split not in plan.coco_files:
        return None
    rel = plan.coco_files[split]
    coco = problems.guarded(rel, read_coco, problems, tally, catalog, split, rel)
    if coco is not None:
        tally.checked["coco_files"] += 1
    else:
        tally.coco_incomplete = True
    return coco


def _load_catalog(problems: Problems, root: Path):
    """The catalog the manifest names (the built-in one when it names none or there is no manifest)."""
    try:
        return dataset_catalog(root)
    except TablesimError as exc:
        problems.add("(tablesim assets)", f"could not load the object catalog, so class names are not checked: {exc}")
    return None


def main(argv: list[str] | None = None) -> int:
    """``python -m tablesim.dataset.check DIR [--max-problems N]``."""
    parser = argparse.ArgumentParser(prog="tablesim check", description="validate a tablesim dataset")
    parser.add_argument("root", help="dataset folder (the --out of tablesim generate)")
    parser.add_argument("--max-problems", type=int, default=None, help="stop after this many problems")
    args = parser.parse_args(argv)
    return run_check(args.root, args.max_problems)
