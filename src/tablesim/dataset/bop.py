"""BOP annotation files (writers) and bop_toolkit-compatible loaders.

Written under the BOP root (``DIR/bop``, see ``tablesim.dataset.files``), in millimetres as BOP requires:

- ``camera.json``: ``cx, cy, depth_scale, fx, fy, height, width``; for a camera with lens distortion also
  ``tablesim_dist_coeffs`` (OpenCV's ``[k1, k2, p1, p2, k3]``; BOP has no field for them, so the name is ours),
  which ``scene_camera.json`` then carries per image too. A pinhole camera's files have BOP's keys only.
- ``models/obj_{id:06d}.ply``: the class mesh in mm with vertex normals (binary little-endian PLY with
  ``property float x y z nx ny nz`` and ``property list uchar int vertex_indices``, the types bop_toolkit's
  ``load_ply`` reads); ``models/models_info.json``: per ``str(obj_id)`` the diameter, ``min_x/y/z``,
  ``size_x/y/z`` (mm) and BOP symmetries (discrete: flattened 4x4 with mm translations, identity omitted;
  continuous: ``{"axis", "offset" (mm)}``). BOP ``obj_id`` = tablesim category id. ``models_eval/``: the same
  files again (BOP's evaluation models; ours are the models themselves, as the toolkit's ``eval_*`` scripts read
  ``models_eval``).
- ``{split}_targets_bop19.json`` (BOP 19 localization targets: a list of ``{"im_id", "inst_count", "obj_id",
  "scene_id"}``, one per image and object with at least one instance of ``visib_fract >= TARGET_VISIB_MIN``, as the
  toolkit's ``enumerate_test_targets.py`` makes them) and ``{split}_targets_bop24.json`` (BOP 24 detection
  targets: ``{"im_id", "scene_id"}`` per image of the split), in the BOP root.
- ``{split}/{scene_id:06d}/``, keys ``str(im_id)``:
  ``scene_camera.json`` (``cam_K`` 9, ``depth_scale``, ``cam_R_w2c`` 9, ``cam_t_w2c`` 3 mm: world-to-camera in
  the OpenCV camera frame, the inverse of ``T_world_cam``; ``tablesim_appearance`` when the objects are not drawn
  in their hues: ``texture``, ``random_texture``); ``scene_gt.json`` (lists over GT ids of ``obj_id, cam_R_m2c``
  9, ``cam_t_m2c`` 3 mm; ``tablesim_appearance`` on an object that looks otherwise than its image says);
  ``scene_gt_info.json`` (``bbox_obj, bbox_visib, px_count_all, px_count_valid, px_count_visib, visib_fract``;
  boxes ``[-1, -1, -1, -1]`` when their mask is empty, as bop_toolkit's ``calc_gt_info`` writes them);
  ``scene_gt_coco.json`` (bop_toolkit's ``calc_gt_coco`` output: see :func:`scene_gt_coco`).

Differences from bop_toolkit's own ``calc_gt_info``: masks come from the renderer, not from a depth test, and
``px_count_all`` counts the amodal silhouette *inside the image* (bop_toolkit renders on a 3x larger canvas and
counts the truncated part too), so ``visib_fract`` of an object cut by the image border is larger here.

Fully symmetric objects (two continuous axes in the catalog: the sphere; :func:`canonical_obj_ids`). BOP's
``models_info`` cannot say "every rotation about the centre": the toolkit's ``get_symmetry_transformations``
takes the union of rotations about each listed axis, so a sphere estimate whose rotation differs from the
ground truth about any other axis fails MSSD/MSPD. Their rotation is therefore *canonical*: ``scene_gt.json``
stores ``cam_R_m2c`` = identity for them (the simulated rotation is kept beside it as ``tablesim_cam_R_m2c``, which
tablesim's reader uses), and tablesim's pose results write identity too (``canonical_rotation``). Results of
another method on a tablesim dataset must do the same for these obj_ids. The models' symmetries stay as they are.

Frames. Poses (``cam_R_m2c``, ``cam_t_m2c``) and ``models/`` are in the frame of each class's model file as given
(``tablesim.catalog``: ``ObjectClass.T_obj_file``; the merge turns the records' poses with
``tablesim.dataset.sample.record_in_file_frame``); for the built-in classes that is tablesim's model frame.

JSON files use bop_toolkit's ``save_json`` layout (one top-level entry per line, keys in numeric order, inner
keys sorted). All writes are atomic and deterministic. Every loader raises DatasetError naming the file when
it is missing, truncated or not in the expected form; loaders return what bop_toolkit's ``inout`` returns
(int keys, numpy arrays of the same shapes), except that ``load_ply`` gives integer faces.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from tablesim.camera import DIST_FILE_KEY
from tablesim.catalog import MODELS_INFO_FILE
from tablesim.codecs import png_to_depth_mm
from tablesim.errors import AssetError, DatasetError
from tablesim.geometry import Camera, CameraIntrinsics, invert, make_pose
from tablesim.io import atomic_write_bytes, read_json, read_png

MM_PER_M = 1000.0
INFO_TOL_MM = 1e-3  # models_info.json vs. the catalog's meshes
IGNORE_VISIB_FRACT = 0.1  # calc_gt_coco: a GT less visible than this is flagged "ignore"
NO_BBOX = [-1, -1, -1, -1]
TARGET_VISIB_MIN = 0.1  # enumerate_test_targets.py's min_visib_fract: a GT at least this visible is a target
TRUE_ROTATION_KEY = "tablesim_cam_R_m2c"
#: scene_camera.json: the image's appearance when not hue; scene_gt.json: an object's where it is not the image's
APPEARANCE_KEY = "tablesim_appearance"  # scene_gt.json: the simulated rotation of a canonical (sphere) GT


# ------------------------------------------------------------------------------------------------ helpers


def scene_dir(bop_root: str | Path, split: str, scene_id: int) -> Path:
    return Path(bop_root) / split / f"{int(scene_id):06d}"


def model_path(bop_root: str | Path, obj_id: int) -> Path:
    return Path(bop_root) / "models" / f"obj_{int(obj_id):06d}.ply"


def targets_path(bop_root: str | Path, split: str, version: str = "bop19") -> Path:
    """``{split}_targets_{version}.json`` in the BOP root (``version`` "bop19" or "bop24")."""
    return Path(bop_root) / f"{split}_targets_{version}.json"


def canonical_obj_ids(catalog) -> frozenset[int]:
    """obj_ids whose every rotation about the model origin is a symmetry (two or more continuous axes: the
    sphere); their BOP rotations are canonical (identity), see the module docstring."""
    return frozenset(int(cls.category_id) for cls in catalog if len(cls.symmetries_continuous) >= 2)


def canonical_rotation(R: np.ndarray, obj_id: int, canonical: frozenset[int]) -> np.ndarray:
    """``R`` as written in BOP files: the identity for an obj_id in ``canonical``, else ``R``."""
    return np.eye(3) if int(obj_id) in canonical else np.asarray(R, dtype=np.float64)


def canonical_pose(T: np.ndarray, obj_id: int, canonical: frozenset[int]) -> np.ndarray:
    """The 4x4 pose ``T`` with its rotation made canonical (:func:`canonical_rotation`): what BOP errors of a
    fully symmetric object compare (its centre only)."""
    T = np.asarray(T, dtype=np.float64)
    return make_pose(canonical_rotation(T[:3, :3], obj_id, canonical), T[:3, 3]) if int(obj_id) in canonical else T


def bop_json_bytes(content) -> bytes:
    """bop_toolkit's ``save_json`` layout: one top-level entry per line, int keys in numeric order."""
    if isinstance(content, dict):
        items = sorted(content.items(), key=lambda kv: (0, int(kv[0]), "") if _is_int(kv[0]) else (1, 0, str(kv[0])))
        lines = [f"  {json.dumps(str(k))}: {json.dumps(v, sort_keys=True)}" for k, v in items]
        return ("{\n" + ",\n".join(lines) + ("\n" if lines else "") + "}").encode()
    if isinstance(content, list):
        lines = [f"  {json.dumps(v, sort_keys=True)}" for v in content]
        return ("[\n" + ",\n".join(lines) + ("\n" if lines else "") + "]").encode()
    return json.dumps(content, sort_keys=True).encode()


