"""Checks of the BOP tree's own files: ``camera.json``, ``models/models_info.json`` and the ``obj_*.ply``
models, and per scene ``scene_camera.json``, ``scene_gt.json``, ``scene_gt_info.json`` and
``scene_gt_coco.json`` (parsing, keys, agreement with the camera, the catalog and the masks)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.distance import pdist

from tablesim.camera import DIST_FILE_KEY
from tablesim.codecs import uncompressed_rle
from tablesim.dataset.bop import (
    IGNORE_VISIB_FRACT,
    load_json,
    load_ply,
    load_scene_camera,
    load_scene_gt,
    load_scene_gt_info,
    models_info,
)
from tablesim.dataset.check.content import sample_surface
from tablesim.dataset.check.images import ImageView, Model, Models, Sensor, depth_scale_ok
from tablesim.dataset.check.report import Problems, Tally
from tablesim.dataset.check.values import (
    TOL_K,
    TOL_MODEL_MM,
    array,
    box,
    differs,
    differs_lens,
    few,
    integer,
    is_rotation,
    lens_coefficients,
    number,
)
from tablesim.dataset.files import BOP_DIR
from tablesim.errors import TablesimError
from tablesim.io import read_json

CAMERA_KEYS = ("cx", "cy", "depth_scale", "fx", "fy", "height", "width")
SCENE_CAMERA_KEYS = ("cam_K", "cam_R_w2c", "cam_t_w2c", "depth_scale")
MODEL_INFO_KEYS = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")
REPROJECTION_VERTICES = 500  # deterministic subset of each model's vertices


def check_camera(problems: Problems, sensor: Sensor) -> dict | None:
    """``camera.json``, also against the manifest config's camera; with ``K`` (3, 3), ``shape`` (H, W) and ``dist``
    (the lens's OpenCV coefficients, ``()`` for a pinhole) added, or None when unusable."""
    rel = f"{BOP_DIR}/camera.json"
    cam = read_json(problems.root / rel)
    if not isinstance(cam, dict) or any(number(cam.get(k)) is None for k in CAMERA_KEYS):
        problems.add(rel, f"expected numbers {list(CAMERA_KEYS)}, found {cam!r}")
        return None
    if integer(cam["width"]) is None or integer(cam["height"]) is None or cam["width"] < 1 or cam["height"] < 1:
        problems.add(rel, f"expected a positive integer width and height, found {cam['width']!r}, "
                          f"{cam['height']!r}")
        return None
    depth_scale_ok(problems, rel, cam["depth_scale"], "depth_scale")
    dist = lens_coefficients(cam.get(DIST_FILE_KEY))
    if dist is None:
        problems.add(rel, f"expected {DIST_FILE_KEY} as OpenCV's 5 lens coefficients [k1, k2, p1, p2, k3], found "
                          f"{cam[DIST_FILE_KEY]!r}")
        return None
    intr = sensor.intrinsics
    if intr is not None:
        want = {"width": intr.width, "height": intr.height, "fx": intr.fx, "fy": intr.fy, "cx": intr.cx,
                "cy": intr.cy}
        bad = {k: cam[k] for k, v in want.items() if abs(cam[k] - v) > TOL_K}
        if bad:
            problems.add(rel, f"expected the camera of the manifest's config {want}, found {bad}")
        if differs_lens(dist, intr.dist):
            problems.add(rel, f"expected the lens of the manifest's config, {DIST_FILE_KEY} = {list(intr.dist)}, "
                              f"found {list(dist)}")
    return {**cam, "K": np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]]),
            "shape": (int(cam["height"]), int(cam["width"])), "dist": dist}


def check_models(problems: Problems, tally: Tally, catalog, models: Models) -> None:
    """``models_info.json`` (against the catalog when it loaded) and every model it lists, filling ``models``."""
    rel = f"{BOP_DIR}/models/models_info.json"
    info = load_json(problems.root / rel, keys_to_int=True)
    if not isinstance(info, dict) or not all(isinstance(k, int) for k in info):
        problems.add(rel, f"expected an object keyed by obj_id, found {type(info).__name__}")
        return
    models.info = info
    if catalog is not None:
        check_catalog_models(problems, rel, catalog, info)
    listed = set()
    for obj_id, entry in sorted(info.items()):
        ply_rel = f"{BOP_DIR}/models/obj_{obj_id:06d}.ply"
        listed.add(Path(ply_rel).name)
        if not isinstance(entry, dict) or any(number(entry.get(k)) is None for k in MODEL_INFO_KEYS):
            problems.add(rel, f"expected numbers {list(MODEL_INFO_KEYS)} for obj_id {obj_id}, found {entry!r}")
            entry = None
        else:
            check_symmetries(problems, rel, obj_id, entry)
        models.by_id[obj_id] = None
        models.by_id[obj_id] = check_model(problems, tally, ply_rel, obj_id, entry)
    stray = sorted(p.name for p in (problems.root / BOP_DIR / "models").glob("*.ply") if p.name not in listed)
    if stray:
        problems.add(rel, f"does not list the models {few(stray)}")


