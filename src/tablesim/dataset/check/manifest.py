"""Checks of ``dataset.json``: its keys, a config ``tablesim generate`` accepts, the files it lists, and its
counts per split and per class against what the COCO and BOP files hold. Without a usable manifest the
:class:`Plan` of what to check comes from the folder itself."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tablesim.dataset.check.coco import Coco
from tablesim.dataset.check.images import DEFAULT_SENSOR_RANGE_MM, Sensor, decode_once
from tablesim.dataset.check.report import Problems, Tally
from tablesim.dataset.check.values import integer
from tablesim.dataset.files import BOP_DIR, COCO_DIR
from tablesim.dataset.generate import VISIB_BINS, GenerateConfig
from tablesim.errors import TablesimError
from tablesim.io import read_json
from tablesim.presets import load_preset

MANIFEST = "dataset.json"
MANIFEST_KEYS = ("tablesim_version", "config", "seed", "counts", "files")
COUNT_KEYS = ("samples", "per_split", "instances_per_class", "visible_instances_per_class", "visib_fract_histogram")
FILE_KEYS = ("bop_root", "coco", "preview")


@dataclass
class Plan:
    """What the manifest (or, without one, the folder) says should be there."""

    splits: dict[str, int | None]  # split -> number of samples (None: unknown)
    coco_files: dict[str, str]
    bop: bool
    keep_clean_depth: bool = False
    polygons: bool = False
    counts: dict | None = None
    config: dict | None = None


def read_manifest(problems: Problems, tally: Tally, sensor: Sensor) -> Plan | None:
    """The :class:`Plan` of ``dataset.json``, or None when it is missing or not an object; fills ``sensor``
    from its config."""
    root = problems.root
    path = root / MANIFEST
    if not path.is_file():
        problems.add(MANIFEST, "expected the manifest written by 'tablesim generate', found none")
        return None
    m = read_json(path)
    if not isinstance(m, dict):
        problems.add(MANIFEST, f"expected a JSON object, found a {type(m).__name__}")
        return None
    missing = [k for k in MANIFEST_KEYS if k not in m]
    if missing:
        problems.add(MANIFEST, f"expected the keys {list(MANIFEST_KEYS)}, missing {missing}")
    if "tablesim_version" in m and not isinstance(m["tablesim_version"], str):
        problems.add(MANIFEST, f"expected tablesim_version as a string, found {m['tablesim_version']!r}")
    config, counts, files = m.get("config"), m.get("counts"), m.get("files")
    cfg = check_config(problems, sensor, config, m.get("seed"))
    if not isinstance(counts, dict) or any(k not in counts for k in COUNT_KEYS):
        found = sorted(counts) if isinstance(counts, dict) else type(counts).__name__
        problems.add(MANIFEST, f"expected 'counts' with keys {list(COUNT_KEYS)}, found {found}")
        counts = None
    if not isinstance(files, dict) or any(k not in files for k in FILE_KEYS):
        found = sorted(files) if isinstance(files, dict) else type(files).__name__
        problems.add(MANIFEST, f"expected 'files' with keys {list(FILE_KEYS)}, found {found}")
        files = {}
    formats = list(cfg.formats) if cfg is not None else None

    # splits and their sizes: from the config, else from the counts, else from the files
    if cfg is not None:
        splits = {name: len(r) for name, r in cfg.ranges().items()}
    elif counts is not None and isinstance(counts.get("per_split"), dict):
        splits = {str(k): integer(v) for k, v in counts["per_split"].items()}
    else:
        splits = {}
    if counts is not None:
        check_manifest_counts(problems, counts, cfg, splits)
    coco_files = check_files(problems, tally, files, formats, splits)
    bop_root = files.get("bop_root")
    bop = "bop" in formats if formats is not None else bop_root is not None
    return Plan(splits=splits, coco_files={s: r for s, r in coco_files.items() if isinstance(r, str)},
                bop=bop and (root / BOP_DIR).is_dir(),
                keep_clean_depth=bool(cfg.keep_clean_depth) if cfg is not None else False,
                polygons=bool(cfg.polygons) if cfg is not None else False, counts=counts,
                config=config if cfg is not None else None)


def check_files(problems: Problems, tally: Tally, files: dict, formats: list | None, splits: dict) -> dict:
    """The manifest's ``files``: each listed path exists and the formats' files are listed; the COCO files by
    split (adding their splits to ``splits``)."""
    root = problems.root
    coco_files = files.get("coco") if isinstance(files.get("coco"), dict) else {}
    if "coco" in files and not isinstance(files.get("coco"), dict):
        problems.add(MANIFEST, f"expected files.coco to map splits to COCO files, found {files.get('coco')!r}")
    bop_root = files.get("bop_root")
    for split, rel in coco_files.items():
        if not isinstance(rel, str):
            problems.add(MANIFEST, f"expected files.coco.{split} to be a path, found {rel!r}")
        elif not (root / rel).is_file():
            problems.add(MANIFEST, f"lists the COCO file {rel} for split {split!r}, which does not exist")
        splits.setdefault(split, None)
    if bop_root is not None:
        if bop_root != BOP_DIR:
            problems.add(MANIFEST, f"expected files.bop_root {BOP_DIR!r} (the file plan's), found {bop_root!r}")
        elif not (root / BOP_DIR).is_dir():
            problems.add(MANIFEST, f"lists the BOP root {BOP_DIR}/, which does not exist")
    preview = files.get("preview")
    if preview is not None:
        if not isinstance(preview, str) or not (root / preview).is_file():
            problems.add(MANIFEST, f"lists the preview {preview!r}, which does not exist")
        else:
            decode_once(problems, tally, preview, "rgb")
    if formats is not None:
        want_coco = {s for s, n in splits.items() if n} if "coco" in formats else set()
        if set(coco_files) != want_coco:
            problems.add(MANIFEST, f"expected COCO files for the splits {sorted(want_coco)} (formats {formats}), "
                                   f"found {sorted(coco_files)}")
        if ("bop" in formats) != (bop_root is not None):
            problems.add(MANIFEST, f"expected files.bop_root {'set' if 'bop' in formats else 'null'} with formats "
                                   f"{formats}, found {bop_root!r}")
    return coco_files


def check_config(problems: Problems, sensor: Sensor, config, seed) -> GenerateConfig | None:
    """The manifest's ``config`` as a GenerateConfig (None when rejected); its preset's depth range and
    intrinsics go into ``sensor``."""
    if not isinstance(config, dict):
        problems.add(MANIFEST, f"expected 'config' to be the generation config (an object), found {config!r}")
        return None
    try:
        cfg = GenerateConfig.from_dict(config)
    except (TablesimError, TypeError, ValueError) as exc:
        problems.add(MANIFEST, f"expected a config 'tablesim generate' accepts, found one it rejects: {exc}")
        return None
    if seed != cfg.seed:
        problems.add(MANIFEST, f"expected 'seed' to equal config.seed {cfg.seed}, found {seed!r}")
    sensor.noise = cfg.noise
    try:

        preset = load_preset(cfg.preset, camera=dict(cfg.camera))
        near, far = preset.camera.near, preset.camera.far
        sensor.range_mm = (near * 1000.0, far * 1000.0)
        sensor.intrinsics = preset.intrinsics()
        jitter = preset.randomize.camera if preset.randomize is not None else None
        sensor.focal = jitter.focal if jitter is not None else None
    except Exception as exc:  # a preset that moved or changed: the dataset's own files are still checked
        problems.add(MANIFEST, f"expected config.preset {cfg.preset!r} with config.camera {cfg.camera!r} to load, "
                               f"found an error ({type(exc).__name__}: {exc}); the sensor range is taken as "
                               f"{DEFAULT_SENSOR_RANGE_MM[0]:.0f}..{DEFAULT_SENSOR_RANGE_MM[1]:.0f} mm")
    return cfg


def check_manifest_counts(problems: Problems, counts: dict, cfg, splits: dict) -> None:
    """counts.samples and counts.per_split against each other and the config."""
    samples, per_split = counts.get("samples"), counts.get("per_split")
    if not isinstance(per_split, dict) or any(integer(v) is None for v in per_split.values()):
        problems.add(MANIFEST, f"expected counts.per_split to map splits to sample counts, found {per_split!r}")
        return
    if integer(samples) is None or sum(per_split.values()) != samples:
        problems.add(MANIFEST, f"expected counts.samples to be the sum of counts.per_split "
                               f"({sum(per_split.values())}), found {samples!r}")
    if cfg is not None:
        if samples != cfg.num:
            problems.add(MANIFEST, f"expected counts.samples to equal config.num {cfg.num}, found {samples!r}")
        want = {s: n for s, n in splits.items() if n}
        if {str(k): v for k, v in per_split.items()} != want:
            problems.add(MANIFEST, f"expected counts.per_split {want} (config.split {cfg.split!r}), found "
                                   f"{per_split}")


def discover(root) -> Plan:
    """No usable manifest: check what the folder holds."""
    coco_files = {p.stem: f"{COCO_DIR}/{p.name}" for p in sorted((root / COCO_DIR).glob("*.json"))}
    bop_root = root / BOP_DIR
    splits: dict[str, int | None] = dict.fromkeys(coco_files)
    if bop_root.is_dir():
        for d in sorted(bop_root.iterdir()):
            if d.is_dir() and d.name != "models":
                splits.setdefault(d.name, None)
    bop = any(bop_root.glob("*/*/scene_gt.json")) or (bop_root / "camera.json").is_file()
    return Plan(splits=splits, coco_files=coco_files, bop=bop)


def check_split_counts(problems: Problems, tally: Tally, plan: Plan, split: str, coco: Coco | None) -> None:
    """counts.per_split of ``split`` against its COCO file and its BOP scene_gt.json files."""
    per_split = plan.counts.get("per_split")
    if not isinstance(per_split, dict):
        return
    want = integer(per_split.get(split, 0))
    if coco is not None and coco.n_images != want:
        problems.add(MANIFEST, f"counts.per_split.{split} is {want}, but {coco.rel} has {coco.n_images} images")
    if plan.bop and split not in tally.bop_incomplete:
        have = tally.bop_images[split]
        if have != want:
            problems.add(MANIFEST, f"counts.per_split.{split} is {want}, but the BOP scene_gt.json files of "
                                   f"{BOP_DIR}/{split} list {have} images")


def check_class_counts(problems: Problems, tally: Tally, plan: Plan, catalog) -> None:
    """The per-class counts and the visib_fract histogram against the COCO annotations and BOP ground truth."""
    counts = plan.counts
    if catalog is None:
        return
    name = {c.category_id: c.name for c in catalog}
    if plan.coco_files and not tally.coco_incomplete:
        have = dict(sorted((name.get(k, str(k)), v) for k, v in tally.coco_visible.items()))
        if counts.get("visible_instances_per_class") != have:
            problems.add(MANIFEST, f"counts.visible_instances_per_class is "
                                   f"{counts.get('visible_instances_per_class')}, but the COCO files hold {have} "
                                   f"annotations")
    if plan.bop and not tally.bop_incomplete:
        for key, held in (("instances_per_class", tally.instances), ("visible_instances_per_class", tally.visible)):
            have = {name.get(k, str(k)): v for k, v in sorted(held.items())}
            want = counts.get(key)
            if want != have:
                problems.add(MANIFEST, f"counts.{key} is {want}, but the BOP ground truth holds {have}")
        hist, _ = np.histogram(tally.visib, bins=VISIB_BINS)
        have = {f"{lo:.1f}-{min(hi, 1.0):.1f}": int(n) for lo, hi, n in zip(VISIB_BINS[:-1], VISIB_BINS[1:], hist)}
        if counts.get("visib_fract_histogram") != have:
            problems.add(MANIFEST, f"counts.visib_fract_histogram is {counts.get('visib_fract_histogram')}, but "
                                   f"scene_gt_info.json visib_fract values give {have}")
