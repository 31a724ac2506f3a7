"""Read a standard BOP dataset (not made by tablesim) as tablesim ``Sample`` objects and a ``Catalog``.

Layout (BOP 19): ``ROOT/NAME/{models_eval|models}/obj_{id:06d}.ply`` (mm) with ``models_info.json`` (diameter,
symmetries), ``NAME/{split}_targets_bop19.json`` (or ``_bop24``, image targets; or ``test_targets_*.json``), and
``NAME/{split}/{scene:06d}/`` with ``scene_camera.json`` (per-image ``cam_K``, ``depth_scale``, optional
``cam_R_w2c``/``cam_t_w2c``), ``scene_gt.json``, optional ``scene_gt_info.json``, and per image
``rgb/{im:06d}.png|.jpg`` (or ``gray/``), ``depth/{im:06d}.png`` and ``mask_visib/{im:06d}_{gt:06d}.png``
(``mask/`` optional). Image ids may skip; only the images and objects of the targets file are read.

Units are converted to tablesim's: metres, 4x4 ``T_cam_obj`` in the model's own frame (its origin need not be the
bounding-box centre). Catalog classes are named ``obj_{id:06d}`` with ``category_id = obj_id``; their model
points are sampled from the PLY mesh, the diameter and symmetries come from ``models_info.json``; there are no
stable poses (the identity stands in, with weight 1): a BOP camera's world frame (``cam_R_w2c``, often absent) says
nothing about a table, so the mesh pose starts from its generic rotations (the 24 cube rotations, and 6 yaws of
the identity). Tried and dropped: resting poses from the model's convex hull (trimesh) scored worse (AR MSSD
0.63 vs 0.79 with the identity, vs 0.87 with tablesim's own stable poses, on the test dataset of
tests/test_bop_input.py).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import trimesh

from tablesim.catalog import (
    MODEL_POINT_SEED,
    MODEL_POINTS,
    Catalog,
    ObjectClass,
    load_catalog,
    sample_model_points,
)
from tablesim.codecs import read_depth_png, read_mask_png
from tablesim.dataset import bop
from tablesim.dataset.files import dataset_catalog
from tablesim.dataset.reader import Sample, SampleSequence
from tablesim.errors import DatasetError
from tablesim.frame import Truth
from tablesim.io import read_json, read_png

MM = 1e-3
NEAR, FAR = 0.01, 100.0  # m: BOP datasets state no sensor range
TARGETS = "{split}_targets_{version}.json"
#: BOP 24 image targets: the objects with an instance at least this visible are the image's targets
#: (``enumerate_test_targets.py``'s ``visib_gt_min``).
TARGET_VISIB_MIN = 0.1


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def models_dir(root: Path) -> Path:
    """``models_eval/`` if the dataset has it, else ``models/``; a DatasetError when neither has models_info."""
    for name in ("models_eval", "models"):
        if (root / name / "models_info.json").is_file():
            return root / name
    raise DatasetError(f"{root}: expected a BOP models folder (models_eval/ or models/) with models_info.json, "
                       "found none")


def bop_catalog(root: str | Path) -> Catalog:
    """The catalog of a BOP dataset's models (cached per folder); see the module docstring."""
    return _catalog_cached(Path(root).resolve())


@functools.lru_cache(maxsize=4)
def _catalog_cached(root: Path) -> Catalog:
    folder = models_dir(root)
    info_path = folder / "models_info.json"
    info = read_json(info_path)
    if not isinstance(info, dict) or not info:
        raise DatasetError(f"{info_path}: expected an object keyed by obj_id, found {type(info).__name__}")
    classes = []
    for key in sorted(info, key=lambda k: int(k) if str(k).isdigit() else -1):
        if not str(key).isdigit():
            raise DatasetError(f"{info_path}: expected integer obj_id keys, found {key!r}")
        classes.append(_bop_class(folder, int(key), info[key], info_path))
    return Catalog(classes, folder)