def check_catalog_models(problems: Problems, rel: str, catalog, info: dict) -> None:
    """``models_info.json`` (keyed by int obj_id) lists the catalog's objects with the catalog's model info."""
    if sorted(info) != sorted(catalog.category_ids):
        problems.add(rel, f"expected the obj_ids of the catalog {list(catalog.category_ids)}, "
                          f"found {sorted(info)}")
    try:
        want = {int(k): v for k, v in models_info(catalog).items()}
    except TablesimError:
        want = {}
    for obj_id in sorted(set(want) & set(info)):
        diff = differs(info[obj_id], want[obj_id])
        if diff:
            problems.add(rel, f"expected the entry of obj_id {obj_id} to equal the catalog's model info, found "
                              f"a difference at {diff}")


def check_model(problems: Problems, tally: Tally, ply_rel: str, obj_id: int, entry: dict | None) -> Model | None:
    """One ``obj_*.ply`` (against its models_info ``entry`` when usable); the :class:`Model` or None."""
    model = problems.guarded(ply_rel, load_ply, problems.root / ply_rel)
    if model is None:
        return None
    tally.checked["files"] += 1
    pts = model["pts"]
    if len(pts) == 0 or not np.isfinite(pts).all():
        problems.add(ply_rel, f"expected finite vertices, found {len(pts)} vertices with non-finite values")
        return None
    if entry is not None:
        check_model_info(problems, ply_rel, obj_id, pts, entry)
    idx = np.unique(np.linspace(0, len(pts) - 1, min(len(pts), REPROJECTION_VERTICES)).round().astype(int))
    return Model(pts[idx], float(np.linalg.norm(pts, axis=1).max()), sample_surface(pts, model.get("faces")))


def check_symmetries(problems: Problems, rel: str, obj_id: int, entry: dict) -> None:
    """A models_info entry's ``symmetries_discrete`` (4x4 rigid) and ``symmetries_continuous`` ({axis, offset})."""
    disc = entry.get("symmetries_discrete", [])
    for S in disc if isinstance(disc, list) else [disc]:
        a = array(S, 16)
        if a is None or not is_rotation(a.reshape(4, 4)[:3, :3]):
            problems.add(rel, f"expected symmetries_discrete of obj_id {obj_id} as 4x4 rigid transforms, found "
                              f"{S!r}")
            return
    cont = entry.get("symmetries_continuous", [])
    for c in cont if isinstance(cont, list) else [cont]:
        if not isinstance(c, dict) or array(c.get("axis"), 3) is None or array(c.get("offset"), 3) is None:
            problems.add(rel, f"expected symmetries_continuous of obj_id {obj_id} as {{axis, offset}}, found "
                              f"{c!r}")
            return


def check_model_info(problems: Problems, ply_rel: str, obj_id: int, pts: np.ndarray, entry: dict) -> None:
    """The box and diameter of the model's (N, 3) mm vertices ``pts`` against its models_info ``entry``."""
    lo, size = pts.min(0), pts.max(0) - pts.min(0)
    want = np.array([entry[k] for k in ("min_x", "min_y", "min_z")] + [entry[k] for k in ("size_x", "size_y",
                                                                                            "size_z")])
    have = np.concatenate([lo, size])
    if not np.allclose(have, want, atol=TOL_MODEL_MM):
        problems.add(ply_rel, f"expected the box of models_info.json obj_id {obj_id} (min, size in mm) "
                              f"{np.round(want, 3).tolist()}, found {np.round(have, 3).tolist()} (wrong units?)")
        return
    try:
        hull = pts[ConvexHull(pts).vertices] if len(pts) > 4 else pts
    except Exception:  # degenerate (flat) model: use every vertex
        hull = pts
    diameter = float(pdist(hull).max()) if len(hull) > 1 else 0.0
    if abs(diameter - entry["diameter"]) > TOL_MODEL_MM:
        problems.add(ply_rel, f"expected the diameter of models_info.json obj_id {obj_id}, "
                              f"{entry['diameter']:.3f} mm, found {diameter:.3f} mm")


