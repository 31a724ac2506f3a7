"""Where every file of a dataset lives, derived from the sample index alone.

    DIR/
      dataset.json                     manifest (config, seed, counts, relative paths)
      preview.png                      a few samples with their masks
      coco/{split}.json                COCO annotations; image file_name values are relative to DIR
      bop/                             BOP root (bop_toolkit layout)
        camera.json
        models/obj_XXXXXX.ply          meshes in mm, models_info.json
        models_eval/                   the same files (the folder BOP's evaluation reads)
        {split}_targets_bop19.json     BOP 19 targets (visib_fract >= 0.1), {split}_targets_bop24.json (images)
        {split}/{scene:06d}/           at most IMAGES_PER_SCENE images per scene folder
          rgb/{im:06d}.png             8-bit RGB
          depth/{im:06d}.png           16-bit, depth_mm = value * DEPTH_SCALE
          mask/{im:06d}_{gt:06d}.png   amodal mask of GT gt (0/255)
          mask_visib/{im:06d}_{gt:06d}.png
          scene_camera.json  scene_gt.json  scene_gt_info.json  scene_gt_coco.json
      records/{index:07d}.json         one record per finished sample (the work log; the merge reads them)

Images are stored once, in the BOP tree; COCO points at them. The GT id of an object is its instance id - 1.
Sample ``i`` belongs to the split whose contiguous index range holds it (``split_ranges``); within the split
its position ``j`` gives scene ``j // IMAGES_PER_SCENE`` and image ``j % IMAGES_PER_SCENE``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tablesim.catalog import Catalog, load_catalog
from tablesim.errors import ConfigError, DatasetError
from tablesim.io import read_json

IMAGES_PER_SCENE = 1000
DEPTH_SCALE = 0.125  # mm per depth PNG unit: 16 bits hold up to 8.19 m, beyond the 7 m sensor range
BOP_DIR = "bop"
COCO_DIR = "coco"
RECORDS_DIR = "records"
#: The manifest key naming the object catalog a dataset was made with (absent: tablesim's built-in one).
CATALOG_KEY = "catalog"
#: The manifest key of how a dataset's objects look (``tablesim.appearance``; absent: hue, the thesis').
APPEARANCE_KEY = "tablesim_appearance"


def manifest_appearance(manifest: dict) -> str:
    """A dataset's appearance (``hue``, ``texture``, ``random_texture``) from its manifest; ``hue`` when unsaid."""
    value = manifest.get(APPEARANCE_KEY) if isinstance(manifest, dict) else None
    return str(value) if value else "hue"


def manifest_catalog(manifest: dict, where: str | Path = "dataset.json") -> Catalog:
    """The object catalog a dataset's manifest names (``"catalog"``: its folder), tablesim's built-in one when
    it names none. DatasetError naming ``where`` when the named folder is gone."""
    folder = manifest.get(CATALOG_KEY) if isinstance(manifest, dict) else None
    if folder is None:
        return load_catalog()
    if not Path(folder).is_dir():
        raise DatasetError(f"{where}: expected the object catalog the dataset was made with at {folder}, found none "
                           "(import the objects again there, or edit the manifest's 'catalog')")
    return load_catalog(folder)


def dataset_catalog(root: str | Path) -> Catalog:
    """The object catalog of the dataset at ``root`` (:func:`manifest_catalog` of its ``dataset.json``; the
    built-in one when there is no manifest)."""
    path = Path(root) / "dataset.json"
    return manifest_catalog(read_json(path) if path.is_file() else {}, path)


def parse_split(text: str) -> tuple[tuple[str, float], ...]:
    """``"train=0.85,val=0.15"`` -> (("train", 0.85), ("val", 0.15)); fractions must be > 0 and sum to 1."""
    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, frac = part.partition("=")
        try:
            value = float(frac)
        except ValueError:
            value = -1.0
        if not sep or not name.isidentifier() or value <= 0:
            raise ConfigError(f"expected a split like 'train=0.85,val=0.15', found {text!r} (bad part {part!r})")
        out.append((name, value))
    names = [n for n, _ in out]
    if not out or len(set(names)) != len(names) or abs(sum(v for _, v in out) - 1.0) > 1e-6:
        raise ConfigError(f"expected unique split names with fractions summing to 1, found {text!r}")
    return tuple(out)


def split_ranges(num: int, split: tuple[tuple[str, float], ...]) -> dict[str, range]:
    """Contiguous index ranges per split: boundaries at round(cumulative fraction * num)."""
    out, start, acc = {}, 0, 0.0
    for k, (name, frac) in enumerate(split):
        acc += frac
        stop = num if k == len(split) - 1 else round(acc * num)
        out[name] = range(start, stop)
        start = stop
    return out


@dataclass(frozen=True)
class SamplePaths:
    """Relative paths (to the dataset root) and BOP ids of one sample."""

    index: int
    split: str
    split_index: int
    scene_id: int
    im_id: int

    @property
    def scene_dir(self) -> str:
        return f"{BOP_DIR}/{self.split}/{self.scene_id:06d}"

    @property
    def rgb(self) -> str:
        return f"{self.scene_dir}/rgb/{self.im_id:06d}.png"

    @property
    def depth(self) -> str:
        return f"{self.scene_dir}/depth/{self.im_id:06d}.png"

    def depth_clean(self) -> str:
        return f"{self.scene_dir}/depth_clean/{self.im_id:06d}.png"

    def mask(self, gt_id: int) -> str:
        return f"{self.scene_dir}/mask/{self.im_id:06d}_{gt_id:06d}.png"

    def mask_visib(self, gt_id: int) -> str:
        return f"{self.scene_dir}/mask_visib/{self.im_id:06d}_{gt_id:06d}.png"

    @property
    def record(self) -> str:
        return f"{RECORDS_DIR}/{self.index:07d}.json"


def sample_paths(index: int, ranges: dict[str, range]) -> SamplePaths:
    for split, r in ranges.items():
        if index in r:
            j = index - r.start
            return SamplePaths(index, split, j, j // IMAGES_PER_SCENE, j % IMAGES_PER_SCENE)
    raise ConfigError(f"expected a sample index in 0..{max(r.stop for r in ranges.values()) - 1}, found {index}")