def _bop_class(folder: Path, obj_id: int, record, info_path: Path) -> ObjectClass:
    name = f"obj_{obj_id:06d}"
    if not isinstance(record, dict) or "diameter" not in record:
        raise DatasetError(f"{info_path}: expected a 'diameter' (mm) for obj_id {obj_id}, found {record!r}")
    ply_path = folder / f"{name}.ply"
    model = bop.load_ply(ply_path)
    if "faces" not in model or len(model["faces"]) == 0:
        raise DatasetError(f"{ply_path}: expected a triangle mesh with faces, found none")
    vertices = np.asarray(model["pts"], dtype=np.float64) * MM
    faces = np.asarray(model["faces"], dtype=np.int64)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    points, normals = sample_model_points(mesh, MODEL_POINTS, MODEL_POINT_SEED + obj_id)
    discrete = np.asarray(record.get("symmetries_discrete", []), dtype=np.float64).reshape(-1, 4, 4).copy()
    discrete[:, :3, 3] *= MM
    continuous = []
    for sym in record.get("symmetries_continuous", []):
        axis = np.asarray(sym["axis"], dtype=np.float64)
        continuous.append((_frozen(axis / np.linalg.norm(axis)), _frozen(np.asarray(sym["offset"]) * MM)))
    return ObjectClass(
        name=name, category_id=obj_id, mesh_path=ply_path, vertices=_frozen(vertices),
        faces=np.asarray(faces), diameter=float(record["diameter"]) * MM,
        extents=_frozen(vertices.max(0) - vertices.min(0)),
        symmetries_discrete=_frozen(np.concatenate([np.eye(4)[None], discrete])),
        symmetries_continuous=tuple(continuous), model_points=_frozen(points), model_normals=_frozen(normals),
        stable_poses=_frozen(np.eye(4)[None]), stable_probs=_frozen([1.0]), sets=("bop",),
    )


def targets_file(root: Path, split: str) -> Path:
    """The split's targets file: ``{split}_targets_bop19.json``, else ``{split}_targets_bop24.json`` (BOP 24 image
    targets); for a split type such as T-LESS' ``test_primesense`` (``test_*``) without its own, the ones of
    ``test`` (the names BOP gives them). The BOP 19 name when none exists (the error names it)."""
    names = [TARGETS.format(split=s, version=v) for s in dict.fromkeys((split, split.split("_")[0]))
             for v in ("bop19", "bop24")]
    return next((root / n for n in names if (root / n).is_file()), root / names[0])