def load_scene_files(problems: Problems, tally: Tally, catalog, sdir: str):
    """(scene_camera, scene_gt, scene_gt_info, (images, annotations) of scene_gt_coco) of a scene folder, each
    None when it does not load."""
    root = problems.root
    cams = problems.guarded(f"{sdir}/scene_camera.json", load_scene_camera, root / sdir / "scene_camera.json")
    gts = problems.guarded(f"{sdir}/scene_gt.json", load_scene_gt, root / sdir / "scene_gt.json")
    infos = problems.guarded(f"{sdir}/scene_gt_info.json", load_scene_gt_info, root / sdir / "scene_gt_info.json")
    gcoco = problems.guarded(f"{sdir}/scene_gt_coco.json", load_scene_gt_coco, problems, tally, catalog, sdir)
    for content in (cams, gts, infos):
        if content is not None:
            tally.checked["files"] += 1
    return cams, gts, infos, gcoco


def load_scene_gt_coco(problems: Problems, tally: Tally, catalog, sdir: str):
    """A scene's ``scene_gt_coco.json`` as (image id -> image, image id -> annotations), or None."""
    rel = f"{sdir}/scene_gt_coco.json"
    data = read_json(problems.root / rel)
    if not isinstance(data, dict) or not all(isinstance(data.get(k), list) for k in
                                             ("images", "annotations", "categories")):
        found = sorted(data) if isinstance(data, dict) else type(data).__name__
        problems.add(rel, f"expected a COCO object with lists images, annotations and categories, found {found}")
        return None
    tally.checked["files"] += 1
    images, anns, ids = {}, defaultdict(list), set()
    for img in data["images"]:
        if not isinstance(img, dict) or any(k not in img for k in ("id", "file_name", "width", "height")):
            problems.add(rel, f"expected images with id, file_name, width and height, found {img!r:.200}")
            return None
        images[img["id"]] = img
    for ann in data["annotations"]:
        keys = ("id", "image_id", "category_id", "segmentation", "area", "bbox", "iscrowd")
        if not isinstance(ann, dict) or any(k not in ann for k in keys):
            problems.add(rel, f"expected annotations with keys {list(keys)}, found {ann!r:.200}")
            return None
        if ann["id"] in ids:
            problems.add(rel, f"expected unique annotation ids, found id {ann['id']!r} twice")
        ids.add(ann["id"])
        anns[ann["image_id"]].append(ann)
    cat_ids = {c.get("id") for c in data["categories"] if isinstance(c, dict)}
    if catalog is not None and not cat_ids <= set(catalog.category_ids):
        problems.add(rel, f"expected category ids of the catalog, found {sorted(cat_ids, key=str)}")
    stray = sorted(set(anns) - set(images), key=str)
    if stray:
        problems.add(rel, f"expected annotations of listed images, found image_ids {few(stray)}")
    return images, anns


def scaled_focal(K: np.ndarray, base: np.ndarray, focal: tuple[float, float]) -> bool:
    """Whether ``K`` is ``base`` with fx and fy scaled by one factor within ``focal`` (principal point kept)."""
    factor = K[0, 0] / base[0, 0]
    want = base.copy()
    want[0, 0], want[1, 1] = base[0, 0] * factor, base[1, 1] * factor
    return bool(focal[0] - 1e-9 <= factor <= focal[1] + 1e-9 and np.allclose(K, want, atol=TOL_K))


def check_scene_camera(problems: Problems, rel: str, im: int, cam: dict, camera: dict | None):
    """Image ``im``'s ``scene_camera.json`` entry (against ``camera.json`` when it loaded): its (3, 3) cam_K,
    depth_scale (None when not sane) and lens coefficients (``()``: none)."""
    missing = [k for k in SCENE_CAMERA_KEYS if k not in cam]
    if missing:
        problems.add(rel, f"image {im}: expected the keys {list(SCENE_CAMERA_KEYS)}, missing {missing}")
    K, scale = cam["cam_K"], cam.get("depth_scale")
    if not depth_scale_ok(problems, rel, scale, f"image {im}: depth_scale"):
        scale = None
    if "cam_R_w2c" in cam and not is_rotation(cam["cam_R_w2c"]):
        problems.add(rel, f"image {im}: expected cam_R_w2c to be a rotation, found "
                          f"{cam['cam_R_w2c'].ravel().tolist()}")
    if camera is not None:
        focal = camera.get("focal")
        if focal is None and not np.allclose(K, camera["K"], atol=TOL_K):
            problems.add(rel, f"image {im}: expected cam_K equal to camera.json's {camera['K'].ravel().tolist()}, "
                              f"found {K.ravel().tolist()}")
        elif focal is not None and not scaled_focal(K, camera["K"], focal):
            problems.add(rel, f"image {im}: expected cam_K to be camera.json's {camera['K'].ravel().tolist()} with fx "
                              f"and fy scaled by one factor in {list(focal)} (the preset's randomize.camera.focal), "
                              f"found {K.ravel().tolist()}")
        if scale is not None and abs(scale - camera["depth_scale"]) > 1e-12:
            problems.add(rel, f"image {im}: expected depth_scale {camera['depth_scale']} (camera.json's), "
                              f"found {scale}")
    dist = tuple(cam.get(DIST_FILE_KEY, ()))  # the loader checked its 5 numbers
    dist = dist if any(dist) else ()
    if camera is not None and differs_lens(dist, camera["dist"]):
        problems.add(rel, f"image {im}: expected {DIST_FILE_KEY} equal to camera.json's {list(camera['dist'])}, "
                          f"found {list(dist)}")
    return K, scale, dist


