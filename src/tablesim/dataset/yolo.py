"""Export a generated dataset in the Ultralytics YOLO segmentation layout (``tablesim export yolo DIR --out YOLO``).

Layout written::

    YOLO/
      images/{split}/{scene:06d}_{im:06d}.png   hard links of the BOP rgb files (copies where linking fails)
      labels/{split}/{scene:06d}_{im:06d}.txt   one line per visible instance (an empty file: none visible)
      data.yaml                                 path, train, val (and test / other splits), names {index: name}

A label line is ``class x1 y1 x2 y2 ...``: ``class = category_id - 1`` and the polygon of the visible mask (the
COCO annotation's, exactly ``mask_visib/``), normalised by the image width and height. The polygon comes from
``cv2.findContours`` (outer contours, holes filled): its points are boundary pixel centres in OpenCV's
convention, so ``cv2.fillPoly`` of the denormalised points at the image size gives the mask back. A mask in
several parts becomes one polygon, the largest part first, the parts joined by zero-width bridges (there and
back along the same segment), as Ultralytics joins COCO segments.

``data.yaml``: ``train`` is the split named train (else the first exported one), ``val`` the split named val
(else test, else the train split: Ultralytics needs one); every exported split is also listed under its name.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import yaml
from pycocotools import mask as mask_utils

from tablesim.dataset.generate import MANIFEST
from tablesim.dataset.reader import inside
from tablesim.errors import DatasetError, TablesimError
from tablesim.io import atomic_write_bytes, read_json

DIGITS = 6  # decimals of a normalised coordinate (1e-6 of the image size)


def mask_polygon(mask: np.ndarray) -> np.ndarray:
    """One (N, 2) float polygon (x, y pixel centres) tracing the outer boundary of an (H, W) bool mask; N >= 3
    when the mask has a pixel, N = 0 when it has none. Several parts are joined into one polygon: the largest
    first, each next part entered at its point nearest the previous entry point and left there again, then the
    bridges walked back, so they enclose no area."""
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    if not m.any():
        return np.zeros((0, 2))
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    parts = [c.reshape(-1, 2).astype(np.float64) for c in contours]
    order = sorted(range(len(parts)), key=lambda k: (-cv2.contourArea(contours[k]), -len(parts[k]), k))
    parts = [parts[k] for k in order]
    entry = parts[0][0]
    if len(parts) > 1:
        entry = parts[0][int(np.argmin(np.linalg.norm(parts[0] - parts[1].mean(axis=0), axis=1)))]
    points, entries = [], []
    for part in parts:
        start = int(np.argmin(np.linalg.norm(part - entry, axis=1)))
        ring = np.roll(part, -start, axis=0)
        entry = ring[0]
        entries.append(entry)
        points.extend(ring)
        points.append(entry)  # close the part: leave it where it was entered
    points.extend(entries[-2::-1])  # walk the bridges back to the first part
    poly = np.asarray(points)
    while len(poly) < 3:  # a one- or two-pixel mask: repeat points so the line is a valid YOLO polygon
        poly = np.concatenate([poly, poly[-1:]])
    return poly


def label_line(class_index: int, polygon: np.ndarray, width: int, height: int) -> str:
    """``class x1 y1 ...`` with coordinates divided by the image size (``DIGITS`` decimals)."""
    xy = np.clip(polygon / np.array([width, height], dtype=np.float64), 0.0, 1.0)
    return " ".join([str(int(class_index)), *(f"{v:.{DIGITS}f}" for v in xy.ravel())])


def _decode(segmentation, height: int, width: int, where: str) -> np.ndarray:
    """The (H, W) bool mask of a COCO segmentation (compressed or uncompressed RLE, or polygons)."""
    if isinstance(segmentation, dict) and "counts" in segmentation:
        rle = segmentation
        if isinstance(rle["counts"], list):
            rle = mask_utils.frPyObjects(rle, height, width)
        elif isinstance(rle["counts"], str):
            rle = {"size": rle["size"], "counts": rle["counts"].encode("ascii")}
    elif isinstance(segmentation, list) and segmentation:
        rle = mask_utils.merge(mask_utils.frPyObjects(segmentation, height, width))
    else:
        raise DatasetError(f"{where}: expected a COCO segmentation (RLE or polygons), found {segmentation!r}")
    mask = mask_utils.decode(rle).astype(bool)
    if mask.shape != (height, width):
        raise DatasetError(f"{where}: expected a {height}x{width} mask, found {mask.shape[0]}x{mask.shape[1]}")
    return mask


def _link_or_copy(src: Path, dst: Path) -> None:
    """``dst`` as a hard link of ``src`` (a copy across file systems), put in place atomically."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.link")
    try:
        os.link(src, tmp)
        os.replace(tmp, dst)
    except OSError:
        Path(tmp).unlink(missing_ok=True)
        atomic_write_bytes(dst, src.read_bytes())


