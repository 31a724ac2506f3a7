"""Validate a dataset written by ``tablesim generate`` from its files alone (``tablesim check DIR``).

:func:`check_dataset` reads ``dataset.json``, the COCO files and the BOP tree (never ``records/``, which a user
may delete) and returns every :class:`Problem` it finds; a missing, corrupt or truncated file is a Problem, never
an exception. What it checks:

- **Manifest**: ``dataset.json`` parses, has the keys ``generate`` writes, a config ``GenerateConfig`` accepts;
  every path it lists exists; the counts per split and per class match the COCO and BOP contents.
- **COCO** (each split's file): loads in pycocotools (``coco.load_coco``: unique ids, no dangling references);
  categories are 1..K with the catalog's names; every image's ``file_name`` and ``depth_file`` exist, sit where
  the layout puts them and decode to (height, width, 3) uint8 / (height, width) uint16; camera and depth scale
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

Each PNG is decoded once (masks are shared between the COCO and BOP checks of an image).
"""

from __future__ import annotations

import os
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tablesim.dataset.layout import BOP_DIR, COCO_DIR, IMAGES_PER_SCENE, SamplePaths
from tablesim.errors import DatasetError, TablesimError
from tablesim.geometry import mask_bbox
from tablesim.io import read_json, read_png

MANIFEST = "dataset.json"
MANIFEST_KEYS = ("tablesim_version", "config", "seed", "counts", "files")
COUNT_KEYS = ("samples", "per_split", "instances_per_class", "visible_instances_per_class", "visib_fract_histogram")
FILE_KEYS = ("bop_root", "coco", "preview")
CAMERA_KEYS = ("cx", "cy", "depth_scale", "fx", "fy", "height", "width")
SCENE_CAMERA_KEYS = ("cam_K", "cam_R_w2c", "cam_t_w2c", "depth_scale")
MODEL_INFO_KEYS = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")
COCO_IMAGE_KEYS = ("id", "file_name", "width", "height", "depth_file", "depth_scale", "cam_K", "T_world_cam",
                   "split", "scene_id", "im_id")
SCENE_FILES = ("scene_camera.json", "scene_gt.json", "scene_gt_info.json", "scene_gt_coco.json")
IMAGE_DIRS = ("rgb", "depth", "mask", "mask_visib")
NO_BBOX = [-1, -1, -1, -1]

REPROJECTION_VERTICES = 500  # deterministic subset of each model's vertices
REPROJECTION_MIN_FRACTION = 0.9  # of the vertices projected inside the image, this many must hit the mask
REPROJECTION_MIN_VERTICES = 5  # fewer projected vertices inside the image: too few to judge
MAX_DEPTH_MM = 10000.0
DEPTH_SCALE_RANGE = (1e-3, 100.0)  # mm per PNG unit that is plausible (BOP uses 0.1 .. 1)
MIN_VALID_DEPTH_FRACTION = 0.2  # a tabletop view with less valid depth is broken
DEFAULT_SENSOR_RANGE_MM = (400.0, 7000.0)  # DESIGN.md's default; the preset's range when it loads
DEPTH_RANGE_SLACK = (0.1, 100.0)  # tolerance on the sensor range: 10 % + 100 mm (noise is added after the cut)
DEPTH_POSE_MIN_PIXELS = 50  # visible pixels with depth needed to compare the pose's z with the depth
TOL_POSE_R = 1e-6
TOL_POSE_T_MM = 1e-3
TOL_K = 1e-6
TOL_MODEL_MM = 1e-2
TOL_FRACTION = 1e-6


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset: the file it concerns (relative to the dataset root) and what is wrong."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def format_problems(problems) -> str:
    """One problem per line, ``path: message``."""
    return "\n".join(str(p) for p in problems)


def check_dataset(root: str | Path, max_problems: int | None = None) -> list[Problem]:
    """Every problem found in the dataset under ``root`` (at most ``max_problems``); [] when it is sound."""
    return _Checker(Path(root), max_problems).run()


def run_check(root: str | Path, max_problems: int | None = None) -> int:
    """``tablesim check``: print each problem, then a closing line; 0 when there are none, else 1."""
    checker = _Checker(Path(root), max_problems)
    problems = checker.run()
    for p in problems:
        print(p)
    if problems:
        more = " (stopped at --max-problems)" if checker.stopped else ""
        print(f"{len(problems)} problem{'s' if len(problems) != 1 else ''} in {root}{more}")
        return 1
    s = checker.stats
    print(f"ok: {root} ({s['samples']} samples, {s['annotations']} annotations, checked {s['files']} files: "
          f"{s['masks']} masks, {s['poses']} poses reprojected, {s['coco_files']} COCO files, "
          f"{s['scenes']} BOP scenes)")
    return 0


# ------------------------------------------------------------------------------------------------ helpers


class _Enough(BaseException):
    """Raised when max_problems is reached (a BaseException, so no ``except Exception`` swallows it)."""


def _num(v) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        return None
    return float(v)


def _int(v) -> int | None:
    x = _num(v)
    return int(x) if x is not None and x == int(x) else None


