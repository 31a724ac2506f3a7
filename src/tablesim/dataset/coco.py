"""COCO annotation files: one per split, built from sample records (``tablesim.dataset.sample``).

Layout of a file written by :func:`build_coco` + :func:`write_coco`::

    {"info": {...}, "licenses": [],
     "categories": [{"id": category_id (1..K), "name": class name, "supercategory": first set name}],
     "images": [{"id": record index + 1, "file_name": RGB path relative to the dataset root, "width", "height",
                 "depth_file": depth PNG path relative to the dataset root, "depth_scale": mm per PNG unit,
                 "cam_K": 3x3 (px), "T_world_cam": 4x4 (m, OpenCV camera frame),
                 "split", "scene_id", "im_id": the image's place in the BOP tree,
                 "tablesim_dist_coeffs": OpenCV's [k1, k2, p1, p2, k3], only for a camera with lens distortion,
                 "tablesim_appearance": texture | random_texture (absent: hue)}],
     "annotations": [{"id": 1.., "image_id", "category_id", "segmentation", "area", "bbox": [x, y, w, h],
                      "iscrowd": 0, "T_cam_obj": 4x4 (m), "visib_fract", "bbox_amodal": [x, y, w, h],
                      "hue", "tablesim_instance_id", "gt_id",
                      "tablesim_appearance": only where the object's look is not the image's}]}

- ``segmentation`` is the visible mask as compressed RLE (``{"size": [H, W], "counts": str}``), exactly the
  mask in ``mask_visib/``; with ``polygons=True`` it is a list of polygons instead (see :func:`mask_to_polygons`:
  exact under COCO's rasterization for masks without holes; holes are filled, so the polygon mask can be a
  superset of the true one).
- ``area`` is the visible pixel count and ``bbox`` the visible mask's box; ``bbox_amodal`` is the full
  silhouette's box (clipped to the image).
- An object with no visible pixel gets no annotation (it stays in the BOP pose ground truth).
- Records may come in any order: images are sorted by record index, annotations numbered from 1 in that
  order, then by GT id. The same records give the same bytes.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import cv2
import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO

from tablesim.camera import DIST_FILE_KEY
from tablesim.errors import DatasetError
from tablesim.io import read_json, write_json

DEFAULT_INFO = {
    "description": "tablesim synthetic RGB-D tabletop dataset",
    "url": "",
    "version": "1.0",
    "contributor": "tablesim",
}
IMAGE_KEYS = ("id", "file_name", "width", "height")
ANNOTATION_KEYS = ("id", "image_id", "category_id", "segmentation", "area", "bbox", "iscrowd")
CATEGORY_KEYS = ("id", "name")
#: How the objects look (``tablesim.appearance``): on an image when not ``hue``, on an annotation whose object
#: looks otherwise than its image says (drawn in its hue in texture mode: a class without a texture).
APPEARANCE_FIELD = "tablesim_appearance"


def appearance_of(image: dict, annotation: dict | None = None) -> str:
    """The appearance of a COCO image (``hue`` when it has no ``tablesim_appearance``) or of one annotation on it."""
    if annotation is not None and annotation.get(APPEARANCE_FIELD):
        return str(annotation[APPEARANCE_FIELD])
    return str(image.get(APPEARANCE_FIELD) or "hue")


def coco_categories(catalog) -> list[dict]:
    """COCO categories of a catalog: ``id`` = category id (1..K), ``name``, ``supercategory`` = first set."""
    return [
        {"id": int(c.category_id), "name": c.name, "supercategory": c.sets[0] if c.sets else "object"}
        for c in catalog
    ]


def mask_to_polygons(mask: np.ndarray) -> list[list[float]]:
    """COCO polygons ``[[x0, y0, x1, y1, ...], ...]`` of the outer boundaries of an (H, W) bool mask.

    The mask is upsampled 2x (nearest) and traced with ``cv2.findContours`` (external contours only,
    ``CHAIN_APPROX_SIMPLE``, which drops only collinear points). In COCO coordinates (pixel ``i`` spans
    ``[i, i+1]``) the contour then runs a quarter pixel inside the mask's outer pixel edges, so
    pycocotools' rasterization gives back exactly the mask's pixels, holes filled: holes are ignored, as
    COCO merges polygons by union and cannot cut them out. Every polygon has >= 4 points (a single pixel
    gives a square).
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    if not m.any():
        return []
    up = np.repeat(np.repeat(m, 2, axis=0), 2, axis=1)
    contours, _ = cv2.findContours(up, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    polygons = []
    for contour in contours:
        pts = contour.reshape(-1, 2).astype(np.float64)
        if len(pts) < 3:
            continue
        pts = (pts + 0.5) / 2.0  # sub-pixel centre in COCO's continuous coordinates
        polygons.append([float(v) for v in pts.ravel()])
    # deterministic order: by first point (cv2 already is deterministic; this keeps files stable across versions)
    polygons.sort(key=lambda p: (p[1], p[0], len(p)))
    return polygons


def _matrix(flat, shape: tuple[int, int], what: str, where: str) -> list[list[float]]:
    a = np.asarray(flat, dtype=np.float64)
    if a.size != shape[0] * shape[1] or not np.isfinite(a).all():
        raise DatasetError(f"{where}: expected {what} as {shape[0] * shape[1]} finite numbers, found {flat!r}")
    return [[float(v) for v in row] for row in a.reshape(shape)]


def _field(record: dict, key: str, where: str):
    if not isinstance(record, dict) or key not in record:
        found = sorted(record) if isinstance(record, dict) else type(record).__name__
        raise DatasetError(f"{where}: expected a key {key!r}, found {found}")
    return record[key]


def _image_entry(record: dict) -> dict:
    where = f"record {record.get('index')!r}"
    index = int(_field(record, "index", where))
    return {
        "id": index + 1,
        "file_name": str(_field(record, "rgb", where)),
        "width": int(_field(record, "width", where)),
        "height": int(_field(record, "height", where)),
        "depth_file": str(_field(record, "depth", where)),
        "depth_scale": float(_field(record, "depth_scale", where)),
        "cam_K": _matrix(_field(record, "cam_K", where), (3, 3), "cam_K", where),
        "T_world_cam": _matrix(_field(record, "T_world_cam", where), (4, 4), "T_world_cam", where),
        "split": str(_field(record, "split", where)),
        "scene_id": int(_field(record, "scene_id", where)),
        "im_id": int(_field(record, "im_id", where)),
        **({DIST_FILE_KEY: [float(x) for x in record[DIST_FILE_KEY]]} if record.get(DIST_FILE_KEY) else {}),
        **({"tablesim_distractors": int(record["distractors"])} if record.get("distractors") else {}),
        **({"tablesim_tinted_light": True} if record.get("tinted_light") else {}),
        **({APPEARANCE_FIELD: str(record["appearance"])} if record.get("appearance") else {}),
    }


def _annotation(obj: dict, ann_id: int, image: dict, polygons: bool, where: str) -> dict:
    rle = _field(obj, "rle_visib", where)
    size = [image["height"], image["width"]]
    if not isinstance(rle, dict) or list(rle.get("size", [])) != size or not isinstance(rle.get("counts"), str):
        raise DatasetError(f"{where}: expected rle_visib as compressed RLE of size {size}, found {rle!r}")
    area = int(_field(obj, "px_count_visib", where))
    rle_bytes = {"size": size, "counts": rle["counts"].encode("ascii")}
    if int(mask_utils.area(rle_bytes)) != area:
        raise DatasetError(
            f"{where}: expected rle_visib to hold px_count_visib = {area} pixels, "
            f"found {int(mask_utils.area(rle_bytes))}"
        )
    if polygons:
        segmentation = mask_to_polygons(mask_utils.decode(rle_bytes).astype(bool))
    else:
        segmentation = {"size": size, "counts": rle["counts"]}
    return {
        "id": ann_id,
        "image_id": image["id"],
        "category_id": int(_field(obj, "category_id", where)),
        "segmentation": segmentation,
        "area": area,
        "bbox": [int(v) for v in _field(obj, "bbox_visib", where)],
        "iscrowd": 0,
        "T_cam_obj": _matrix(_field(obj, "T_cam_obj", where), (4, 4), "T_cam_obj", where),
        "visib_fract": float(_field(obj, "visib_fract", where)),
        "bbox_amodal": [int(v) for v in _field(obj, "bbox_obj", where)],
        "hue": float(_field(obj, "hue", where)),
        "tablesim_instance_id": int(_field(obj, "instance_id", where)),
        "gt_id": int(_field(obj, "gt_id", where)),
        **({APPEARANCE_FIELD: str(obj["appearance"])} if obj.get("appearance") else {}),
    }


def build_coco(records: list[dict], catalog, root: Path | None = None, polygons: bool = False,
               info: dict | None = None) -> dict:
    """One COCO dict for ``records`` (normally one split); see the module docstring for the layout.

    ``root`` (the dataset root) is accepted for symmetry with the other writers: file names are already
    relative to it in the records, and no image is read. Raises DatasetError when a record lacks a field,
    two records share an index, or a category id is not in ``catalog``.
    """
    del root  # file names in records are relative to the dataset root already
    categories = coco_categories(catalog)
    known = {c["id"] for c in categories}
    ordered = sorted(records, key=lambda r: int(_field(r, "index", "a record")))
    images, annotations = [], []
    seen: set[int] = set()
    for record in ordered:
        image = _image_entry(record)
        if image["id"] in seen:
            raise DatasetError(f"expected one record per sample index, found index {image['id'] - 1} twice")
        seen.add(image["id"])
        images.append(image)
        objects = _field(record, "objects", f"record {image['id'] - 1}")
        for obj in sorted(objects, key=lambda o: int(_field(o, "gt_id", f"record {image['id'] - 1}"))):
            where = f"record {image['id'] - 1}, gt {obj.get('gt_id')}"
            if int(_field(obj, "px_count_visib", where)) <= 0:
                continue  # no visible pixel: no COCO annotation (the pose stays in BOP's scene_gt)
            if int(_field(obj, "category_id", where)) not in known:
                raise DatasetError(
                    f"{where}: expected a category id in {sorted(known)}, found {obj.get('category_id')!r}"
                )
            annotations.append(_annotation(obj, len(annotations) + 1, image, polygons, where))
    return {
        "info": dict(DEFAULT_INFO if info is None else info),
        "licenses": [],
        "categories": categories,
        "images": images,
        "annotations": annotations,
    }


def write_coco(path: str | Path, coco: dict) -> Path:
    """Write a COCO dict atomically (compact JSON, key order as built: deterministic bytes)."""
    return write_json(path, coco)


def _check_coco(data, path: Path) -> None:
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a COCO annotation object, found a {type(data).__name__}")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            found = type(data.get(key)).__name__ if key in data else "no such key"
            raise DatasetError(f"{path}: expected a COCO file with a list {key!r}, found {found}")
    for key, required in (("images", IMAGE_KEYS), ("annotations", ANNOTATION_KEYS), ("categories", CATEGORY_KEYS)):
        ids = []
        for k, entry in enumerate(data[key]):
            if not isinstance(entry, dict) or any(r not in entry for r in required):
                found = sorted(entry) if isinstance(entry, dict) else type(entry).__name__
                raise DatasetError(f"{path}: expected {key}[{k}] to have keys {list(required)}, found {found}")
            if not isinstance(entry["id"], int) or isinstance(entry["id"], bool):
                raise DatasetError(f"{path}: expected an integer id in {key}[{k}], found {entry['id']!r}")
            ids.append(entry["id"])
        if len(set(ids)) != len(ids):
            raise DatasetError(f"{path}: expected unique {key} ids, found repeats")
    image_ids = {im["id"] for im in data["images"]}
    category_ids = {c["id"] for c in data["categories"]}
    for ann in data["annotations"]:
        if not all(isinstance(ann[k], int) for k in ("image_id", "category_id")):
            raise DatasetError(f"{path}: expected integer image_id and category_id in annotation {ann['id']}")
        if ann["image_id"] not in image_ids or ann["category_id"] not in category_ids:
            raise DatasetError(
                f"{path}: expected annotation {ann['id']} to name a listed image and category, "
                f"found image_id {ann['image_id']!r}, category_id {ann['category_id']!r}"
            )


def load_coco(path: str | Path) -> COCO:
    """Load a COCO annotation file into ``pycocotools.coco.COCO``.

    Raises DatasetError naming the file when it is missing, not valid JSON, or not a COCO file (missing
    ``images``/``annotations``/``categories`` or their required keys, repeated ids, dangling references).
    """
    path = Path(path)
    data = read_json(path)
    _check_coco(data, path)
    coco = COCO()
    coco.dataset = data
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints progress
        coco.createIndex()
    return coco