def _coco_files(root: Path) -> dict[str, Path]:
    manifest_path = root / MANIFEST
    if not manifest_path.is_file():
        raise DatasetError(f"{root}: expected a tablesim dataset (a folder with {MANIFEST}), found "
                           f"{'no such folder' if not root.exists() else f'no {MANIFEST}'}")
    manifest = read_json(manifest_path)
    files = manifest.get("files") if isinstance(manifest, dict) else None
    coco = files.get("coco") if isinstance(files, dict) else None
    if not isinstance(coco, dict) or not coco:
        raise DatasetError(f"{manifest_path}: expected the COCO files under files.coco (YOLO export reads them), "
                           f"found {coco!r}; generate with --format coco,bop")
    return {split: inside(root, rel, f"the COCO file of split {split!r}") for split, rel in coco.items()}


def _data_yaml(out: Path, splits: list[str], names: dict[int, str]) -> bytes:
    train = "train" if "train" in splits else splits[0]
    val = next((s for s in ("val", "test") if s in splits), train)
    data = {"path": str(out.resolve()), "train": f"images/{train}", "val": f"images/{val}"}
    for split in splits:
        data.setdefault(split, f"images/{split}")
    data["names"] = dict(sorted(names.items()))
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True).encode("utf-8")


def export_yolo(dataset: str | Path, out: str | Path, splits: list[str] | None = None) -> dict:
    """Write ``dataset``'s splits (default: all with a COCO file) to ``out`` in the Ultralytics layout (see the
    module docstring); returns ``{"splits": {split: {"images", "instances"}}, "names", "data_yaml"}``.

    Raises DatasetError when ``dataset`` is not a tablesim dataset with COCO files, a split is unknown, or
    ``out`` exists and is not an empty folder.
    """
    root, out = Path(dataset), Path(out)
    coco_files = _coco_files(root)
    wanted = list(coco_files) if not splits else list(dict.fromkeys(splits))
    unknown = [s for s in wanted if s not in coco_files]
    if unknown:
        raise DatasetError(f"{root}: expected splits among {list(coco_files)}, found {unknown}")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DatasetError(f"{out}: expected a new or empty output folder, found "
                           f"{'a file' if not out.is_dir() else 'a folder with files in it'}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        return _export(root, out, coco_files, wanted)
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, TablesimError):
            raise
        raise DatasetError(f"{root}: expected tablesim COCO files (images with scene_id, im_id, width, height; "
                           f"annotations with category_id, segmentation), found {type(exc).__name__}: {exc}") from exc
    except OSError as exc:
        raise DatasetError(f"{out}: could not write the YOLO export: {exc.strerror or exc} "
                           f"({exc.filename or out}); remove {out} and run the export again") from exc


def _export(root: Path, out: Path, coco_files: dict[str, Path], wanted: list[str]) -> dict:
    names: dict[int, str] = {}
    summary: dict[str, dict] = {}
    for split in wanted:
        data = read_json(coco_files[split])
        if not isinstance(data, dict) or not all(isinstance(data.get(k), list)
                                                 for k in ("images", "annotations", "categories")):
            raise DatasetError(f"{coco_files[split]}: expected a COCO file with images, annotations, categories")
        for cat in data["categories"]:
            names[int(cat["id"]) - 1] = str(cat["name"])
        by_image: dict[int, list[dict]] = {}
        for ann in data["annotations"]:
            by_image.setdefault(ann["image_id"], []).append(ann)
        n_inst = 0
        for image in sorted(data["images"], key=lambda im: im["id"]):
            stem = f"{int(image['scene_id']):06d}_{int(image['im_id']):06d}"
            H, W = int(image["height"]), int(image["width"])
            src = inside(root, image["file_name"], f"the rgb of image {image['id']}")
            if not src.is_file():
                raise DatasetError(f"{coco_files[split]}: image {image['id']} names {image['file_name']}, "
                                   f"found no such file")
            _link_or_copy(src, out / "images" / split / f"{stem}{src.suffix}")
            lines = []
            for ann in sorted(by_image.get(image["id"], []), key=lambda a: a["id"]):
                where = f"{coco_files[split]}: annotation {ann['id']}"
                poly = mask_polygon(_decode(ann["segmentation"], H, W, where))
                if len(poly):
                    lines.append(label_line(int(ann["category_id"]) - 1, poly, W, H))
            n_inst += len(lines)
            atomic_write_bytes(out / "labels" / split / f"{stem}.txt",
                               "".join(line + "\n" for line in lines).encode("ascii"))
        summary[split] = {"images": len(data["images"]), "instances": n_inst}
    yaml_path = atomic_write_bytes(out / "data.yaml", _data_yaml(out, wanted, names))
    return {"splits": summary, "names": names, "data_yaml": str(yaml_path)}