def check_gt_coco(problems: Problems, view: ImageView, gcoco, info_list, gt_list) -> None:
    """An image's entry and annotations in ``scene_gt_coco.json`` against ``scene_gt_info.json``, ``scene_gt.json``
    and the ``mask_visib`` PNGs."""
    P = view.P
    images, anns = gcoco
    rel = f"{P.scene_dir}/scene_gt_coco.json"
    img = images.get(P.im_id)
    if img is None:
        return  # reported with the scene's image list
    want_img = {"file_name": f"rgb/{P.im_id:06d}.png"}
    if view.shape is not None:
        want_img.update(width=view.shape[1], height=view.shape[0])
    bad = {k: img.get(k) for k, v in want_img.items() if img.get(k) != v}
    if bad:
        problems.add(rel, f"image {P.im_id}: expected {want_img}, found {bad}")
    if info_list is None:
        return
    visible = [gt for gt, gi in enumerate(info_list)
               if (integer(gi.get("px_count_visib")) or 0) > 0 and (integer(gi.get("px_count_all")) or 0) > 0]
    mine = anns.get(P.im_id, [])
    if len(mine) != len(visible):
        problems.add(rel, f"image {P.im_id}: expected one annotation per GT with visible pixels ({len(visible)}), "
                          f"found {len(mine)}")
        return
    for ann, gt in zip(mine, visible):
        check_gt_coco_annotation(problems, view, rel, img, ann, gt, info_list[gt], gt_list)


def check_gt_coco_annotation(problems: Problems, view: ImageView, rel: str, img: dict, ann: dict, gt: int,
                             info: dict, gt_list) -> None:
    """One ``scene_gt_coco.json`` annotation of GT ``gt`` against its ``scene_gt_info.json`` entry ``info``."""
    P = view.P
    where = f"annotation {ann['id']} (image {P.im_id}, gt {gt})"
    if ann["area"] != info["px_count_visib"] or box(ann["bbox"]) != box(info["bbox_obj"]):
        problems.add(rel, f"{where}: expected area {info['px_count_visib']} and the amodal bbox "
                          f"{info['bbox_obj']} of scene_gt_info.json, found {ann['area']!r}, {ann['bbox']!r}")
    if gt_list is not None and gt < len(gt_list) and ann["category_id"] != gt_list[gt]["obj_id"]:
        problems.add(rel, f"{where}: expected category_id = obj_id {gt_list[gt]['obj_id']}, found "
                          f"{ann['category_id']!r}")
    visib = view.cache.get(P.mask_visib(gt))
    if (ann.get("width"), ann.get("height")) != (img["width"], img["height"]):
        problems.add(rel, f"{where}: expected width, height {img['width']}, {img['height']} (the image's), found "
                          f"{ann.get('width')!r}, {ann.get('height')!r}")
    vf = number(info.get("visib_fract"))
    if vf is not None and ann.get("ignore") is not bool(vf < IGNORE_VISIB_FRACT):
        problems.add(rel, f"{where}: expected ignore = visib_fract < {IGNORE_VISIB_FRACT} = "
                          f"{bool(vf < IGNORE_VISIB_FRACT)}, found {ann.get('ignore')!r}")
    segm = ann["segmentation"]
    if not isinstance(segm, dict) or segm.get("size") != [img["height"], img["width"]]:
        problems.add(rel, f"{where}: expected an uncompressed RLE of size [{img['height']}, {img['width']}], "
                          f"found {segm!r:.120}")
    elif visib is not None and segm.get("counts") != uncompressed_rle(visib)["counts"]:
        problems.add(rel, f"{where}: expected the segmentation to be the uncompressed RLE of "
                          f"{P.mask_visib(gt)}, found a different mask")