class BopDatasetReader:
    """A BOP dataset at ``root`` (``ROOT/NAME``): ``reader.catalog``, ``reader.split(name)`` of its targets."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"expected a BOP dataset folder at {self.root}, found none")
        self.bop_root = self.root
        models_dir(self.root)

    @functools.cached_property
    def catalog(self) -> Catalog:
        return bop_catalog(self.root)

    def split(self, name: str) -> BopSplitReader:
        return BopSplitReader(self, name)


class BopSplitReader(SampleSequence):
    """The targeted images of one split, in (scene_id, im_id) order; ``image_id`` = position + 1."""

    def __init__(self, reader: BopDatasetReader, split: str):
        self.reader, self.split = reader, split
        split_dir = reader.root / split
        if not split_dir.is_dir():
            have = sorted(p.name for p in reader.root.iterdir() if p.is_dir() and not p.name.startswith("models"))
            raise DatasetError(f"{reader.root}: expected a split folder {split!r}, found {have}")
        targets_path = targets_file(reader.root, split)
        targets = read_json(targets_path)
        if not isinstance(targets, list) or not targets:
            raise DatasetError(f"{targets_path}: expected a non-empty list of targets, found {targets!r}")
        self._targets: dict[tuple[int, int], dict[int, int | None]] = {}
        for t in targets:
            try:
                key = (int(t["scene_id"]), int(t["im_id"]))
                objects = self._targets.setdefault(key, {})
                if "obj_id" in t:
                    objects[int(t["obj_id"])] = int(t["inst_count"]) if "inst_count" in t else None
            except (KeyError, TypeError, ValueError) as exc:
                raise DatasetError(f"{targets_path}: expected scene_id and im_id (and obj_id, inst_count for BOP "
                                   f"19) in each target, found {t!r}") from exc
        self._scenes: dict[int, bop.SceneFiles] = {}
        for scene_id, im_id in sorted(self._targets):
            if scene_id not in self._scenes:
                scene = bop.scene_dir(reader.root, split, scene_id)
                if not scene.is_dir():
                    raise DatasetError(f"{targets_path}: a target names scene {scene_id}, but {scene} is missing")
                self._scenes[scene_id] = bop.SceneFiles(scene, need_info=False)
            files = self._scenes[scene_id]
            if im_id not in files.camera or im_id not in files.gt:
                raise DatasetError(f"{targets_path}: a target names image {im_id} of scene {scene_id}, which "
                                   f"{files.dir} does not have (scene_camera.json/scene_gt.json)")
            self._fill_counts(files, im_id, self._targets[(scene_id, im_id)])
        self.keys = sorted(self._targets)
        unknown = sorted({o for obj_ids in self._targets.values() for o in obj_ids} - set(reader.catalog.category_ids))
        if unknown:
            raise DatasetError(f"{targets_path}: targets name obj_ids {unknown} that the models "
                               f"({reader.catalog.root}) do not have; models: {list(reader.catalog.category_ids)}")

    def __getitem__(self, k: int) -> Sample:
        scene_id, im_id = self.keys[k]
        files = self._scenes[scene_id]
        cam = files.camera[im_id]
        rgb = _read_rgb(files.dir, im_id)
        depth = read_depth_png(files.dir / "depth" / f"{im_id:06d}.png", cam.get("depth_scale", 1.0))
        if rgb.shape[:2] != depth.shape:
            raise DatasetError(f"{files.dir}: image {im_id}: expected rgb and depth of one size, found rgb "
                               f"{rgb.shape[:2]} and depth {depth.shape}")
        camera = dataclasses.replace(bop.image_camera(cam, depth.shape, NEAR, FAR), world_up=False)  # no table
        wanted = self._targets[(scene_id, im_id)]
        gts = tuple(self._gt(files, im_id, g, gt) for g, gt in enumerate(files.gt[im_id])
                    if int(gt["obj_id"]) in wanted)
        return Sample(self.split, scene_id, im_id, k + 1, rgb, depth.astype(np.float32), camera, gts)

    def inst_counts(self, k: int) -> dict[int, int]:
        """The targets of image ``k``: obj_id -> how many of its instances are targets (BOP 19 ``inst_count``)."""
        return dict(self._targets[self.keys[k]])

    @staticmethod
    def _fill_counts(files, im_id: int, objects: dict[int, int | None]) -> None:
        """Complete one image's targets in place: for image targets (BOP 24: no objects named), every object
        with an instance of ``visib_fract >= TARGET_VISIB_MIN`` (every instance's object without
        ``scene_gt_info.json``); an ``inst_count`` not given: the object's instance count in the image."""
        gts = files.gt[im_id]
        infos = files.gt_info.get(im_id) if files.gt_info is not None else None
        if not objects:
            for g, gt in enumerate(gts):
                if infos is None or g >= len(infos) or float(infos[g]["visib_fract"]) >= TARGET_VISIB_MIN:
                    objects.setdefault(int(gt["obj_id"]), None)
        for obj_id, count in objects.items():
            if count is None:
                seen = [g for g, gt in enumerate(gts) if int(gt["obj_id"]) == obj_id]
                objects[obj_id] = sum(1 for g in seen if infos is None or g >= len(infos)
                                      or float(infos[g]["visib_fract"]) >= TARGET_VISIB_MIN)

    def _gt(self, files, im_id: int, gt_id: int, gt: dict) -> Truth:
        cls = self.reader.catalog.by_id(int(gt["obj_id"]))
        stem = f"{im_id:06d}_{gt_id:06d}.png"
        mask_visib = read_mask_png(files.dir / "mask_visib" / stem)
        amodal = files.dir / "mask" / stem
        mask = read_mask_png(amodal) if amodal.is_file() else None
        infos = files.gt_info.get(im_id) if files.gt_info is not None else None
        if infos is not None and gt_id < len(infos):
            visib = float(infos[gt_id]["visib_fract"])
        elif mask is not None and mask.any():
            visib = float(mask_visib.sum() / mask.sum())
        else:
            visib = 1.0 if mask_visib.any() else 0.0
        return Truth(instance_id=gt_id + 1, label=cls.name, category_id=cls.category_id,
                     T_cam_obj=bop.gt_pose(gt), visib_fract=visib,
                     mask_visib=mask_visib, mask=mask, hue=None)


def _read_rgb(scene: Path, im_id: int) -> np.ndarray:
    for folder, ext in (("rgb", "png"), ("rgb", "jpg"), ("gray", "png"), ("gray", "jpg"), ("gray", "tif")):
        path = scene / folder / f"{im_id:06d}.{ext}"
        if path.is_file():
            image = read_png(path)
            if image.ndim == 2:
                image = np.repeat(image[..., None], 3, axis=2)
            if image.dtype != np.uint8:
                image = (image / max(1, int(image.max())) * 255).astype(np.uint8)
            return np.ascontiguousarray(image[..., :3])
    raise DatasetError(f"{scene}: expected rgb/{im_id:06d}.png or .jpg (or gray/), found none")


def eval_catalog(bop_root: str | Path | None, data: str | Path | None = None) -> Catalog:
    """The catalog an evaluation scores with: the BOP dataset's models for ``bop_root``, else the one the tablesim
    dataset at ``data`` was made with (its manifest's ``catalog``), else tablesim's built-in one."""
    if bop_root is not None:
        return bop_catalog(bop_root)
    return load_catalog() if data is None else dataset_catalog(data)