def _is_int(key) -> bool:
    return isinstance(key, int) or (isinstance(key, str) and key.lstrip("-").isdigit())


def save_json(path: str | Path, content) -> Path:
    """Write ``content`` atomically in bop_toolkit's JSON layout."""
    return atomic_write_bytes(path, bop_json_bytes(content))


def _flat(a) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def _pose(flat, where: str) -> np.ndarray:
    T = np.asarray(flat, dtype=np.float64)
    if T.size != 16 or not np.isfinite(T).all():
        raise DatasetError(f"{where}: expected a 4x4 pose as 16 finite numbers, found {flat!r}")
    return T.reshape(4, 4)


def _get(record, key: str, where: str):
    if not isinstance(record, dict) or key not in record:
        found = sorted(record) if isinstance(record, dict) else type(record).__name__
        raise DatasetError(f"{where}: expected a key {key!r}, found {found}")
    return record[key]


# ------------------------------------------------------------------------------------------------- models


def models_info(catalog) -> dict[str, dict]:
    """BOP ``models_info`` of a catalog (mm), keyed by ``str(obj_id)``.

    Taken from the catalog's ``models_info.json`` (exact values, as made by tools/make_meshes.py) after checking
    it against the loaded meshes and symmetries; computed from the catalog where a class has no entry.
    Raises AssetError when the stored values disagree with the meshes by more than INFO_TOL_MM.
    """
    info_path = Path(catalog.root) / MODELS_INFO_FILE
    stored = {}
    if info_path.is_file():
        try:
            stored = json.loads(info_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise AssetError(f"{info_path}: expected valid JSON, found a parse error: {exc}") from exc
    out = {}
    for cls in catalog:
        computed = _computed_info(cls)
        entry = stored.get(str(cls.category_id)) if isinstance(stored, dict) else None
        if entry is None:
            out[str(cls.category_id)] = file_frame_info(computed, cls)
            continue
        _check_info(entry, computed, cls, info_path)
        out[str(cls.category_id)] = file_frame_info({k: entry[k] for k in sorted(entry)}, cls)
    return out


def file_frame_info(entry: dict, cls) -> dict:
    """A models_info ``entry`` (mm, tablesim's model frame) in the frame of the class's model file as given
    (``ObjectClass.T_obj_file``): the box corner and the symmetries' translations and offsets move; unchanged
    (the same dict) for a class whose file frame is its model frame."""
    if not cls.has_file_offset:
        return entry
    origin = np.asarray(cls.T_obj_file)[:3, 3] * MM_PER_M  # the file's origin in the model frame, mm
    out = dict(entry)
    for axis, key in enumerate(("min_x", "min_y", "min_z")):
        out[key] = float(entry[key] - origin[axis])
    if "symmetries_discrete" in entry:
        moved = []
        for flat in entry["symmetries_discrete"]:
            S = np.asarray(flat, dtype=np.float64).reshape(4, 4).copy()
            S[:3, 3] += S[:3, :3] @ origin - origin
            moved.append(_flat(S))
        out["symmetries_discrete"] = moved
    if "symmetries_continuous" in entry:
        out["symmetries_continuous"] = [{**sym, "offset": _flat(np.asarray(sym["offset"], np.float64) - origin)}
                                        for sym in entry["symmetries_continuous"]]
    return out


def _computed_info(cls) -> dict:
    lo = np.asarray(cls.vertices).min(0) * MM_PER_M
    size = np.asarray(cls.extents) * MM_PER_M
    info = {
        "diameter": float(cls.diameter * MM_PER_M),
        "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
        "size_x": float(size[0]), "size_y": float(size[1]), "size_z": float(size[2]),
    }
    discrete = []
    for S in np.asarray(cls.symmetries_discrete)[1:]:
        S = S.copy()
        S[:3, 3] *= MM_PER_M
        discrete.append(_flat(S))
    if discrete:
        info["symmetries_discrete"] = discrete
    if cls.symmetries_continuous:
        info["symmetries_continuous"] = [
            {"axis": _flat(axis), "offset": _flat(np.asarray(offset) * MM_PER_M)}
            for axis, offset in cls.symmetries_continuous
        ]
    return info


def _check_info(entry, computed: dict, cls, path: Path) -> None:
    where = f"{path}: the entry of {cls.name!r} (obj_id {cls.category_id})"
    keys = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")
    try:
        bad = [k for k in keys if abs(float(entry[k]) - computed[k]) > INFO_TOL_MM]
        disc = np.asarray(entry.get("symmetries_discrete", []), dtype=np.float64).reshape(-1, 16)
        want = np.asarray(computed.get("symmetries_discrete", []), dtype=np.float64).reshape(-1, 16)
        n_cont = len(entry.get("symmetries_continuous", []))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise AssetError(f"{where}: expected BOP model info keys {list(keys)}, found {entry!r}") from exc
    if disc.shape != want.shape or not np.allclose(disc, want, atol=INFO_TOL_MM):
        bad.append("symmetries_discrete")
    if n_cont != len(computed.get("symmetries_continuous", [])):
        bad.append("symmetries_continuous")
    if bad:
        raise AssetError(
            f"{where}: expected values matching the mesh {cls.mesh_path.name}, found differences in {bad} "
            f"(stored {[entry.get(k) for k in bad if k in keys]}, mesh {[computed[k] for k in bad if k in keys]}); "
            "regenerate the assets with tools/make_meshes.py"
        )


def ply_bytes(points_mm: np.ndarray, normals: np.ndarray, faces: np.ndarray, comment: str = "") -> bytes:
    """Binary little-endian PLY: float x y z nx ny nz per vertex, ``list uchar int vertex_indices`` faces."""
    points_mm, normals = np.asarray(points_mm, np.float64), np.asarray(normals, np.float64)
    faces = np.asarray(faces)
    header = ["ply", "format binary_little_endian 1.0"]
    if comment:
        header.append(f"comment {comment}")
    header += [
        f"element vertex {len(points_mm)}",
        *(f"property float {p}" for p in ("x", "y", "z", "nx", "ny", "nz")),
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    vertex = np.empty(len(points_mm), dtype=[("p", "<f4", 3), ("n", "<f4", 3)])
    vertex["p"], vertex["n"] = points_mm, normals
    face = np.empty(len(faces), dtype=[("c", "u1"), ("i", "<i4", 3)])
    face["c"], face["i"] = 3, faces
    return ("\n".join(header) + "\n").encode("ascii") + vertex.tobytes() + face.tobytes()


MODEL_FOLDERS = ("models", "models_eval")


def write_models(bop_root: str | Path, catalog) -> list[Path]:
    """``models/obj_{id:06d}.ply`` (mm, vertex normals) per class and ``models/models_info.json``, and the same
    files in ``models_eval/`` (the folder the toolkit's evaluation reads). Each model is in the frame of its
    model file as given (``ObjectClass.T_obj_file``), as the poses in ``scene_gt.json`` are."""
    bop_root = Path(bop_root)
    written = []
    info = bop_json_bytes(models_info(catalog))
    for cls in catalog:
        normals = np.asarray(cls.mesh.vertex_normals, dtype=np.float64)
        vertices = np.asarray(cls.vertices)
        if cls.has_file_offset:  # the model file's frame as given (T_file_obj = T_obj_file^-1)
            vertices = vertices - np.asarray(cls.T_obj_file)[:3, 3]
        data = ply_bytes(vertices * MM_PER_M, normals, cls.faces, comment=f"tablesim {cls.name} mm")
        for folder in MODEL_FOLDERS:
            written.append(atomic_write_bytes(bop_root / folder / f"obj_{int(cls.category_id):06d}.ply", data))
    for folder in MODEL_FOLDERS:
        written.append(atomic_write_bytes(bop_root / folder / "models_info.json", info))
    return written


def split_targets(records: list[dict], visib_min: float = TARGET_VISIB_MIN) -> tuple[list[dict], list[dict]]:
    """(BOP 19 targets, BOP 24 targets) of one split's records, sorted by scene_id, im_id (and obj_id)."""
    bop19, bop24 = [], []
    for r in sorted(records, key=lambda r: (int(r["scene_id"]), int(r["im_id"]))):
        scene_id, im_id = int(r["scene_id"]), int(r["im_id"])
        counts: dict[int, int] = {}
        for o in _get(r, "objects", f"record {r.get('index')}"):
            if float(o["visib_fract"]) >= visib_min:
                counts[int(o["category_id"])] = counts.get(int(o["category_id"]), 0) + 1
        bop19 += [{"im_id": im_id, "inst_count": n, "obj_id": obj_id, "scene_id": scene_id}
                  for obj_id, n in sorted(counts.items())]
        bop24.append({"im_id": im_id, "scene_id": scene_id})
    return bop19, bop24


def write_targets(bop_root: str | Path, split: str, records: list[dict]) -> list[Path]:
    """``{split}_targets_bop19.json`` and ``{split}_targets_bop24.json`` of one split (see :func:`split_targets`)."""
    bop19, bop24 = split_targets(records)
    return [save_json(targets_path(bop_root, split, "bop19"), bop19),
            save_json(targets_path(bop_root, split, "bop24"), bop24)]


# ---------------------------------------------------------------------------------------- camera and scenes


def write_camera(bop_root: str | Path, record: dict, K: np.ndarray | None = None) -> Path:
    """``camera.json`` of the dataset from one sample record (all samples share the camera); ``K`` (3, 3) the
    dataset's camera matrix instead of the record's, where each image draws its own focal length from it
    (``randomize.camera.focal``: the per-image ``cam_K`` of ``scene_camera.json`` holds what each image used)."""
    K = np.asarray(_get(record, "cam_K", "the record") if K is None else K, dtype=np.float64).reshape(3, 3)
    camera = {
        "cx": float(K[0, 2]), "cy": float(K[1, 2]), "depth_scale": float(_get(record, "depth_scale", "the record")),
        "fx": float(K[0, 0]), "fy": float(K[1, 1]),
        "height": int(_get(record, "height", "the record")), "width": int(_get(record, "width", "the record")),
        **_dist(record),
    }
    return save_json(Path(bop_root) / "camera.json", camera)


def _scene_records(records: list[dict], split: str, scene_id: int) -> list[dict]:
    out = sorted(records, key=lambda r: int(_get(r, "im_id", "a record")))
    for r in out:
        if r.get("split") != split or int(r.get("scene_id", -1)) != int(scene_id):
            raise DatasetError(
                f"expected records of {split}/{scene_id:06d}, found record {r.get('index')} of "
                f"{r.get('split')}/{r.get('scene_id')}"
            )
        gts = [int(_get(o, "gt_id", f"record {r.get('index')}")) for o in _get(r, "objects", "a record")]
        if gts != list(range(len(gts))):
            raise DatasetError(f"record {r.get('index')}: expected GT ids 0..{len(gts) - 1} in order, found {gts}")
    ids = [int(r["im_id"]) for r in out]
    if len(set(ids)) != len(ids):
        raise DatasetError(f"expected unique im_ids in {split}/{scene_id:06d}, found {ids}")
    return out


def scene_camera(record: dict) -> dict:
    T_cam_world = invert(_pose(_get(record, "T_world_cam", "a record"), f"record {record.get('index')}"))
    return {
        "cam_K": _flat(_get(record, "cam_K", "a record")),
        "cam_R_w2c": _flat(T_cam_world[:3, :3]),
        "cam_t_w2c": _flat(T_cam_world[:3, 3] * MM_PER_M),
        "depth_scale": float(_get(record, "depth_scale", "a record")),
        **_dist(record),
        **({APPEARANCE_KEY: str(record["appearance"])} if record.get("appearance") else {}),
    }


def _dist(record: dict) -> dict:
    """The lens coefficients entry of a record's camera (``{DIST_FILE_KEY: [k1, k2, p1, p2, k3]}``), or ``{}``
    for a pinhole camera (BOP has no field for them; the files of a pinhole camera keep BOP's keys only)."""
    return {DIST_FILE_KEY: _flat(record[DIST_FILE_KEY])} if record.get(DIST_FILE_KEY) else {}


def scene_gt(record: dict, canonical: frozenset[int] = frozenset()) -> list[dict]:
    """``scene_gt.json`` entries of one record; an obj_id in ``canonical`` gets ``cam_R_m2c`` = identity and its
    simulated rotation as ``tablesim_cam_R_m2c``."""
    out = []
    for o in record["objects"]:
        T = _pose(_get(o, "T_cam_obj", f"record {record.get('index')}"), f"record {record.get('index')}")
        obj_id = int(o["category_id"])
        entry = {"cam_R_m2c": _flat(canonical_rotation(T[:3, :3], obj_id, canonical)),
                 "cam_t_m2c": _flat(T[:3, 3] * MM_PER_M), "obj_id": obj_id}
        if obj_id in canonical:
            entry[TRUE_ROTATION_KEY] = _flat(T[:3, :3])
        if o.get("appearance"):
            entry[APPEARANCE_KEY] = str(o["appearance"])
        out.append(entry)
    return out


def scene_gt_info(record: dict) -> list[dict]:
    out = []
    for o in record["objects"]:
        where = f"record {record.get('index')}, gt {o.get('gt_id')}"
        n_all, n_visib = int(_get(o, "px_count_all", where)), int(_get(o, "px_count_visib", where))
        out.append({
            "bbox_obj": [int(v) for v in _get(o, "bbox_obj", where)] if n_all > 0 else list(NO_BBOX),
            "bbox_visib": [int(v) for v in _get(o, "bbox_visib", where)] if n_visib > 0 else list(NO_BBOX),
            "px_count_all": n_all,
            "px_count_valid": int(_get(o, "px_count_valid", where)),
            "px_count_visib": n_visib,
            "visib_fract": float(_get(o, "visib_fract", where)),
        })
    return out


def rle_counts(counts: str) -> list[int]:
    """Run lengths of a COCO compressed RLE string (pycocotools' ``rleFrString``, in Python).

    The runs alternate background/foreground in column-major order, starting with background; they equal
    bop_toolkit's ``binary_mask_to_rle`` counts of the same mask, without decoding the mask.
    """
    out: list[int] = []
    p, n = 0, len(counts)
    while p < n:
        x, k, more = 0, 0, True
        while more:
            if p >= n:
                raise ValueError("RLE string ends inside a number")
            c = ord(counts[p]) - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p, k = p + 1, k + 1
            if not more and c & 0x10:
                x |= -1 << (5 * k)
        if len(out) > 2:
            x += out[-2]
        out.append(x)
    return out


def scene_gt_coco(records: list[dict], categories: list[dict] | None = None, info: dict | None = None) -> dict:
    """bop_toolkit's ``calc_gt_coco`` output for one scene (bbox_type "amodal", use_all_gt).

    Images: ``id`` = im_id, ``file_name`` = ``rgb/{im_id:06d}.png`` (relative to the scene folder), width,
    height. Annotations, numbered from 1 per scene in im_id then GT order: one per GT whose visible and
    amodal masks are non-empty; ``segmentation`` = the visible mask as uncompressed RLE (as bop_toolkit writes
    it; pycocotools reads it), ``bbox`` = the amodal mask's box, ``area`` = visible pixel count, ``iscrowd`` 0,
    ``ignore`` = visib_fract < 0.1, and ``width``/``height``. Categories: one per obj_id seen unless given.
    """
    images, annotations, seen_ids = [], [], set()
    for r in records:
        im_id, W, H = int(r["im_id"]), int(r["width"]), int(r["height"])
        images.append({"id": im_id, "file_name": f"rgb/{im_id:06d}.png", "width": W, "height": H})
        for o in r["objects"]:
            where = f"record {r.get('index')}, gt {o.get('gt_id')}"
            seen_ids.add(int(o["category_id"]))
            if int(o["px_count_visib"]) < 1 or int(o["px_count_all"]) < 1:
                continue
            rle = _get(o, "rle_visib", where)
            try:
                counts = rle_counts(str(rle["counts"]))
            except (ValueError, TypeError, KeyError) as exc:
                raise DatasetError(f"{where}: expected rle_visib as compressed COCO RLE, found {rle!r}") from exc
            if sum(counts) != H * W or sum(counts[1::2]) != int(o["px_count_visib"]) or min(counts, default=0) < 0:
                raise DatasetError(f"{where}: expected rle_visib of a {H}x{W} mask with {o['px_count_visib']} "
                                   f"pixels, found {sum(counts[1::2])} pixels in {sum(counts)}")
            annotations.append({
                "id": len(annotations) + 1, "image_id": im_id, "category_id": int(o["category_id"]), "iscrowd": 0,
                "area": int(o["px_count_visib"]), "bbox": [int(v) for v in o["bbox_obj"]],
                "segmentation": {"counts": counts, "size": [H, W]}, "width": W, "height": H,
                "ignore": bool(float(o["visib_fract"]) < IGNORE_VISIB_FRACT),
            })
    if categories is None:
        categories = [{"id": i, "name": str(i), "supercategory": "tablesim"} for i in sorted(seen_ids)]
    return {
        "info": dict(info or {"description": "tablesim BOP scene", "url": "", "version": "0.1.0", "contributor": ""}),
        "licenses": [], "categories": categories, "images": images, "annotations": annotations,
    }


def write_scene(bop_root: str | Path, split: str, scene_id: int, records: list[dict],
                categories: list[dict] | None = None, canonical: frozenset[int] = frozenset()) -> list[Path]:
    """Write the four annotation files of one BOP scene from its records (any order; sorted by im_id).

    The images and masks are already in place (``write_sample``). ``categories`` (e.g.
    ``coco.coco_categories(catalog)``) name the categories in ``scene_gt_coco.json``; by default each obj_id
    present is a category named by its id, as bop_toolkit names them. ``canonical``: obj_ids whose GT rotation is
    written as the identity (:func:`canonical_obj_ids`).
    """
    records = _scene_records(records, split, scene_id)
    out = scene_dir(bop_root, split, scene_id)
    return [
        save_json(out / "scene_camera.json", {str(r["im_id"]): scene_camera(r) for r in records}),
        save_json(out / "scene_gt.json", {str(r["im_id"]): scene_gt(r, canonical) for r in records}),
        save_json(out / "scene_gt_info.json", {str(r["im_id"]): scene_gt_info(r) for r in records}),
        atomic_write_bytes(out / "scene_gt_coco.json",
                           json.dumps(scene_gt_coco(records, categories), separators=(",", ":")).encode()),
    ]


# ------------------------------------------------------------------------------------------------ loaders


def load_json(path: str | Path, keys_to_int: bool = False):
    """bop_toolkit's ``load_json``: with ``keys_to_int``, every dict key that is an integer string becomes int."""
    content = read_json(path)
    if keys_to_int:
        content = _keys_to_int(content)
    return content


def _keys_to_int(x):
    if isinstance(x, dict):
        return {(int(k) if k.lstrip("-").isdigit() else k): _keys_to_int(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_keys_to_int(v) for v in x]
    return x


def _array(value, shape: tuple[int, ...], path: Path, what: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
        ok = a.size == int(np.prod(shape)) and np.isfinite(a).all()
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise DatasetError(f"{path}: expected {what} as {int(np.prod(shape))} finite numbers, found {value!r}")
    return a.reshape(shape)


def _image_dict(content, path: Path, entry: str) -> dict:
    if not isinstance(content, dict) or not all(isinstance(k, int) for k in content):
        found = type(content).__name__ if not isinstance(content, dict) else sorted(map(str, content))[:5]
        raise DatasetError(f"{path}: expected an object keyed by image ids (integers) of {entry}, found {found}")
    return content


def load_scene_camera(path: str | Path) -> dict[int, dict]:
    """``{im_id: {"cam_K": (3, 3), "depth_scale": float, "cam_R_w2c": (3, 3), "cam_t_w2c": (3, 1) mm}}``, and
    ``DIST_FILE_KEY``: a 5-tuple (k1, k2, p1, p2, k3) where the camera has lens distortion."""
    path = Path(path)
    content = _image_dict(load_json(path, keys_to_int=True), path, "camera entries")
    for im_id, cam in content.items():
        where = f"image {im_id}"
        if not isinstance(cam, dict) or "cam_K" not in cam:
            raise DatasetError(f"{path}: expected {where} to have 'cam_K', found {cam!r}")
        cam["cam_K"] = _array(cam["cam_K"], (3, 3), path, f"cam_K of {where}")
        if "cam_R_w2c" in cam:
            cam["cam_R_w2c"] = _array(cam["cam_R_w2c"], (3, 3), path, f"cam_R_w2c of {where}")
        if "cam_t_w2c" in cam:
            cam["cam_t_w2c"] = _array(cam["cam_t_w2c"], (3, 1), path, f"cam_t_w2c of {where}")
        if "depth_scale" in cam:
            cam["depth_scale"] = float(_array(cam["depth_scale"], (1,), path, f"depth_scale of {where}")[0])
        if DIST_FILE_KEY in cam:
            cam[DIST_FILE_KEY] = tuple(_array(cam[DIST_FILE_KEY], (5,), path, f"{DIST_FILE_KEY} of {where}").tolist())
    return content


def load_scene_gt(path: str | Path) -> dict[int, list[dict]]:
    """``{im_id: [{"obj_id": int, "cam_R_m2c": (3, 3), "cam_t_m2c": (3, 1) mm}, ...]}`` (list index = GT id);
    ``tablesim_cam_R_m2c`` (3, 3) too where a canonical GT has it."""
    path = Path(path)
    content = _image_dict(load_json(path, keys_to_int=True), path, "GT lists")
    for im_id, gts in content.items():
        if not isinstance(gts, list):
            raise DatasetError(f"{path}: expected a list of GT poses for image {im_id}, found {gts!r}")
        for gt_id, gt in enumerate(gts):
            where = f"image {im_id}, gt {gt_id}"
            if not isinstance(gt, dict) or any(k not in gt for k in ("obj_id", "cam_R_m2c", "cam_t_m2c")):
                raise DatasetError(f"{path}: expected obj_id, cam_R_m2c and cam_t_m2c in {where}, found {gt!r}")
            if not isinstance(gt["obj_id"], int) or isinstance(gt["obj_id"], bool):
                raise DatasetError(f"{path}: expected an integer obj_id in {where}, found {gt['obj_id']!r}")
            gt["cam_R_m2c"] = _array(gt["cam_R_m2c"], (3, 3), path, f"cam_R_m2c of {where}")
            gt["cam_t_m2c"] = _array(gt["cam_t_m2c"], (3, 1), path, f"cam_t_m2c of {where}")
            if TRUE_ROTATION_KEY in gt:
                gt[TRUE_ROTATION_KEY] = _array(gt[TRUE_ROTATION_KEY], (3, 3), path, f"{TRUE_ROTATION_KEY} of {where}")
    return content


GT_INFO_KEYS = ("bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib", "visib_fract")


def load_scene_gt_info(path: str | Path) -> dict[int, list[dict]]:
    """``{im_id: [{"bbox_obj", "bbox_visib": [x, y, w, h], "px_count_*": int, "visib_fract": float}, ...]}``."""
    path = Path(path)
    content = _image_dict(load_json(path, keys_to_int=True), path, "GT info lists")
    for im_id, infos in content.items():
        if not isinstance(infos, list):
            raise DatasetError(f"{path}: expected a list of GT infos for image {im_id}, found {infos!r}")
        for gt_id, gi in enumerate(infos):
            if not isinstance(gi, dict) or any(k not in gi for k in GT_INFO_KEYS):
                raise DatasetError(f"{path}: expected keys {list(GT_INFO_KEYS)} in image {im_id}, gt {gt_id}, "
                                   f"found {gi!r}")
    return content


def load_depth_mm(path: str | Path, depth_scale: float) -> np.ndarray:
    """A 16-bit depth PNG as (H, W) float32 millimetres: ``value * depth_scale`` (0 = no measurement)."""
    return png_to_depth_mm(read_png(path, expect="depth"), depth_scale)


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def load_ply(path: str | Path) -> dict:
    """Read a triangle-mesh PLY (ascii or binary) as bop_toolkit's ``load_ply`` does.

    Returns ``{"pts": (n, 3) float64, "normals": (n, 3) (if present), "colors": (n, 3) (if present),
    "faces": (m, 3) int64 (if present)}``, in the file's units (mm for BOP models).
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"expected a PLY file at {path}, found none")
    data = path.read_bytes()
    try:
        return _parse_ply(data)
    except (ValueError, KeyError, IndexError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: expected a readable triangle-mesh PLY, found a corrupt file ({exc})") from exc


def _parse_ply(data: bytes) -> dict:
    end = re.search(rb"end_header\r?\n", data)
    if not data.startswith(b"ply") or end is None:
        raise ValueError("no PLY header")
    header = data[: end.start()].decode("ascii").splitlines()
    body = data[end.end():]
    fmt, elements = None, []
    for line in header[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if words[1] == "list":
                elements[-1][2].append((words[4], ("list", _PLY_TYPES[words[2]], _PLY_TYPES[words[3]])))
            else:
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"unknown PLY format {fmt!r}")
    tables = {}
    if fmt == "ascii":
        rows = body.decode("ascii").split("\n")
        pos = 0
        for name, count, props in elements:
            lines = [r.split() for r in rows[pos: pos + count]]
            pos += count
            if len(lines) != count:
                raise ValueError(f"expected {count} {name} rows, found {len(lines)}")
            tables[name] = _ascii_table(lines, props)
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        offset = 0
        for name, count, props in elements:
            dtype = []
            for pname, ptype in props:
                if isinstance(ptype, tuple):  # fixed triangles: count byte(s) then three indices
                    dtype += [(pname + "_n", order + ptype[1]), (pname, order + ptype[2], 3)]
                else:
                    dtype.append((pname, order + ptype))
            dt = np.dtype(dtype)
            if offset + dt.itemsize * count > len(body):
                raise ValueError(f"file ends inside the {name} element ({len(body)} body bytes)")
            arr = np.frombuffer(body, dtype=dt, count=count, offset=offset)
            offset += dt.itemsize * count
            for pname, ptype in props:
                if isinstance(ptype, tuple) and (arr[pname + "_n"] != 3).any():
                    raise ValueError("only triangular faces are supported")
            tables[name] = {p: arr[p] for p, _ in props}
    vertex = tables.get("vertex")
    if vertex is None or not all(k in vertex for k in ("x", "y", "z")):
        raise ValueError("no vertex element with x, y, z")
    model = {"pts": np.stack([vertex[k] for k in ("x", "y", "z")], 1).astype(np.float64)}
    if all(k in vertex for k in ("nx", "ny", "nz")):
        model["normals"] = np.stack([vertex[k] for k in ("nx", "ny", "nz")], 1).astype(np.float64)
    if all(k in vertex for k in ("red", "green", "blue")):
        model["colors"] = np.stack([vertex[k] for k in ("red", "green", "blue")], 1).astype(np.float64)
    face = tables.get("face")
    if face is not None:
        key = "vertex_indices" if "vertex_indices" in face else "vertex_index"
        faces = np.asarray(face[key], dtype=np.int64).reshape(-1, 3)
        if faces.size and (faces.min() < 0 or faces.max() >= len(model["pts"])):
            raise ValueError("face indices out of range")
        model["faces"] = faces
    return model


def _ascii_table(lines: list[list[str]], props) -> dict:
    out: dict[str, list] = {p: [] for p, _ in props}
    for words in lines:
        k = 0
        for pname, ptype in props:
            if isinstance(ptype, tuple):
                n = int(words[k])
                if n != 3:
                    raise ValueError("only triangular faces are supported")
                out[pname].append([int(w) for w in words[k + 1: k + 1 + n]])
                k += 1 + n
            else:
                out[pname].append(float(words[k]))
                k += 1
    return {p: np.asarray(v) for p, v in out.items()}


class SceneFiles:
    """One BOP scene folder's JSON files, loaded once: ``camera`` and ``gt`` by im_id, and ``gt_info`` by im_id
    (None when ``scene_gt_info.json`` is absent and not ``need_info``)."""

    def __init__(self, scene: Path, need_info: bool = True):
        self.dir = scene
        self.camera = load_scene_camera(scene / "scene_camera.json")
        self.gt = load_scene_gt(scene / "scene_gt.json")
        info = scene / "scene_gt_info.json"
        self.gt_info = load_scene_gt_info(info) if need_info or info.is_file() else None


def gt_pose(gt: dict) -> np.ndarray:
    """``T_cam_obj`` (4, 4, metres) of one ``scene_gt.json`` entry; the simulated rotation where a canonical one
    is stored (``TRUE_ROTATION_KEY``, the sphere)."""
    return make_pose(gt.get(TRUE_ROTATION_KEY, gt["cam_R_m2c"]), gt["cam_t_m2c"].ravel() * (1.0 / MM_PER_M))


def image_camera(cam: dict, shape: tuple[int, int], near: float, far: float) -> Camera:
    """The posed camera of one ``scene_camera.json`` entry for an image of ``shape`` (H, W); the world frame is
    the camera's own when the entry has no ``cam_R_w2c`` / ``cam_t_w2c`` (then ``world_up`` is False)."""
    K, (H, W) = cam["cam_K"], shape
    T_cam_world = np.eye(4)
    posed = "cam_R_w2c" in cam and "cam_t_w2c" in cam
    if posed:
        T_cam_world = make_pose(cam["cam_R_w2c"], cam["cam_t_w2c"].ravel() * (1.0 / MM_PER_M))
    intr = CameraIntrinsics.from_K(K, W, H, cam.get(DIST_FILE_KEY, ()))
    return Camera(intr, invert(T_cam_world), near, far, world_up=posed)