def _array(v, n: int) -> np.ndarray | None:
    """``v`` (any nesting) as n finite float64 numbers, or None."""
    try:
        a = np.asarray(v, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        return None
    return a if a.size == n and np.isfinite(a).all() else None


def _box(v) -> list[int] | None:
    a = _array(v, 4)
    return [int(x) for x in a] if a is not None and (a == np.round(a)).all() else None


def _mask_box(mask: np.ndarray) -> list[int]:
    return list(mask_bbox(mask)) if mask.any() else list(NO_BBOX)


def _is_rotation(R: np.ndarray, tol: float = 1e-4) -> bool:
    return bool(np.allclose(R @ R.T, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol)


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    from scipy.ndimage import binary_fill_holes

    return binary_fill_holes(mask)


def _segmentation_mask(segm, h: int, w: int) -> np.ndarray:
    """What ``COCO.annToMask`` gives for ``segm`` on an (h, w) image (for files pycocotools did not load)."""
    from pycocotools import mask as mask_utils

    if isinstance(segm, list):
        rle = mask_utils.merge(mask_utils.frPyObjects(segm, h, w))
    elif isinstance(segm.get("counts"), list):
        rle = mask_utils.frPyObjects(segm, h, w)
    else:
        rle = segm
    return mask_utils.decode(rle)


def _differs(have, want, where: str = "", tol: float = TOL_MODEL_MM) -> str | None:
    """The first key path where two JSON values differ (numbers within ``tol``), or None."""
    if isinstance(want, dict):
        if not isinstance(have, dict) or set(have) != set(want):
            return where or "the top level"
        for k in sorted(want):
            d = _differs(have[k], want[k], f"{where}.{k}" if where else k, tol)
            if d:
                return d
        return None
    if isinstance(want, list):
        if not isinstance(have, list) or len(have) != len(want):
            return where or "the top level"
        for i, (h, w) in enumerate(zip(have, want)):
            d = _differs(h, w, f"{where}[{i}]", tol)
            if d:
                return d
        return None
    if _num(want) is not None:
        return None if _num(have) is not None and abs(have - want) <= tol else where
    return None if have == want else where


def _few(items, n: int = 5) -> str:
    items = list(items)
    text = ", ".join(map(str, items[:n]))
    return text + (f", ... ({len(items)} in all)" if len(items) > n else "")


@dataclass
class _Model:
    pts: np.ndarray  # (<= REPROJECTION_VERTICES, 3) mm, model frame
    radius: float  # mm, largest vertex distance from the model origin


@dataclass
class _Coco:
    rel: str
    coco: object | None  # pycocotools COCO when it loaded
    images: dict[tuple[int, int], dict] = field(default_factory=dict)  # (scene_id, im_id) -> image
    anns: dict[int, list[dict]] = field(default_factory=lambda: defaultdict(list))  # image id -> annotations
    n_images: int = 0
    per_category: Counter = field(default_factory=Counter)


@dataclass
class _Plan:
    """What the manifest (or, without one, the folder) says should be there."""

    splits: dict[str, int | None]  # split -> number of samples (None: unknown)
    coco_files: dict[str, str]
    bop: bool
    keep_clean_depth: bool = False
    polygons: bool = False
    counts: dict | None = None
    config: dict | None = None


# ------------------------------------------------------------------------------------------------ checker


class _Checker:
    def __init__(self, root: Path, max_problems: int | None):
        self.root = root
        self.max_problems = max_problems
        self.problems: list[Problem] = []
        self.stopped = False
        self.stats: Counter = Counter()
        self.catalog = None
        self.camera: dict | None = None
        self.models_info: dict[int, dict] | None = None
        self.models: dict[int, _Model | None] = {}
        self.sensor_mm = DEFAULT_SENSOR_RANGE_MM
        self.config_intrinsics = None  # the camera the manifest's config asks for
        self.plan: _Plan | None = None
        # what the files hold, for the manifest's counts
        self.tally = {"bop_images": Counter(), "instances": Counter(), "visible": Counter(), "visib": [],
                      "coco_visible": Counter()}
        self.bop_incomplete: set[str] = set()  # splits whose BOP files did not all load: their counts are unknown
        self.coco_incomplete = False

    # ---- reporting

    def add(self, path, message: str) -> None:
        self.problems.append(Problem(self.rel(path), message))
        if self.max_problems is not None and len(self.problems) >= self.max_problems:
            self.stopped = True
            raise _Enough

    def rel(self, path) -> str:
        p = Path(path)
        if p.is_absolute():
            try:
                return p.relative_to(self.root).as_posix()
            except ValueError:
                return p.as_posix()
        return p.as_posix()

    def fail(self, path, exc: Exception) -> None:
        rel = self.rel(path)
        msg = str(exc).replace(str(self.root / rel), rel)
        for prefix in (f"{rel}: ",):
            if msg.startswith(prefix):
                msg = msg[len(prefix):]
        msg = msg.replace(f" at {rel},", ",").replace(f" at {rel}", "")
        self.add(rel, msg)

    def guarded(self, path, fn, *args):
        """``fn(*args)``; a DatasetError or any unexpected error becomes a Problem about ``path`` (-> None)."""
        try:
            return fn(*args)
        except DatasetError as exc:
            self.fail(path, exc)
        except Exception as exc:  # malformed content the specific checks did not foresee: still a Problem
            self.add(path, f"expected content in tablesim's format, found something the checker could not read "
                           f"({type(exc).__name__}: {exc})")
        return None

    # ---- top level

    def run(self) -> list[Problem]:
        try:
            self._run()
        except _Enough:
            pass
        return self.problems

    def _run(self) -> None:
        root = self.root
        if not root.is_dir():
            found = "a file" if root.exists() else "nothing"
            self.add(".", f"expected a dataset folder written by 'tablesim generate' (with {MANIFEST}, "
                          f"{COCO_DIR}/ and {BOP_DIR}/), found {found} at {root}")
            return
        if not (root / MANIFEST).is_file() and not (root / COCO_DIR).is_dir() and not (root / BOP_DIR).is_dir():
            entries = sorted(p.name for p in root.iterdir())
            self.add(MANIFEST, f"expected a dataset written by 'tablesim generate' ({MANIFEST}, {COCO_DIR}/, "
                               f"{BOP_DIR}/), found {'an empty folder' if not entries else _few(entries)}")
            return
        self._load_catalog()
        plan = self.plan = self.guarded(MANIFEST, self._manifest) or self._discover()
        if plan.bop:
            self.guarded(f"{BOP_DIR}/camera.json", self._camera)
            self.guarded(f"{BOP_DIR}/models/models_info.json", self._models)
        for split, n in plan.splits.items():
            coco = None
            if split in plan.coco_files:
                coco = self.guarded(plan.coco_files[split], self._load_coco, split, plan.coco_files[split])
                if coco is not None:
                    self.stats["coco_files"] += 1
                else:
                    self.coco_incomplete = True
            self._check_split(split, n, coco)
            if plan.counts is not None:
                self.guarded(MANIFEST, self._split_counts, split, coco)
        if plan.counts is not None:
            self.guarded(MANIFEST, self._class_counts)

    def _load_catalog(self) -> None:
        from tablesim.catalog import load_catalog

        try:
            self.catalog = load_catalog()
        except TablesimError as exc:
            self.add("(tablesim assets)", f"could not load the object catalog, so class names are not checked: {exc}")

    # ---- manifest

    def _manifest(self) -> _Plan | None:
        path = self.root / MANIFEST
        if not path.is_file():
            self.add(MANIFEST, "expected the manifest written by 'tablesim generate', found none")
            return None
        m = read_json(path)
        if not isinstance(m, dict):
            self.add(MANIFEST, f"expected a JSON object, found a {type(m).__name__}")
            return None
        missing = [k for k in MANIFEST_KEYS if k not in m]
        if missing:
            self.add(MANIFEST, f"expected the keys {list(MANIFEST_KEYS)}, missing {missing}")
        if "tablesim_version" in m and not isinstance(m["tablesim_version"], str):
            self.add(MANIFEST, f"expected tablesim_version as a string, found {m['tablesim_version']!r}")
        config, counts, files = m.get("config"), m.get("counts"), m.get("files")
        cfg = self._config(config, m.get("seed"))
        if not isinstance(counts, dict) or any(k not in counts for k in COUNT_KEYS):
            found = sorted(counts) if isinstance(counts, dict) else type(counts).__name__
            self.add(MANIFEST, f"expected 'counts' with keys {list(COUNT_KEYS)}, found {found}")
            counts = None
        if not isinstance(files, dict) or any(k not in files for k in FILE_KEYS):
            found = sorted(files) if isinstance(files, dict) else type(files).__name__
            self.add(MANIFEST, f"expected 'files' with keys {list(FILE_KEYS)}, found {found}")
            files = {}
        formats = list(cfg.formats) if cfg is not None else None

        # splits and their sizes: from the config, else from the counts, else from the files
        if cfg is not None:
            splits = {name: len(r) for name, r in cfg.ranges().items()}
        elif counts is not None and isinstance(counts.get("per_split"), dict):
            splits = {str(k): _int(v) for k, v in counts["per_split"].items()}
        else:
            splits = {}
        if counts is not None:
            self._manifest_counts(counts, cfg, splits)

        coco_files = files.get("coco") if isinstance(files.get("coco"), dict) else {}
        if "coco" in files and not isinstance(files.get("coco"), dict):
            self.add(MANIFEST, f"expected files.coco to map splits to COCO files, found {files.get('coco')!r}")
        bop_root = files.get("bop_root")
        for split, rel in coco_files.items():
            if not isinstance(rel, str):
                self.add(MANIFEST, f"expected files.coco.{split} to be a path, found {rel!r}")
            elif not (self.root / rel).is_file():
                self.add(MANIFEST, f"lists the COCO file {rel} for split {split!r}, which does not exist")
            splits.setdefault(split, None)
        if bop_root is not None:
            if bop_root != BOP_DIR:
                self.add(MANIFEST, f"expected files.bop_root {BOP_DIR!r} (the layout's), found {bop_root!r}")
            elif not (self.root / BOP_DIR).is_dir():
                self.add(MANIFEST, f"lists the BOP root {BOP_DIR}/, which does not exist")
        preview = files.get("preview")
        if preview is not None:
            if not isinstance(preview, str) or not (self.root / preview).is_file():
                self.add(MANIFEST, f"lists the preview {preview!r}, which does not exist")
            else:
                self._decode_once(preview, "rgb")
        if formats is not None:
            want_coco = {s for s, n in splits.items() if n} if "coco" in formats else set()
            if set(coco_files) != want_coco:
                self.add(MANIFEST, f"expected COCO files for the splits {sorted(want_coco)} (formats {formats}), "
                                   f"found {sorted(coco_files)}")
            if ("bop" in formats) != (bop_root is not None):
                self.add(MANIFEST, f"expected files.bop_root {'set' if 'bop' in formats else 'null'} with formats "
                                   f"{formats}, found {bop_root!r}")
        bop = "bop" in formats if formats is not None else bop_root is not None
        return _Plan(splits=splits, coco_files={s: r for s, r in coco_files.items() if isinstance(r, str)},
                     bop=bop and (self.root / BOP_DIR).is_dir(),
                     keep_clean_depth=bool(cfg.keep_clean_depth) if cfg is not None else False,
                     polygons=bool(cfg.polygons) if cfg is not None else False, counts=counts,
                     config=config if cfg is not None else None)

    def _config(self, config, seed):
        from tablesim.dataset.generate import GenerateConfig

        if not isinstance(config, dict):
            self.add(MANIFEST, f"expected 'config' to be the generation config (an object), found {config!r}")
            return None
        try:
            cfg = GenerateConfig.from_dict(config)
        except (TablesimError, TypeError, ValueError) as exc:
            self.add(MANIFEST, f"expected a config 'tablesim generate' accepts, found one it rejects: {exc}")
            return None
        if seed != cfg.seed:
            self.add(MANIFEST, f"expected 'seed' to equal config.seed {cfg.seed}, found {seed!r}")
        try:
            from tablesim.presets import load_preset

            preset = load_preset(cfg.preset, camera=dict(cfg.camera))
            near, far = preset.camera.near, preset.camera.far
            self.sensor_mm = (near * 1000.0, far * 1000.0)
            self.config_intrinsics = preset.intrinsics()
        except Exception as exc:  # a preset that moved or changed: the dataset's own files are still checked
            self.add(MANIFEST, f"expected config.preset {cfg.preset!r} with config.camera {cfg.camera!r} to load, "
                               f"found an error ({type(exc).__name__}: {exc}); the sensor range is taken as "
                               f"{DEFAULT_SENSOR_RANGE_MM[0]:.0f}..{DEFAULT_SENSOR_RANGE_MM[1]:.0f} mm")
        return cfg

    def _manifest_counts(self, counts: dict, cfg, splits: dict) -> None:
        samples, per_split = counts.get("samples"), counts.get("per_split")
        if not isinstance(per_split, dict) or any(_int(v) is None for v in per_split.values()):
            self.add(MANIFEST, f"expected counts.per_split to map splits to sample counts, found {per_split!r}")
            return
        if _int(samples) is None or sum(per_split.values()) != samples:
            self.add(MANIFEST, f"expected counts.samples to be the sum of counts.per_split "
                               f"({sum(per_split.values())}), found {samples!r}")
        if cfg is not None:
            if samples != cfg.num:
                self.add(MANIFEST, f"expected counts.samples to equal config.num {cfg.num}, found {samples!r}")
            want = {s: n for s, n in splits.items() if n}
            if {str(k): v for k, v in per_split.items()} != want:
                self.add(MANIFEST, f"expected counts.per_split {want} (config.split {cfg.split!r}), found {per_split}")

    def _discover(self) -> _Plan:
        """No usable manifest: check what the folder holds."""
        coco_files = {p.stem: f"{COCO_DIR}/{p.name}" for p in sorted((self.root / COCO_DIR).glob("*.json"))}
        bop_root = self.root / BOP_DIR
        splits: dict[str, int | None] = dict.fromkeys(coco_files)
        if bop_root.is_dir():
            for d in sorted(bop_root.iterdir()):
                if d.is_dir() and d.name != "models":
                    splits.setdefault(d.name, None)
        bop = any(bop_root.glob("*/*/scene_gt.json")) or (bop_root / "camera.json").is_file()
        return _Plan(splits=splits, coco_files=coco_files, bop=bop)

    # ---- counts against the manifest

    def _split_counts(self, split: str, coco: _Coco | None) -> None:
        per_split = self.plan.counts.get("per_split")
        if not isinstance(per_split, dict):
            return
        want = _int(per_split.get(split, 0))
        if coco is not None and coco.n_images != want:
            self.add(MANIFEST, f"counts.per_split.{split} is {want}, but {coco.rel} has {coco.n_images} images")
        if self.plan.bop and split not in self.bop_incomplete:
            have = self.tally["bop_images"][split]
            if have != want:
                self.add(MANIFEST, f"counts.per_split.{split} is {want}, but the BOP scene_gt.json files of "
                                   f"{BOP_DIR}/{split} list {have} images")

    def _class_counts(self) -> None:
        counts = self.plan.counts
        if self.catalog is None:
            return
        name = {c.category_id: c.name for c in self.catalog}
        if self.plan.coco_files and not self.coco_incomplete:
            have = dict(sorted((name.get(k, str(k)), v) for k, v in self.tally["coco_visible"].items()))
            if counts.get("visible_instances_per_class") != have:
                self.add(MANIFEST, f"counts.visible_instances_per_class is {counts.get('visible_instances_per_class')}"
                                   f", but the COCO files hold {have} annotations")
        if self.plan.bop and not self.bop_incomplete:
            for key, tally in (("instances_per_class", "instances"), ("visible_instances_per_class", "visible")):
                have = {name.get(k, str(k)): v for k, v in sorted(self.tally[tally].items())}
                want = counts.get(key)
                if want != have:
                    self.add(MANIFEST, f"counts.{key} is {want}, but the BOP ground truth holds {have}")
            from tablesim.dataset.generate import VISIB_BINS

            hist, _ = np.histogram(self.tally["visib"], bins=VISIB_BINS)
            have = {f"{lo:.1f}-{min(hi, 1.0):.1f}": int(n) for lo, hi, n in zip(VISIB_BINS[:-1], VISIB_BINS[1:], hist)}
            if counts.get("visib_fract_histogram") != have:
                self.add(MANIFEST, f"counts.visib_fract_histogram is {counts.get('visib_fract_histogram')}, but "
                                   f"scene_gt_info.json visib_fract values give {have}")

    # ---- BOP models and camera

    def _camera(self) -> None:
        rel = f"{BOP_DIR}/camera.json"
        cam = read_json(self.root / rel)
        if not isinstance(cam, dict) or any(_num(cam.get(k)) is None for k in CAMERA_KEYS):
            self.add(rel, f"expected numbers {list(CAMERA_KEYS)}, found {cam!r}")
            return
        if _int(cam["width"]) is None or _int(cam["height"]) is None or cam["width"] < 1 or cam["height"] < 1:
            self.add(rel, f"expected a positive integer width and height, found {cam['width']!r}, {cam['height']!r}")
            return
        self._depth_scale_ok(rel, cam["depth_scale"], "depth_scale")
        intr = self.config_intrinsics
        if intr is not None:
            want = {"width": intr.width, "height": intr.height, "fx": intr.fx, "fy": intr.fy, "cx": intr.cx,
                    "cy": intr.cy}
            bad = {k: cam[k] for k, v in want.items() if abs(cam[k] - v) > TOL_K}
            if bad:
                self.add(rel, f"expected the camera of the manifest's config {want}, found {bad}")
        self.camera = {**cam, "K": np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]]),
                       "shape": (int(cam["height"]), int(cam["width"]))}

    def _models(self) -> None:
        from tablesim.dataset.bop import load_json, load_ply

        rel = f"{BOP_DIR}/models/models_info.json"
        info = load_json(self.root / rel, keys_to_int=True)
        if not isinstance(info, dict) or not all(isinstance(k, int) for k in info):
            self.add(rel, f"expected an object keyed by obj_id, found {type(info).__name__}")
            return
        self.models_info = info
        if self.catalog is not None and sorted(info) != sorted(self.catalog.category_ids):
            self.add(rel, f"expected the obj_ids of the catalog {list(self.catalog.category_ids)}, "
                          f"found {sorted(info)}")
        if self.catalog is not None:
            from tablesim.dataset.bop import models_info

            try:
                want = {int(k): v for k, v in models_info(self.catalog).items()}
            except TablesimError:
                want = {}
            for obj_id in sorted(set(want) & set(info)):
                diff = _differs(info[obj_id], want[obj_id])
                if diff:
                    self.add(rel, f"expected the entry of obj_id {obj_id} to equal the catalog's model info, found "
                                  f"a difference at {diff}")
        listed = set()
        for obj_id, entry in sorted(info.items()):
            ply_rel = f"{BOP_DIR}/models/obj_{obj_id:06d}.ply"
            listed.add(Path(ply_rel).name)
            if not isinstance(entry, dict) or any(_num(entry.get(k)) is None for k in MODEL_INFO_KEYS):
                self.add(rel, f"expected numbers {list(MODEL_INFO_KEYS)} for obj_id {obj_id}, found {entry!r}")
                entry = None
            else:
                self._symmetries(rel, obj_id, entry)
            model = self.guarded(ply_rel, load_ply, self.root / ply_rel)
            self.models[obj_id] = None
            if model is None:
                continue
            self.stats["files"] += 1
            pts = model["pts"]
            if len(pts) == 0 or not np.isfinite(pts).all():
                self.add(ply_rel, f"expected finite vertices, found {len(pts)} vertices with non-finite values")
                continue
            if entry is not None:
                self._model_info(ply_rel, obj_id, pts, entry)
            idx = np.unique(np.linspace(0, len(pts) - 1, min(len(pts), REPROJECTION_VERTICES)).round().astype(int))
            self.models[obj_id] = _Model(pts[idx], float(np.linalg.norm(pts, axis=1).max()))
        stray = sorted(p.name for p in (self.root / BOP_DIR / "models").glob("*.ply") if p.name not in listed)
        if stray:
            self.add(rel, f"does not list the models {_few(stray)}")

    def _symmetries(self, rel: str, obj_id: int, entry: dict) -> None:
        disc = entry.get("symmetries_discrete", [])
        for S in disc if isinstance(disc, list) else [disc]:
            a = _array(S, 16)
            if a is None or not _is_rotation(a.reshape(4, 4)[:3, :3]):
                self.add(rel, f"expected symmetries_discrete of obj_id {obj_id} as 4x4 rigid transforms, found {S!r}")
                return
        cont = entry.get("symmetries_continuous", [])
        for c in cont if isinstance(cont, list) else [cont]:
            if not isinstance(c, dict) or _array(c.get("axis"), 3) is None or _array(c.get("offset"), 3) is None:
                self.add(rel, f"expected symmetries_continuous of obj_id {obj_id} as {{axis, offset}}, found {c!r}")
                return

    def _model_info(self, ply_rel: str, obj_id: int, pts: np.ndarray, entry: dict) -> None:
        lo, size = pts.min(0), pts.max(0) - pts.min(0)
        want = np.array([entry[k] for k in ("min_x", "min_y", "min_z")] + [entry[k] for k in ("size_x", "size_y",
                                                                                                "size_z")])
        have = np.concatenate([lo, size])
        if not np.allclose(have, want, atol=TOL_MODEL_MM):
            self.add(ply_rel, f"expected the box of models_info.json obj_id {obj_id} (min, size in mm) "
                              f"{np.round(want, 3).tolist()}, found {np.round(have, 3).tolist()} (wrong units?)")
            return
        from scipy.spatial import ConvexHull
        from scipy.spatial.distance import pdist

        try:
            hull = pts[ConvexHull(pts).vertices] if len(pts) > 4 else pts
        except Exception:  # degenerate (flat) model: use every vertex
            hull = pts
        diameter = float(pdist(hull).max()) if len(hull) > 1 else 0.0
        if abs(diameter - entry["diameter"]) > TOL_MODEL_MM:
            self.add(ply_rel, f"expected the diameter of models_info.json obj_id {obj_id}, {entry['diameter']:.3f} "
                              f"mm, found {diameter:.3f} mm")

    def _depth_scale_ok(self, rel: str, value, where: str) -> bool:
        x = _num(value)
        if x is None or not DEPTH_SCALE_RANGE[0] <= x <= DEPTH_SCALE_RANGE[1]:
            self.add(rel, f"expected {where} > 0 in mm per depth PNG unit (sane: {DEPTH_SCALE_RANGE[0]} .. "
                          f"{DEPTH_SCALE_RANGE[1]}), found {value!r}")
            return False
        return True

    # ---- COCO

    def _load_coco(self, split: str, rel: str) -> _Coco | None:
        from tablesim.dataset.coco import load_coco

        path = self.root / rel
        coco = None
        try:
            coco = load_coco(path)
            data = coco.dataset
        except DatasetError as exc:
            self.fail(rel, exc)
            try:
                data = read_json(path)  # checks of what is there go on without pycocotools
            except DatasetError:
                return None
            if not isinstance(data, dict) or not all(isinstance(data.get(k), list) for k in
                                                     ("images", "annotations", "categories")):
                return None
        out = _Coco(rel, coco)
        self._categories(rel, data["categories"])
        seen_img, seen_ann = set(), set()
        for k, img in enumerate(data["images"]):
            if not isinstance(img, dict) or any(key not in img for key in COCO_IMAGE_KEYS):
                found = sorted(img) if isinstance(img, dict) else type(img).__name__
                self.add(rel, f"expected images[{k}] to have keys {list(COCO_IMAGE_KEYS)}, found {found}")
                continue
            if isinstance(img["id"], bool) or not isinstance(img["id"], int) or img["id"] < 1:
                self.add(rel, f"expected images[{k}] to have an integer id >= 1, found {img['id']!r}")
                continue
            if img["id"] in seen_img:
                self.add(rel, f"expected unique image ids, found id {img['id']!r} twice")
                continue
            seen_img.add(img["id"])
            out.n_images += 1
            if img["split"] != split:
                self.add(rel, f"image {img['id']}: expected split {split!r}, found {img['split']!r}")
            key = (_int(img["scene_id"]), _int(img["im_id"]))
            if None in key or _int(img["width"]) is None or _int(img["height"]) is None:
                self.add(rel, f"image {img['id']}: expected integer scene_id, im_id, width and height, found "
                              f"{img['scene_id']!r}, {img['im_id']!r}, {img['width']!r}, {img['height']!r}")
                continue
            if key in out.images:
                self.add(rel, f"image {img['id']}: expected one image per BOP scene/im_id, found scene {key[0]} "
                              f"image {key[1]} also as image {out.images[key]['id']}")
                continue
            out.images[key] = img
        for k, ann in enumerate(data["annotations"]):
            if not isinstance(ann, dict) or "id" not in ann or "image_id" not in ann:
                self.add(rel, f"expected annotations[{k}] to have an id and an image_id, found {ann!r:.200}")
                continue
            if isinstance(ann["id"], bool) or not isinstance(ann["id"], int) or ann["id"] < 1:
                self.add(rel, f"expected annotations[{k}] to have an integer id >= 1, found {ann['id']!r}")
                continue
            if ann["id"] in seen_ann:
                self.add(rel, f"expected unique annotation ids, found id {ann['id']!r} twice")
                continue
            seen_ann.add(ann["id"])
            if ann["image_id"] not in seen_img:
                self.add(rel, f"annotation {ann['id']}: expected an image_id of a listed image, found "
                              f"{ann['image_id']!r}")
                continue
            out.anns[ann["image_id"]].append(ann)
            out.per_category[ann.get("category_id")] += 1
        self.tally["coco_visible"].update(out.per_category)
        return out

    def _categories(self, rel: str, categories: list) -> None:
        have = [(c.get("id"), c.get("name")) if isinstance(c, dict) else c for c in categories]
        if self.catalog is not None:
            want = [(c.category_id, c.name) for c in self.catalog]
            if sorted(have, key=str) != sorted(want, key=str):
                self.add(rel, f"expected the categories (id, name) of the catalog {want}, found {have}")
        ids = sorted(c[0] for c in have if isinstance(c, tuple) and isinstance(c[0], int))
        if ids != list(range(1, len(categories) + 1)):
            self.add(rel, f"expected category ids 1..{len(categories)}, found {ids}")

    # ---- BOP scenes and images

    def _check_split(self, split: str, n: int | None, coco: _Coco | None) -> None:
        split_dir = self.root / BOP_DIR / split
        expected: dict[int, list[int]] | None = None
        if n is not None:
            expected = {s: list(range(min(IMAGES_PER_SCENE, n - s * IMAGES_PER_SCENE)))
                        for s in range((n + IMAGES_PER_SCENE - 1) // IMAGES_PER_SCENE)}
        scenes = set(expected or ())
        if coco is not None:
            scenes |= {s for s, _ in coco.images}
        if split_dir.is_dir():
            found = {int(d.name) for d in split_dir.iterdir() if d.is_dir() and d.name.isdigit() and len(d.name) == 6}
            if expected is not None:
                for s in sorted(found - set(expected)):
                    self.add(f"{BOP_DIR}/{split}/{s:06d}", f"unexpected scene folder: split {split!r} has {n} "
                                                           f"samples, so scenes 0..{len(expected) - 1}")
            else:
                scenes |= found
        for s in sorted(scenes):
            self.stats["scenes"] += 1
            self._check_scene(split, s, None if expected is None else expected.get(s), coco)

    def _scene_files(self, sdir: str):
        from tablesim.dataset.bop import load_scene_camera, load_scene_gt, load_scene_gt_info

        cams = self.guarded(f"{sdir}/scene_camera.json", load_scene_camera, self.root / sdir / "scene_camera.json")
        gts = self.guarded(f"{sdir}/scene_gt.json", load_scene_gt, self.root / sdir / "scene_gt.json")
        infos = self.guarded(f"{sdir}/scene_gt_info.json", load_scene_gt_info, self.root / sdir / "scene_gt_info.json")
        gcoco = self.guarded(f"{sdir}/scene_gt_coco.json", self._scene_gt_coco, sdir)
        for content in (cams, gts, infos):
            if content is not None:
                self.stats["files"] += 1
        return cams, gts, infos, gcoco

    def _scene_gt_coco(self, sdir: str):
        rel = f"{sdir}/scene_gt_coco.json"
        data = read_json(self.root / rel)
        if not isinstance(data, dict) or not all(isinstance(data.get(k), list) for k in
                                                 ("images", "annotations", "categories")):
            found = sorted(data) if isinstance(data, dict) else type(data).__name__
            self.add(rel, f"expected a COCO object with lists images, annotations and categories, found {found}")
            return None
        self.stats["files"] += 1
        images, anns, ids = {}, defaultdict(list), set()
        for img in data["images"]:
            if not isinstance(img, dict) or any(k not in img for k in ("id", "file_name", "width", "height")):
                self.add(rel, f"expected images with id, file_name, width and height, found {img!r:.200}")
                return None
            images[img["id"]] = img
        for ann in data["annotations"]:
            keys = ("id", "image_id", "category_id", "segmentation", "area", "bbox", "iscrowd")
            if not isinstance(ann, dict) or any(k not in ann for k in keys):
                self.add(rel, f"expected annotations with keys {list(keys)}, found {ann!r:.200}")
                return None
            if ann["id"] in ids:
                self.add(rel, f"expected unique annotation ids, found id {ann['id']!r} twice")
            ids.add(ann["id"])
            anns[ann["image_id"]].append(ann)
        cat_ids = {c.get("id") for c in data["categories"] if isinstance(c, dict)}
        if self.catalog is not None and not cat_ids <= set(self.catalog.category_ids):
            self.add(rel, f"expected category ids of the catalog, found {sorted(cat_ids, key=str)}")
        stray = sorted(set(anns) - set(images), key=str)
        if stray:
            self.add(rel, f"expected annotations of listed images, found image_ids {_few(stray)}")
        return images, anns

    def _check_scene(self, split: str, scene_id: int, expected: list[int] | None, coco: _Coco | None) -> None:
        sdir = f"{BOP_DIR}/{split}/{scene_id:06d}"
        if not (self.root / sdir).is_dir():
            what = f"the images of scene {scene_id} of split {split!r}"
            self.add(sdir, f"expected a scene folder with {what}, found none")
            self.bop_incomplete.add(split)
            return
        cams = gts = infos = gcoco = None
        if self.plan.bop:
            cams, gts, infos, gcoco = self._scene_files(sdir)
            if gts is None or infos is None:
                self.bop_incomplete.add(split)
            for name, content in zip(SCENE_FILES, (cams, gts, infos, gcoco and gcoco[0])):
                if content is None:
                    continue
                have = set(content)
                if expected is not None and have != set(expected):
                    missing, extra = sorted(set(expected) - have, key=str), sorted(have - set(expected), key=str)
                    self.add(f"{sdir}/{name}", f"expected entries for the images 0..{len(expected) - 1}"
                                               + (f"; missing {_few(missing)}" if missing else "")
                                               + (f"; unexpected {_few(extra)}" if extra else ""))
            if gts is not None:
                self.tally["bop_images"][split] += len(gts)
        ims = set(expected or ())
        for content in (cams, gts, infos):
            ims |= set(content or ())
        coco_ims = {}
        if coco is not None:
            coco_ims = {im: img for (s, im), img in coco.images.items() if s == scene_id}
            ims |= set(coco_ims)
        listing = {d: set(os.listdir(self.root / sdir / d)) if (self.root / sdir / d).is_dir() else set()
                   for d in IMAGE_DIRS}
        seen: dict[str, set[str]] = {d: set() for d in IMAGE_DIRS}
        for im in sorted(i for i in ims if isinstance(i, int)):
            img = coco_ims.get(im)
            self.guarded(sdir, self._check_image, split, scene_id, im, cams, gts, infos,
                         gcoco, coco, img, seen)
        if self.plan.bop and gts is not None and infos is not None:
            for d in IMAGE_DIRS:
                for name in sorted(listing[d] - seen[d]):
                    self.add(f"{sdir}/{d}/{name}", "unexpected file: no image or GT of scene_gt.json has this name")

    def _decode_once(self, rel: str, expect: str, cache: dict | None = None, shape=None):
        """Decode ``rel`` once (per image, via ``cache``); a Problem and None when missing, corrupt or misshapen."""
        if cache is not None and rel in cache:
            return cache[rel]
        image = None
        try:
            image = read_png(self.root / rel, expect)
        except DatasetError as exc:
            self.fail(rel, exc)
        if image is not None:
            self.stats["files"] += 1
            if shape is not None and image.shape[:2] != tuple(shape):
                self.add(rel, f"expected a {expect} image of {shape[1]}x{shape[0]} px (the camera's), found "
                              f"{image.shape[1]}x{image.shape[0]}")
                image = None
            elif expect == "gray":
                if ((image != 0) & (image != 255)).any():
                    self.add(rel, f"expected a 0/255 mask, found values {_few(np.unique(image).tolist())}")
                image = image > 0
        if cache is not None:
            cache[rel] = image
        return image

    def _check_image(self, split, scene_id, im, cams, gts, infos, gcoco, coco: _Coco | None, img, seen) -> None:
        P = SamplePaths(-1, split, -1, scene_id, im)
        sdir = P.scene_dir
        cache: dict = {}
        self.stats["samples"] += 1
        if self.plan.bop:
            for name, content in zip(SCENE_FILES[:3], (cams, gts, infos)):
                if content is not None and im not in content:
                    self.add(f"{sdir}/{name}", f"expected an entry for image {im} (it has rgb or COCO data), "
                                               "found none")
        cam = cams.get(im) if cams else None
        gt_list = gts.get(im) if gts else None
        info_list = infos.get(im) if infos else None

        # size and camera
        shape = self.camera["shape"] if self.camera is not None else None
        if shape is None and img is not None:
            shape = (_int(img["height"]), _int(img["width"]))
        K = self.camera["K"] if self.camera is not None else None
        scale = self.camera["depth_scale"] if self.camera is not None else None
        if cam is not None:
            K, cam_scale = self._scene_camera(f"{sdir}/scene_camera.json", im, cam)
            scale = cam_scale if cam_scale is not None else scale
        if img is not None:
            K, scale = self._coco_image(coco.rel, img, P, cam, K, scale)

        # rgb and depth
        seen["rgb"].add(f"{im:06d}.png")
        seen["depth"].add(f"{im:06d}.png")
        rgb = self._decode_once(P.rgb, "rgb", cache, shape)
        if shape is None and rgb is not None:
            shape = rgb.shape[:2]
        depth = self._decode_once(P.depth, "depth", cache, shape)
        if self.plan.keep_clean_depth:
            self._decode_once(P.depth_clean(), "depth", cache, shape)
        depth_mm = None
        if depth is not None and scale is not None:
            depth_mm = self._depth(P.depth, depth, scale)

        # ground truth per object
        n_gt = None
        if gt_list is not None and info_list is not None and len(gt_list) != len(info_list):
            self.add(f"{sdir}/scene_gt_info.json", f"image {im}: expected one entry per GT of scene_gt.json "
                                                   f"({len(gt_list)}), found {len(info_list)}")
        for lst in (info_list, gt_list):
            if lst is not None:
                n_gt = len(lst) if n_gt is None else max(n_gt, len(lst))
        anns = coco.anns.get(img["id"], []) if img is not None and coco is not None else []
        if n_gt is None and anns:
            n_gt = 1 + max((_int(a.get("gt_id")) or 0) for a in anns)
        for gt in range(n_gt or 0):
            info = info_list[gt] if info_list is not None and gt < len(info_list) else None
            pose = gt_list[gt] if gt_list is not None and gt < len(gt_list) else None
            self._check_gt(P, gt, info, pose, K, depth_mm, shape, cache, seen)
        if gcoco is not None:
            self._check_gt_coco(P, gcoco, info_list, gt_list, shape, cache)
        if img is not None and coco is not None:
            self._check_annotations(coco, img, anns, P, n_gt, info_list, gt_list, cache)

    def _scene_camera(self, rel: str, im: int, cam: dict):
        missing = [k for k in SCENE_CAMERA_KEYS if k not in cam]
        if missing:
            self.add(rel, f"image {im}: expected the keys {list(SCENE_CAMERA_KEYS)}, missing {missing}")
        K, scale = cam["cam_K"], cam.get("depth_scale")
        if not self._depth_scale_ok(rel, scale, f"image {im}: depth_scale"):
            scale = None
        if "cam_R_w2c" in cam and not _is_rotation(cam["cam_R_w2c"]):
            self.add(rel, f"image {im}: expected cam_R_w2c to be a rotation, found {cam['cam_R_w2c'].ravel().tolist()}")
        if self.camera is not None:
            if not np.allclose(K, self.camera["K"], atol=TOL_K):
                self.add(rel, f"image {im}: expected cam_K equal to camera.json's {self.camera['K'].ravel().tolist()}, "
                              f"found {K.ravel().tolist()}")
            if scale is not None and abs(scale - self.camera["depth_scale"]) > 1e-12:
                self.add(rel, f"image {im}: expected depth_scale {self.camera['depth_scale']} (camera.json's), "
                              f"found {scale}")
        return K, scale

    def _coco_image(self, rel: str, img: dict, P: SamplePaths, cam: dict | None, K, scale):
        where = f"image {img['id']} ({P.split} scene {P.scene_id} im {P.im_id})"
        for key, want in (("file_name", P.rgb), ("depth_file", P.depth)):
            if img[key] != want:
                self.add(rel, f"{where}: expected {key} {want!r} (images are stored once, in the BOP tree), found "
                              f"{img[key]!r}")
        if self.camera is not None and (img["height"], img["width"]) != self.camera["shape"]:
            self.add(rel, f"{where}: expected width x height {self.camera['shape'][1]}x{self.camera['shape'][0]} "
                          f"(camera.json), found {img['width']!r}x{img['height']!r}")
        cK = _array(img["cam_K"], 9)
        if cK is None:
            self.add(rel, f"{where}: expected cam_K as a 3x3 matrix, found {img['cam_K']!r}")
        elif K is not None and not np.allclose(cK.reshape(3, 3), K, atol=TOL_K):
            self.add(rel, f"{where}: expected cam_K equal to BOP's {np.asarray(K).ravel().tolist()}, "
                          f"found {cK.tolist()}")
        elif K is None:
            K = cK.reshape(3, 3)
        if self._depth_scale_ok(rel, img["depth_scale"], f"{where}: depth_scale"):
            if scale is not None and abs(img["depth_scale"] - scale) > 1e-12:
                self.add(rel, f"{where}: expected depth_scale {scale} (BOP's), found {img['depth_scale']}")
            scale = img["depth_scale"] if scale is None else scale
        T = _array(img["T_world_cam"], 16)
        if T is None or not _is_rotation(T.reshape(4, 4)[:3, :3]):
            self.add(rel, f"{where}: expected T_world_cam as a 4x4 rigid transform, found {img['T_world_cam']!r}")
        elif cam is not None and "cam_R_w2c" in cam and "cam_t_w2c" in cam:
            T = T.reshape(4, 4)
            R_w2c, t_w2c = T[:3, :3].T, -T[:3, :3].T @ T[:3, 3] * 1000.0
            if (not np.allclose(R_w2c, cam["cam_R_w2c"], atol=TOL_POSE_R)
                    or not np.allclose(t_w2c, cam["cam_t_w2c"].ravel(), atol=TOL_POSE_T_MM)):
                self.add(rel, f"{where}: expected T_world_cam to be the inverse of scene_camera.json's "
                              f"cam_R_w2c/cam_t_w2c, found a different camera pose")
        return K, scale

    def _depth(self, rel: str, depth: np.ndarray, scale: float) -> np.ndarray:
        mm = depth.astype(np.float32) * np.float32(scale)
        valid = depth > 0
        frac = float(valid.mean())
        if frac < MIN_VALID_DEPTH_FRACTION:
            self.add(rel, f"expected depth at >= {MIN_VALID_DEPTH_FRACTION:.0%} of the pixels, found {frac:.1%}")
        if valid.any():
            lo, hi = float(mm[valid].min()), float(mm[valid].max())
            near, far = self.sensor_mm
            rel_slack, abs_slack = DEPTH_RANGE_SLACK
            if hi > MAX_DEPTH_MM:
                self.add(rel, f"expected depth (value x depth_scale {scale}) in (0, {MAX_DEPTH_MM:.0f}] mm where "
                              f"nonzero, found up to {hi:.1f} mm")
            elif lo < near * (1 - rel_slack) - abs_slack or hi > far * (1 + rel_slack) + abs_slack:
                self.add(rel, f"expected depth in the sensor range {near:.0f}..{far:.0f} mm where nonzero, found "
                              f"{lo:.1f}..{hi:.1f} mm (wrong depth_scale?)")
        return mm

    def _check_gt(self, P: SamplePaths, gt: int, info, pose, K, depth_mm, shape, cache, seen) -> None:
        sdir = P.scene_dir
        name = f"{P.im_id:06d}_{gt:06d}.png"
        seen["mask"].add(name)
        seen["mask_visib"].add(name)
        amodal = self._decode_once(P.mask(gt), "gray", cache, shape)
        visib = self._decode_once(P.mask_visib(gt), "gray", cache, shape)
        self.stats["masks"] += (amodal is not None) + (visib is not None)
        where = f"image {P.im_id}, gt {gt}"
        if amodal is not None and visib is not None:
            outside = int((visib & ~amodal).sum())
            if outside:
                self.add(P.mask_visib(gt), f"expected the visible mask inside the amodal mask mask/{name}, found "
                                           f"{outside} px outside it")
        if info is not None:
            rel = f"{sdir}/scene_gt_info.json"
            self._gt_info(rel, where, info, amodal, visib, depth_mm)
            if _num(info.get("visib_fract")) is not None:
                self.tally["visib"].append(float(info["visib_fract"]))
            if pose is not None and _int(info.get("px_count_visib")) and info["px_count_visib"] > 0:
                self.tally["visible"][pose["obj_id"]] += 1
        if pose is None:
            return
        rel = f"{sdir}/scene_gt.json"
        obj_id, R, t = pose["obj_id"], pose["cam_R_m2c"], pose["cam_t_m2c"].ravel()
        self.tally["instances"][obj_id] += 1
        if not _is_rotation(R):
            self.add(rel, f"{where}: expected cam_R_m2c to be a rotation, found {R.ravel().tolist()}")
            return
        model = None
        if self.models_info is not None:
            if obj_id not in self.models_info:
                self.add(rel, f"{where}: expected an obj_id of models_info.json {sorted(self.models_info)}, found "
                              f"{obj_id}")
                return
            model = self.models.get(obj_id)
        radius = model.radius if model is not None else 0.0
        near, far = self.sensor_mm
        if not near - radius <= t[2] <= far + radius:
            self.add(rel, f"{where}: expected cam_t_m2c z in the depth range {near:.0f}..{far:.0f} mm, found "
                          f"{t[2]:.1f} mm")
            return
        if model is not None and K is not None and amodal is not None:
            self._reprojection(rel, where, model, K, R, t, amodal, P.mask(gt))
        if model is not None and depth_mm is not None and visib is not None:
            sel = visib & (depth_mm > 0)
            if int(sel.sum()) >= DEPTH_POSE_MIN_PIXELS:
                med = float(np.median(depth_mm[sel]))
                tol = radius + 50.0 + 0.05 * t[2]
                if abs(med - t[2]) > tol:
                    self.add(rel, f"{where}: expected the depth under the visible mask near the pose's z {t[2]:.1f} "
                                  f"mm (within {tol:.0f} mm), found a median of {med:.1f} mm in {P.depth}")

    def _gt_info(self, rel: str, where: str, info: dict, amodal, visib, depth_mm) -> None:
        counts = {k: _int(info.get(k)) for k in ("px_count_all", "px_count_visib", "px_count_valid")}
        for k, v in counts.items():
            if v is None or v < 0:
                self.add(rel, f"{where}: expected {k} to be a pixel count, found {info.get(k)!r}")
        masks = {"px_count_all": amodal, "px_count_visib": visib}
        if amodal is not None and depth_mm is not None:
            masks["px_count_valid"] = amodal & (depth_mm > 0)
        for k, m in masks.items():
            if m is not None and counts[k] is not None and int(m.sum()) != counts[k]:
                src = {"px_count_all": "mask", "px_count_visib": "mask_visib",
                       "px_count_valid": "mask with depth"}[k]
                self.add(rel, f"{where}: {k} is {counts[k]}, but the {src} has {int(m.sum())} px")
        for k, m in (("bbox_obj", amodal), ("bbox_visib", visib)):
            box = _box(info.get(k))
            if box is None:
                self.add(rel, f"{where}: expected {k} as [x, y, w, h] integers, found {info.get(k)!r}")
            elif m is not None and box != _mask_box(m):
                self.add(rel, f"{where}: {k} is {box}, but the {'mask' if k == 'bbox_obj' else 'mask_visib'} box is "
                              f"{_mask_box(m)}")
        vf, n_all, n_vis = _num(info.get("visib_fract")), counts["px_count_all"], counts["px_count_visib"]
        if vf is None or not 0.0 <= vf <= 1.0:
            self.add(rel, f"{where}: expected visib_fract in [0, 1], found {info.get('visib_fract')!r}")
        elif n_all is not None and n_vis is not None:
            want = n_vis / n_all if n_all > 0 else 0.0
            if abs(vf - want) > TOL_FRACTION:
                self.add(rel, f"{where}: expected visib_fract = px_count_visib / px_count_all = {want:.6f}, "
                              f"found {vf:.6f}")

    def _reprojection(self, rel: str, where: str, model: _Model, K, R, t, amodal, mask_rel: str) -> None:
        H, W = amodal.shape
        P = model.pts @ R.T + t
        P = P[P[:, 2] > 1e-6]
        uv = (P @ np.asarray(K).T)[:, :2] / P[:, 2:3]
        uv = np.clip(np.rint(uv), -1, max(W, H)).astype(np.int64)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        n_in = int(inside.sum())
        n_mask = int(amodal.sum())
        self.stats["poses"] += 1
        if n_in >= REPROJECTION_MIN_VERTICES:
            dilated = cv2.dilate(amodal.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            hits = int(dilated[uv[inside, 1], uv[inside, 0]].sum())
            if hits < REPROJECTION_MIN_FRACTION * n_in:
                self.add(rel, f"{where}: expected the pose to reproject into {mask_rel} (>= "
                              f"{REPROJECTION_MIN_FRACTION:.0%} of the model vertices in the image), found "
                              f"{hits / n_in:.0%} ({hits} of {n_in})")
        elif n_in == 0 and n_mask > 20 * REPROJECTION_MIN_VERTICES:
            self.add(rel, f"{where}: expected the pose to reproject into {mask_rel} ({n_mask} px), found no model "
                          f"vertex inside the image")

    def _check_gt_coco(self, P: SamplePaths, gcoco, info_list, gt_list, shape, cache) -> None:
        from tablesim.dataset.bop import IGNORE_VISIB_FRACT, uncompressed_rle

        images, anns = gcoco
        rel = f"{P.scene_dir}/scene_gt_coco.json"
        img = images.get(P.im_id)
        if img is None:
            return  # reported with the scene's image list
        want_img = {"file_name": f"rgb/{P.im_id:06d}.png"}
        if shape is not None:
            want_img.update(width=shape[1], height=shape[0])
        bad = {k: img.get(k) for k, v in want_img.items() if img.get(k) != v}
        if bad:
            self.add(rel, f"image {P.im_id}: expected {want_img}, found {bad}")
        if info_list is None:
            return
        visible = [gt for gt, gi in enumerate(info_list)
                   if (_int(gi.get("px_count_visib")) or 0) > 0 and (_int(gi.get("px_count_all")) or 0) > 0]
        mine = anns.get(P.im_id, [])
        if len(mine) != len(visible):
            self.add(rel, f"image {P.im_id}: expected one annotation per GT with visible pixels ({len(visible)}), "
                          f"found {len(mine)}")
            return
        for ann, gt in zip(mine, visible):
            where = f"annotation {ann['id']} (image {P.im_id}, gt {gt})"
            info = info_list[gt]
            if ann["area"] != info["px_count_visib"] or _box(ann["bbox"]) != _box(info["bbox_obj"]):
                self.add(rel, f"{where}: expected area {info['px_count_visib']} and the amodal bbox "
                              f"{info['bbox_obj']} of scene_gt_info.json, found {ann['area']!r}, {ann['bbox']!r}")
            if gt_list is not None and gt < len(gt_list) and ann["category_id"] != gt_list[gt]["obj_id"]:
                self.add(rel, f"{where}: expected category_id = obj_id {gt_list[gt]['obj_id']}, found "
                              f"{ann['category_id']!r}")
            visib = cache.get(P.mask_visib(gt))
            if (ann.get("width"), ann.get("height")) != (img["width"], img["height"]):
                self.add(rel, f"{where}: expected width, height {img['width']}, {img['height']} (the image's), found "
                              f"{ann.get('width')!r}, {ann.get('height')!r}")
            vf = _num(info.get("visib_fract"))
            if vf is not None and ann.get("ignore") is not bool(vf < IGNORE_VISIB_FRACT):
                self.add(rel, f"{where}: expected ignore = visib_fract < {IGNORE_VISIB_FRACT} = "
                              f"{bool(vf < IGNORE_VISIB_FRACT)}, found {ann.get('ignore')!r}")
            segm = ann["segmentation"]
            if not isinstance(segm, dict) or segm.get("size") != [img["height"], img["width"]]:
                self.add(rel, f"{where}: expected an uncompressed RLE of size [{img['height']}, {img['width']}], "
                              f"found {segm!r:.120}")
            elif visib is not None and segm.get("counts") != uncompressed_rle(visib)["counts"]:
                self.add(rel, f"{where}: expected the segmentation to be the uncompressed RLE of "
                              f"{P.mask_visib(gt)}, found a different mask")

    def _check_annotations(self, coco: _Coco, img: dict, anns: list, P: SamplePaths, n_gt, info_list, gt_list,
                           cache) -> None:
        rel = coco.rel
        H, W = int(img["height"]), int(img["width"])
        cat_ids = set(self.catalog.category_ids) if self.catalog is not None else None
        by_gt: dict[int, dict] = {}
        for ann in anns:
            self.stats["annotations"] += 1
            gt = _int(ann.get("gt_id"))
            where = f"annotation {ann['id']} (image {img['id']}, gt {ann.get('gt_id')})"
            if gt is None or gt < 0 or (n_gt is not None and gt >= n_gt):
                self.add(rel, f"{where}: expected a gt_id of the image's objects 0..{(n_gt or 0) - 1}, found "
                              f"{ann.get('gt_id')!r}")
                continue
            if gt in by_gt:
                self.add(rel, f"{where}: expected one annotation per object, found gt {gt} also in annotation "
                              f"{by_gt[gt]['id']}")
                continue
            by_gt[gt] = ann
            missing = [k for k in ("category_id", "segmentation", "area", "bbox", "iscrowd") if k not in ann]
            if missing:
                self.add(rel, f"{where}: expected the keys {missing}, found none")
                continue
            # the mask: pycocotools' annToMask against the BOP mask_visib PNG
            mask = None
            try:
                mask = (coco.coco.annToMask(ann) if coco.coco is not None
                        else _segmentation_mask(ann["segmentation"], H, W)).astype(bool)
            except Exception as exc:  # pycocotools raises many kinds on malformed segmentations
                self.add(rel, f"{where}: expected a segmentation pycocotools decodes, found one it rejects "
                              f"({type(exc).__name__}: {exc})")
            if mask is not None and mask.shape != (H, W):
                self.add(rel, f"{where}: expected a segmentation of {W}x{H} px, found {mask.shape[1]}x{mask.shape[0]}")
                mask = None
            ref = self._decode_once(P.mask_visib(gt), "gray", cache, (H, W))
            if mask is not None and ref is not None:
                want = _fill_holes(ref) if self.plan.polygons else ref
                diff = int((mask != want).sum())
                if diff:
                    self.add(rel, f"{where}: expected annToMask to equal {P.mask_visib(gt)}"
                                  f"{' (holes filled)' if self.plan.polygons else ''}, found {diff} px different")
            base = ref if ref is not None else mask
            if base is not None:
                if _num(ann["area"]) != int(base.sum()):
                    self.add(rel, f"{where}: expected area = the mask's pixel count {int(base.sum())}, found "
                                  f"{ann['area']!r}")
                if _box(ann["bbox"]) != _mask_box(base):
                    self.add(rel, f"{where}: expected bbox = the mask's box {_mask_box(base)}, found {ann['bbox']!r}")
            if ann["iscrowd"] != 0 or isinstance(ann["iscrowd"], bool):
                self.add(rel, f"{where}: expected iscrowd 0, found {ann['iscrowd']!r}")
            if "instance_id" in ann and (_int(ann["instance_id"]) != gt + 1 or isinstance(ann["instance_id"], bool)):
                self.add(rel, f"{where}: expected instance_id = gt_id + 1 = {gt + 1}, found {ann['instance_id']!r}")
            if "hue" in ann and not 0.0 <= (_num(ann["hue"]) if _num(ann["hue"]) is not None else -1.0) < 360.0:
                self.add(rel, f"{where}: expected a hue in [0, 360), found {ann['hue']!r}")
            cid = ann["category_id"]
            if cat_ids is not None and cid not in cat_ids:
                self.add(rel, f"{where}: expected a category_id in 1..{len(cat_ids)}, found {cid!r}")
            pose = gt_list[gt] if gt_list is not None and gt < len(gt_list) else None
            info = info_list[gt] if info_list is not None and gt < len(info_list) else None
            if pose is not None:
                self._coco_pose(rel, where, ann, cid, pose, P)
            if info is not None:
                if "bbox_amodal" in ann and _box(ann["bbox_amodal"]) != _box(info.get("bbox_obj")):
                    self.add(rel, f"{where}: expected bbox_amodal = scene_gt_info.json bbox_obj "
                                  f"{info.get('bbox_obj')}, found {ann['bbox_amodal']!r}")
                vf, want_vf = _num(ann.get("visib_fract")), _num(info.get("visib_fract")) or 0.0
                if "visib_fract" in ann and (vf is None or abs(vf - want_vf) > TOL_FRACTION):
                    self.add(rel, f"{where}: expected visib_fract = scene_gt_info.json's {info.get('visib_fract')}, "
                                  f"found {ann['visib_fract']!r}")
        # every visible object has exactly one annotation; invisible ones have none
        for gt in range(n_gt or 0):
            info = info_list[gt] if info_list is not None and gt < len(info_list) else None
            if info is not None:
                n_vis = _int(info.get("px_count_visib"))
            else:
                m = cache.get(P.mask_visib(gt))
                n_vis = int(m.sum()) if m is not None else None
            if n_vis is None:
                continue
            if n_vis > 0 and gt not in by_gt:
                self.add(rel, f"image {img['id']} ({P.split} scene {P.scene_id} im {P.im_id}): expected an "
                              f"annotation of gt {gt} ({n_vis} visible px), found none")
            elif n_vis == 0 and gt in by_gt:
                self.add(rel, f"annotation {by_gt[gt]['id']}: expected no annotation of gt {gt}, which has no "
                              f"visible pixel")

    def _coco_pose(self, rel: str, where: str, ann: dict, cid, pose: dict, P: SamplePaths) -> None:
        scene_gt = f"{P.scene_dir}/scene_gt.json"
        if cid != pose["obj_id"]:
            self.add(rel, f"{where}: expected category_id = {scene_gt} obj_id {pose['obj_id']}, found {cid!r}")
        if "T_cam_obj" not in ann:
            return
        T = _array(ann["T_cam_obj"], 16)
        if T is None:
            self.add(rel, f"{where}: expected T_cam_obj as a 4x4 matrix, found {ann['T_cam_obj']!r:.200}")
            return
        T = T.reshape(4, 4)
        dt = float(np.abs(T[:3, 3] * 1000.0 - pose["cam_t_m2c"].ravel()).max())
        if dt > TOL_POSE_T_MM or not np.allclose(T[:3, :3], pose["cam_R_m2c"], atol=TOL_POSE_R):
            self.add(rel, f"{where}: expected T_cam_obj to equal {scene_gt}'s pose (image {P.im_id}), found a "
                          f"different one (translation off by {dt:.3f} mm)")


def main(argv: list[str] | None = None) -> int:
    """``python -m tablesim.dataset.check DIR [--max-problems N]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="tablesim check", description="validate a tablesim dataset")
    parser.add_argument("root", help="dataset folder (the --out of tablesim generate)")
    parser.add_argument("--max-problems", type=int, default=None, help="stop after this many problems")
    args = parser.parse_args(argv)
    return run_check(args.root, args.max_problems)


if __name__ == "__main__":
    raise SystemExit(main())

