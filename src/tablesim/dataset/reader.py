"""Read a generated dataset back: one ``Sample`` per image, with its RGB-D data, camera and ground truth.

Only the published files are read (``dataset.json``, the BOP tree, the COCO split files for image ids), not the
``records/`` work log, so a dataset copied without it still loads. Units are converted back to tablesim's:
metres, 4x4 poses ``T_cam_obj`` (OpenCV camera frame) of tablesim's model frame (the files hold the pose of each
class's model file as given; ``ObjectClass.from_file_frame``). The catalog is the one the manifest names.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from tablesim.codecs import read_depth_png, read_mask_png
from tablesim.dataset import bop
from tablesim.dataset.files import BOP_DIR, manifest_catalog, parse_split, split_ranges
from tablesim.dataset.generate import MANIFEST
from tablesim.errors import ConfigError, DatasetError
from tablesim.frame import Truth
from tablesim.geometry import Camera
from tablesim.io import read_json, read_png


@dataclass(frozen=True, eq=False)
class Sample:
    """One image of a split: rgb (H, W, 3) uint8, depth (H, W) float32 m (0 = none), camera, ground truth (one
    ``Truth`` per BOP gt entry, ``gt_id = instance_id - 1``; ``hue`` from the COCO annotation, None when the
    object has none: not visible)."""

    split: str
    scene_id: int
    im_id: int
    image_id: int  # the COCO image id (= sample index + 1)
    rgb: np.ndarray = field(repr=False)
    depth: np.ndarray = field(repr=False)
    camera: Camera
    gts: tuple[Truth, ...]


class DatasetReader:
    """A generated dataset at ``root``: ``reader.splits``, ``len(reader.split(name))``, iterate samples."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.manifest = read_json(self.root / MANIFEST)
        missing = [k for k in ("files", "config", "counts", "sensor_range") if k not in self.manifest]
        if missing:
            raise DatasetError(f"{self.root / MANIFEST}: expected a tablesim manifest, missing keys {missing}")
        if not self.manifest["files"].get("bop_root"):
            raise DatasetError(f"{self.root}: reading needs the BOP files; this dataset was written without them")
        self.bop_root = self.root / BOP_DIR

    @property
    def splits(self) -> list[str]:
        return list(_split_ranges(self.manifest))

    @cached_property
    def catalog(self):
        """The object catalog the dataset was made with (its manifest's ``catalog``; default the built-in one)."""
        return manifest_catalog(self.manifest, self.root / MANIFEST)

    def split(self, name: str) -> SplitReader:
        """The images of split ``name``; a DatasetError when the dataset has no such split or it has no images."""
        images_in(self.manifest, name, self.root)
        return SplitReader(self, name)


class SampleSequence:
    """A split's samples in order: ``keys`` lists (scene_id, im_id); subclasses give ``__getitem__``."""

    keys: list[tuple[int, int]]

    def __len__(self) -> int:
        return len(self.keys)

    def __iter__(self) -> Iterator[Sample]:
        for k in range(len(self)):
            yield self[k]


class SplitReader(SampleSequence):
    """The images of one split in (scene_id, im_id) order."""

    def __init__(self, reader: DatasetReader, split: str):
        self.reader, self.split = reader, split
        split_dir = reader.bop_root / split
        self.scene_ids = sorted(int(p.name) for p in split_dir.iterdir() if p.is_dir() and p.name.isdigit())
        self._scenes = {s: bop.SceneFiles(bop.scene_dir(reader.bop_root, split, s)) for s in self.scene_ids}
        self.keys = [(s, i) for s in self.scene_ids for i in sorted(self._scenes[s].camera)]
        start = _split_ranges(reader.manifest)[split].start
        self._image_ids = {k: start + n + 1 for n, k in enumerate(self.keys)}
        self._hues = _coco_hues(reader.root, reader.manifest["files"].get("coco", {}).get(split), split)

    def __getitem__(self, k: int) -> Sample:
        scene_id, im_id = self.keys[k]
        files = self._scenes[scene_id]
        cam = files.camera[im_id]
        rgb = read_png(files.dir / "rgb" / f"{im_id:06d}.png", "rgb")
        depth = read_depth_png(files.dir / "depth" / f"{im_id:06d}.png", cam["depth_scale"])
        near, far = self.reader.manifest["sensor_range"]
        camera = bop.image_camera(cam, depth.shape, near, far)
        image_id = self._image_ids[(scene_id, im_id)]
        hues = self._hues
        gts = tuple(self._gt(files, im_id, g, gt, hues.get((image_id, g))) for g, gt in enumerate(files.gt[im_id]))
        return Sample(self.split, scene_id, im_id, image_id, rgb, depth.astype(np.float32), camera, gts)

    def _gt(self, files, im_id: int, gt_id: int, gt: dict, hue: float | None) -> Truth:
        cls = self.reader.catalog.by_id(int(gt["obj_id"]))
        info = files.gt_info[im_id][gt_id]
        stem = f"{im_id:06d}_{gt_id:06d}.png"
        return Truth(
            instance_id=gt_id + 1, label=cls.name, category_id=cls.category_id,
            T_cam_obj=cls.from_file_frame(bop.gt_pose(gt)),  # BOP poses are the model file's
            visib_fract=float(info["visib_fract"]),
            mask_visib=read_mask_png(files.dir / "mask_visib" / stem),
            mask=read_mask_png(files.dir / "mask" / stem),
            hue=hue,
        )


def _coco_hues(root: Path, coco_path: str | None, split: str) -> dict[tuple[int, int], float]:
    """(image_id, gt_id) -> hue in degrees, from a COCO split file's extra annotation fields."""
    if not coco_path:
        return {}
    data = read_json(inside(root, coco_path, f"the COCO file of split {split!r}"))
    return {(a["image_id"], a["gt_id"]): float(a["hue"]) for a in data.get("annotations", []) if "hue" in a}


def inside(root: Path, rel, what: str) -> Path:
    """``root / rel`` for a path ``rel`` listed in the manifest; a DatasetError when it leaves the dataset folder
    (absolute, or climbing out with ``..``): a dataset reads only its own files."""
    text = rel if isinstance(rel, str) else None
    norm = os.path.normpath(text) if text else ""
    if not text or os.path.isabs(text) or norm == os.pardir or norm.startswith(os.pardir + os.sep):
        raise DatasetError(f"{root / MANIFEST}: expected {what} as a relative path inside the dataset folder, found "
                           f"{rel!r}")
    return root / norm


def images_in(manifest: dict, split: str, root: Path) -> range:
    """The sample index range of ``split`` (non-empty); a DatasetError naming the splits that have images when
    the dataset has no such split or it got no images (e.g. ``val=0.1`` of 3 samples)."""
    try:
        ranges = _split_ranges(manifest)
    except (KeyError, TypeError, ConfigError) as exc:
        raise DatasetError(f"{root / MANIFEST}: expected config.num and config.split, found {exc!r}") from exc
    have = [s for s, r in ranges.items() if len(r)]
    if split not in ranges:
        raise DatasetError(f"{root}: expected a split in {list(ranges)}, found {split!r}")
    if split not in have:
        raise DatasetError(f"{root}: expected split {split!r} to have images, found none (0 of "
                           f"{manifest['config']['num']} samples); splits with images: {', '.join(have) or 'none'}")
    return ranges[split]


def _split_ranges(manifest: dict) -> dict[str, range]:
    """Sample index range of each split, as the generator assigned them (contiguous, in config order)."""
    cfg = manifest["config"]
    return split_ranges(cfg["num"], parse_split(cfg["split"]))
