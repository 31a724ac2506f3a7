"""One sample on disk: its image files in the BOP tree and its record (plain JSON, the merge's input).

A record (``records/{index:07d}.json``) holds everything the COCO and BOP annotation files need, so the
merge never re-reads images::

    {"index", "split", "split_index", "scene_id", "im_id", "width", "height",
     "rgb", "depth", "depth_clean" (or null): paths relative to the dataset root,
     "cam_K": 9 floats (row-major, px), "depth_scale": mm per depth PNG unit, "T_world_cam": 16 floats (m),
     "tablesim_dist_coeffs": OpenCV's [k1, k2, p1, p2, k3] (only for a camera with lens distortion),
     "objects": [{"gt_id", "instance_id", "label", "category_id", "name", "hue", "rgba",
                  "T_cam_obj", "T_world_obj": 16 floats each (m, row-major),
                  "px_count_all", "px_count_visib", "px_count_valid", "visib_fract",
                  "bbox_obj", "bbox_visib": [x, y, w, h] px,
                  "mask", "mask_visib": paths, "rle_visib": COCO compressed RLE {"size": [H, W], "counts": str},
                  "appearance" (only where it is not the image's: an object drawn in its hue in texture mode)}],
     "appearance": the preset's appearance, only when it is not "hue" (texture, random_texture),
     "files": {path: {"bytes": size, "sha256": hex digest}} of every image and mask written (paths as above)}

``px_count_valid`` counts amodal-mask pixels with a depth measurement (BOP's definition), on the depth as
written (after any noise). The record is written last and atomically: its presence means the sample was done,
and ``files`` tells whether its files are still intact (``sample_intact``; ``tablesim generate --resume``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tablesim.camera import DIST_FILE_KEY
from tablesim.codecs import encode_mask, write_depth_png, write_mask_png
from tablesim.dataset.files import DEPTH_SCALE, SamplePaths
from tablesim.frame import Frame
from tablesim.io import file_digest, write_json, write_png


def _flat(T: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(T, dtype=np.float64).ravel()]


def write_sample(root: Path, frame: Frame, paths: SamplePaths, depth: np.ndarray | None = None,
                 keep_clean_depth: bool = False, tinted_light: bool = False, appearance: str = "hue",
                 looks: Sequence[str] | None = None) -> dict:
    """Write a frame's images and masks under ``root`` and return its record (also written, last).

    ``depth`` is the depth to store (e.g. after sensor noise); the frame's clean depth by default.
    ``tinted_light``: the scene's lights are not white (randomized colour temperatures), so the rgb does not show
    the objects' hues as they are; the record says so (``tinted_light``) and the checker skips its hue test.
    ``appearance``: the preset's (``tablesim.appearance``), recorded as ``"appearance"`` unless it is ``hue``;
    ``looks``: each object's own (in instance order; default all ``appearance``), recorded on the objects whose
    look differs (a class without a texture in texture mode: ``"hue"``).
    """
    looks = [appearance] * len(frame.objects) if looks is None else list(looks)
    depth = frame.depth if depth is None else depth
    write_png(root / paths.rgb, frame.rgb)
    write_depth_png(root / paths.depth, depth, DEPTH_SCALE)
    clean = None
    if keep_clean_depth:
        clean = paths.depth_clean()
        write_depth_png(root / clean, frame.depth, DEPTH_SCALE)
    objects = []
    for o in frame.objects:
        gt = o.instance_id - 1
        visible, full = frame.visible_mask(o.instance_id), frame.amodal_mask(o.instance_id)
        write_mask_png(root / paths.mask(gt), full)
        write_mask_png(root / paths.mask_visib(gt), visible)
        objects.append({
            "gt_id": gt, "instance_id": o.instance_id, "label": o.label, "category_id": o.category_id,
            "name": o.name, "hue": round(float(o.hue), 6), "rgba": [round(float(c), 6) for c in o.rgba],
            "T_cam_obj": _flat(o.T_cam_obj), "T_world_obj": _flat(o.T_world_obj),
            "px_count_all": o.px_count_all, "px_count_visib": o.px_count_visib,
            "px_count_valid": int((full & (depth > 0)).sum()), "visib_fract": float(o.visib_fract),
            "bbox_obj": list(o.bbox_obj), "bbox_visib": list(o.bbox_visib),
            "mask": paths.mask(gt), "mask_visib": paths.mask_visib(gt), "rle_visib": encode_mask(visible),
            **({"appearance": looks[gt]} if looks[gt] != appearance else {}),  # fell back (absent: old bytes kept)
        })
    intr = frame.camera.intrinsics
    record = {
        "index": paths.index, "split": paths.split, "split_index": paths.split_index,
        "scene_id": paths.scene_id, "im_id": paths.im_id, "width": intr.width, "height": intr.height,
        "rgb": paths.rgb, "depth": paths.depth, "depth_clean": clean,
        "cam_K": _flat(frame.camera.K), "depth_scale": DEPTH_SCALE, "T_world_cam": _flat(frame.camera.T_world_cam),
        **({DIST_FILE_KEY: list(intr.dist)} if intr.dist else {}),  # absent for a pinhole: old bytes kept
        "depth_range": [frame.camera.near, frame.camera.far], "objects": objects,
        **({"distractors": frame.distractors} if frame.distractors else {}),  # absent without: old bytes kept
        **({"tinted_light": True} if tinted_light else {}),
        **({"appearance": appearance} if appearance != "hue" else {}),
    }
    record["files"] = {rel: file_digest(root / rel) for rel in written_files(record)}
    write_json(root / paths.record, record)
    return record


def record_in_file_frame(record: dict, catalog) -> dict:
    """``record`` with each object's ``T_cam_obj`` / ``T_world_obj`` turned into the pose of its class's model file
    as given (``ObjectClass.to_file_frame``), as COCO and BOP files store them; the record itself (unchanged, not a
    copy) when no class in it has a file offset (every built-in class)."""
    classes = {o["category_id"]: catalog.by_id(int(o["category_id"])) for o in record["objects"]}
    if not any(c.has_file_offset for c in classes.values()):
        return record
    objects = []
    for o in record["objects"]:
        cls = classes[o["category_id"]]
        objects.append({**o, **{key: _flat(cls.to_file_frame(np.reshape(o[key], (4, 4))))
                                for key in ("T_cam_obj", "T_world_obj")}})
    return {**record, "objects": objects}


def written_files(record: dict) -> list[str]:
    """The relative paths of the images and masks a record's sample wrote, in writing order."""
    files = [record["rgb"], record["depth"]] + ([record["depth_clean"]] if record.get("depth_clean") else [])
    return files + [p for o in record["objects"] for p in (o["mask"], o["mask_visib"])]


def sample_intact(root: Path, record: dict) -> bool:
    """True when every file the record lists in ``files`` is there with its recorded size and sha256 (False for a
    record without ``files``, e.g. one written by an older tablesim: it cannot be verified)."""
    files = record.get("files") if isinstance(record, dict) else None
    if not isinstance(files, dict) or not files:
        return False
    for rel, want in files.items():
        path = root / rel
        try:
            if path.stat().st_size != want["bytes"] or file_digest(path) != want:
                return False
        except (OSError, TypeError, KeyError):
            return False
    return True
