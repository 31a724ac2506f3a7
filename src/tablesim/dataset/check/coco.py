"""Checks of each split's COCO file: it loads in pycocotools, its categories are the catalog's, its images sit
where the file plan puts them with BOP's camera, and each annotation's mask, area, box, class and pose agree with
the BOP ground truth of the same object."""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np

from tablesim.camera import DIST_FILE_KEY
from tablesim.codecs import decode_segmentation
from tablesim.dataset.bop import TRUE_ROTATION_KEY
from tablesim.dataset.check.content import check_hue
from tablesim.dataset.check.images import ImageView, decode_once, depth_scale_ok
from tablesim.dataset.check.report import Problems, Tally
from tablesim.dataset.check.values import (
    TOL_FRACTION,
    TOL_K,
    TOL_POSE_R,
    TOL_POSE_T_MM,
    array,
    box,
    differs_lens,
    fill_holes,
    integer,
    is_rotation,
    lens_coefficients,
    mask_box,
    number,
)
from tablesim.dataset.coco import appearance_of, load_coco
from tablesim.dataset.files import SamplePaths
from tablesim.errors import DatasetError
from tablesim.io import read_json

COCO_IMAGE_KEYS = ("id", "file_name", "width", "height", "depth_file", "depth_scale", "cam_K", "T_world_cam",
                   "split", "scene_id", "im_id")


@dataclass
class Coco:
    """A split's COCO file as the checks use it."""

    rel: str
    coco: object | None  # pycocotools COCO when it loaded
    images: dict[tuple[int, int], dict] = field(default_factory=dict)  # (scene_id, im_id) -> image
    anns: dict[int, list[dict]] = field(default_factory=lambda: defaultdict(list))  # image id -> annotations
    n_images: int = 0
    per_category: Counter = field(default_factory=Counter)


def read_coco(problems: Problems, tally: Tally, catalog, split: str, rel: str) -> Coco | None:
    """The COCO file ``rel`` of ``split`` with its images and annotations indexed; None when unreadable."""
    path = problems.root / rel
    coco = None
    try:
        coco = load_coco(path)
        data = coco.dataset
    except DatasetError as exc:
        problems.fail(rel, exc)
        try:
            data = read_json(path)  # checks of what is there go on without pycocotools
        except DatasetError:
            return None
        if not isinstance(data, dict) or not all(isinstance(data.get(k), list) for k in
                                                 ("images", "annotations", "categories")):
            return None
    out = Coco(rel, coco)
    check_categories(problems, catalog, rel, data["categories"])
    seen_img = index_images(problems, out, split, data["images"])
    index_annotations(problems, out, seen_img, data["annotations"])
    tally.coco_visible.update(out.per_category)
    return out


def new_id(problems: Problems, rel: str, noun: str, k: int, value, seen: set) -> bool:
    """Whether ``value``, the id of the ``k``-th ``noun`` (image / annotation), is an integer >= 1 not seen before
    (then it is added to ``seen``); else the problem is added."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        problems.add(rel, f"expected {noun}s[{k}] to have an integer id >= 1, found {value!r}")
        return False
    if value in seen:
        problems.add(rel, f"expected unique {noun} ids, found id {value!r} twice")
        return False
    seen.add(value)
    return True


def index_images(problems: Problems, out: Coco, split: str, images: list) -> set:
    """Index the well-formed ``images`` of ``out`` by (scene_id, im_id); the ids seen."""
    rel = out.rel
    seen_img = set()
    for k, img in enumerate(images):
        if not isinstance(img, dict) or any(key not in img for key in COCO_IMAGE_KEYS):
            found = sorted(img) if isinstance(img, dict) else type(img).__name__
            problems.add(rel, f"expected images[{k}] to have keys {list(COCO_IMAGE_KEYS)}, found {found}")
            continue
        if not new_id(problems, rel, "image", k, img["id"], seen_img):
            continue
        out.n_images += 1
        if img["split"] != split:
            problems.add(rel, f"image {img['id']}: expected split {split!r}, found {img['split']!r}")
        key = (integer(img["scene_id"]), integer(img["im_id"]))
        if None in key or integer(img["width"]) is None or integer(img["height"]) is None:
            problems.add(rel, f"image {img['id']}: expected integer scene_id, im_id, width and height, found "
                              f"{img['scene_id']!r}, {img['im_id']!r}, {img['width']!r}, {img['height']!r}")
            continue
        if key in out.images:
            problems.add(rel, f"image {img['id']}: expected one image per BOP scene/im_id, found scene {key[0]} "
                              f"image {key[1]} also as image {out.images[key]['id']}")
            continue
        out.images[key] = img
    return seen_img


def index_annotations(problems: Problems, out: Coco, seen_img: set, annotations: list) -> None:
    """Index the well-formed ``annotations`` of ``out`` by image id and count them per category."""
    rel = out.rel
    seen_ann = set()
    for k, ann in enumerate(annotations):
        if not isinstance(ann, dict) or "id" not in ann or "image_id" not in ann:
            problems.add(rel, f"expected annotations[{k}] to have an id and an image_id, found {ann!r:.200}")
            continue
        if not new_id(problems, rel, "annotation", k, ann["id"], seen_ann):
            continue
        if ann["image_id"] not in seen_img:
            problems.add(rel, f"annotation {ann['id']}: expected an image_id of a listed image, found "
                              f"{ann['image_id']!r}")
            continue
        out.anns[ann["image_id"]].append(ann)
        out.per_category[ann.get("category_id")] += 1


def check_categories(problems: Problems, catalog, rel: str, categories: list) -> None:
    """COCO categories: the catalog's (id, name) pairs (when it loaded), ids 1..K."""
    have = [(c.get("id"), c.get("name")) if isinstance(c, dict) else c for c in categories]
    if catalog is not None:
        want = [(c.category_id, c.name) for c in catalog]
        if sorted(have, key=str) != sorted(want, key=str):
            problems.add(rel, f"expected the categories (id, name) of the catalog {want}, found {have}")
    ids = sorted(c[0] for c in have if isinstance(c, tuple) and isinstance(c[0], int))
    if ids != list(range(1, len(categories) + 1)):
        problems.add(rel, f"expected category ids 1..{len(categories)}, found {ids}")


def check_coco_image(problems: Problems, rel: str, img: dict, P: SamplePaths, cam: dict | None, camera, K, scale,
                     dist=None):
    """A COCO image against the file plan and BOP's camera (``camera.json``, the scene_camera entry ``cam``, the
    (3, 3) ``K``, depth ``scale`` and lens coefficients ``dist`` so far, None: unknown); (K, scale, dist)
    completed from the image where BOP had none."""
    where = f"image {img['id']} ({P.split} scene {P.scene_id} im {P.im_id})"
    for key, want in (("file_name", P.rgb), ("depth_file", P.depth)):
        if img[key] != want:
            problems.add(rel, f"{where}: expected {key} {want!r} (images are stored once, in the BOP tree), found "
                              f"{img[key]!r}")
    if camera is not None and (img["height"], img["width"]) != camera["shape"]:
        problems.add(rel, f"{where}: expected width x height {camera['shape'][1]}x{camera['shape'][0]} "
                          f"(camera.json), found {img['width']!r}x{img['height']!r}")
    cK = array(img["cam_K"], 9)
    if cK is None:
        problems.add(rel, f"{where}: expected cam_K as a 3x3 matrix, found {img['cam_K']!r}")
    elif K is not None and not np.allclose(cK.reshape(3, 3), K, atol=TOL_K):
        problems.add(rel, f"{where}: expected cam_K equal to BOP's {np.asarray(K).ravel().tolist()}, "
                          f"found {cK.tolist()}")
    elif K is None:
        K = cK.reshape(3, 3)
    if depth_scale_ok(problems, rel, img["depth_scale"], f"{where}: depth_scale"):
        if scale is not None and abs(img["depth_scale"] - scale) > 1e-12:
            problems.add(rel, f"{where}: expected depth_scale {scale} (BOP's), found {img['depth_scale']}")
        scale = img["depth_scale"] if scale is None else scale
    check_camera_pose(problems, rel, where, img, cam)
    cdist = lens_coefficients(img.get(DIST_FILE_KEY))
    if cdist is None:
        problems.add(rel, f"{where}: expected {DIST_FILE_KEY} as OpenCV's 5 lens coefficients, found "
                          f"{img[DIST_FILE_KEY]!r}")
    elif dist is not None and differs_lens(cdist, dist):
        problems.add(rel, f"{where}: expected {DIST_FILE_KEY} equal to BOP's {list(dist)}, found {list(cdist)}")
    elif dist is None:
        dist = cdist
    return K, scale, dist


def check_camera_pose(problems: Problems, rel: str, where: str, img: dict, cam: dict | None) -> None:
    """A COCO image's T_world_cam (m) is rigid and inverts the scene_camera entry's cam_R_w2c/cam_t_w2c (mm)."""
    T = array(img["T_world_cam"], 16)
    if T is None or not is_rotation(T.reshape(4, 4)[:3, :3]):
        problems.add(rel, f"{where}: expected T_world_cam as a 4x4 rigid transform, found {img['T_world_cam']!r}")
    elif cam is not None and "cam_R_w2c" in cam and "cam_t_w2c" in cam:
        T = T.reshape(4, 4)
        R_w2c, t_w2c = T[:3, :3].T, -T[:3, :3].T @ T[:3, 3] * 1000.0
        if (not np.allclose(R_w2c, cam["cam_R_w2c"], atol=TOL_POSE_R)
                or not np.allclose(t_w2c, cam["cam_t_w2c"].ravel(), atol=TOL_POSE_T_MM)):
            problems.add(rel, f"{where}: expected T_world_cam to be the inverse of scene_camera.json's "
                              f"cam_R_w2c/cam_t_w2c, found a different camera pose")


@dataclass(frozen=True)
class AnnotationContext:
    """What an image's annotation checks compare with: its COCO file and image, the number of GTs (None:
    unknown), its scene_gt_info and scene_gt lists (None when missing), the catalog's category ids (None: no
    catalog) and whether the masks were written as polygons."""

    coco: Coco
    img: dict
    n_gt: int | None
    info_list: list | None
    gt_list: list | None
    cat_ids: set | None
    polygons: bool


def check_annotations(problems: Problems, tally: Tally, ctx: AnnotationContext, anns: list,
                      view: ImageView) -> None:
    """An image's COCO annotations: one per visible object, each agreeing with that object's BOP files."""
    rel, img, n_gt = ctx.coco.rel, ctx.img, ctx.n_gt
    by_gt: dict[int, dict] = {}
    for ann in anns:
        tally.checked["annotations"] += 1
        gt = integer(ann.get("gt_id"))
        where = f"annotation {ann['id']} (image {img['id']}, gt {ann.get('gt_id')})"
        if gt is None or gt < 0 or (n_gt is not None and gt >= n_gt):
            problems.add(rel, f"{where}: expected a gt_id of the image's objects 0..{(n_gt or 0) - 1}, found "
                              f"{ann.get('gt_id')!r}")
            continue
        if gt in by_gt:
            problems.add(rel, f"{where}: expected one annotation per object, found gt {gt} also in annotation "
                              f"{by_gt[gt]['id']}")
            continue
        by_gt[gt] = ann
        missing = [k for k in ("category_id", "segmentation", "area", "bbox", "iscrowd") if k not in ann]
        if missing:
            problems.add(rel, f"{where}: expected the keys {missing}, found none")
            continue
        check_annotation(problems, tally, ctx, view, ann, gt, where)
    check_coverage(problems, ctx, view, by_gt)


def check_annotation(problems: Problems, tally: Tally, ctx: AnnotationContext, view: ImageView, ann: dict,
                     gt: int, where: str) -> None:
    """One COCO annotation of GT ``gt``: its mask against the BOP mask_visib PNG, its fields, pose and info."""
    rel, P = ctx.coco.rel, view.P
    visib = check_annotation_mask(problems, tally, ctx, view, ann, gt, where)
    check_annotation_hue(problems, ctx, view, ann, visib, where)
    if ann["iscrowd"] != 0 or isinstance(ann["iscrowd"], bool):
        problems.add(rel, f"{where}: expected iscrowd 0, found {ann['iscrowd']!r}")
    iid = ann.get("tablesim_instance_id")
    if "tablesim_instance_id" in ann and (integer(iid) != gt + 1 or isinstance(iid, bool)):
        problems.add(rel, f"{where}: expected tablesim_instance_id = gt_id + 1 = {gt + 1}, found {iid!r}")
    if "hue" in ann and not 0.0 <= (number(ann["hue"]) if number(ann["hue"]) is not None else -1.0) < 360.0:
        problems.add(rel, f"{where}: expected a hue in [0, 360), found {ann['hue']!r}")
    cid = ann["category_id"]
    if ctx.cat_ids is not None and cid not in ctx.cat_ids:
        problems.add(rel, f"{where}: expected a category_id in 1..{len(ctx.cat_ids)}, found {cid!r}")
    gt_list, info_list = ctx.gt_list, ctx.info_list
    pose = gt_list[gt] if gt_list is not None and gt < len(gt_list) else None
    info = info_list[gt] if info_list is not None and gt < len(info_list) else None
    if pose is not None:
        check_coco_pose(problems, rel, where, ann, cid, pose, P)
    if info is not None:
        if "bbox_amodal" in ann and box(ann["bbox_amodal"]) != box(info.get("bbox_obj")):
            problems.add(rel, f"{where}: expected bbox_amodal = scene_gt_info.json bbox_obj "
                              f"{info.get('bbox_obj')}, found {ann['bbox_amodal']!r}")
        vf, want_vf = number(ann.get("visib_fract")), number(info.get("visib_fract")) or 0.0
        if "visib_fract" in ann and (vf is None or abs(vf - want_vf) > TOL_FRACTION):
            problems.add(rel, f"{where}: expected visib_fract = scene_gt_info.json's {info.get('visib_fract')}, "
                              f"found {ann['visib_fract']!r}")


def check_annotation_hue(problems: Problems, ctx: AnnotationContext, view: ImageView, ann: dict, visib,
                         where: str) -> None:
    """In hue mode (the annotation has a ``hue``, degrees): the rgb's mean hue under the (H, W) bool visible
    mask ``visib`` (None: unknown) is that hue; not under tinted (randomized colour temperature) lights, whose
    images are marked ``tablesim_tinted_light``, nor on objects drawn otherwise than in their hue (the image's or
    the annotation's ``tablesim_appearance``: texture, random_texture)."""
    if ctx.img.get("tablesim_tinted_light") or appearance_of(ctx.img, ann) != "hue":
        return
    hue = number(ann.get("hue"))
    rgb = view.cache.get(view.P.rgb)
    if hue is None or not 0.0 <= hue < 360.0 or rgb is None or visib is None or visib.shape != rgb.shape[:2]:
        return
    gt = integer(ann.get("gt_id"))
    check_hue(problems, view.P.rgb, where, rgb, visib, hue, view.P.mask_visib(gt),
              f"the hue of annotation {ann['id']} in {ctx.coco.rel}")


def check_annotation_mask(problems: Problems, tally: Tally, ctx: AnnotationContext, view: ImageView, ann: dict,
                          gt: int, where: str):
    """pycocotools' annToMask of ``ann`` against the BOP mask_visib PNG; area and bbox against that mask; the
    (H, W) bool visible mask (the BOP PNG, else annToMask; None when neither decoded)."""
    rel, coco, img, P = ctx.coco.rel, ctx.coco, ctx.img, view.P
    H, W = int(img["height"]), int(img["width"])
    mask = None
    try:
        mask = (coco.coco.annToMask(ann) if coco.coco is not None
                else decode_segmentation(ann["segmentation"], H, W)).astype(bool)
    except Exception as exc:  # pycocotools raises many kinds on malformed segmentations
        problems.add(rel, f"{where}: expected a segmentation pycocotools decodes, found one it rejects "
                          f"({type(exc).__name__}: {exc})")
    if mask is not None and mask.shape != (H, W):
        problems.add(rel, f"{where}: expected a segmentation of {W}x{H} px, found {mask.shape[1]}x{mask.shape[0]}")
        mask = None
    ref = decode_once(problems, tally, P.mask_visib(gt), "gray", view.cache, (H, W))
    if mask is not None and ref is not None:
        want = fill_holes(ref) if ctx.polygons else ref
        diff = int((mask != want).sum())
        if diff:
            problems.add(rel, f"{where}: expected annToMask to equal {P.mask_visib(gt)}"
                              f"{' (holes filled)' if ctx.polygons else ''}, found {diff} px different")
    base = ref if ref is not None else mask
    if base is not None:
        if number(ann["area"]) != int(base.sum()):
            problems.add(rel, f"{where}: expected area = the mask's pixel count {int(base.sum())}, found "
                              f"{ann['area']!r}")
        if box(ann["bbox"]) != mask_box(base):
            problems.add(rel, f"{where}: expected bbox = the mask's box {mask_box(base)}, found {ann['bbox']!r}")
    return base


def check_coverage(problems: Problems, ctx: AnnotationContext, view: ImageView, by_gt: dict) -> None:
    """Every visible object of the image has exactly one annotation (``by_gt``: gt -> annotation); invisible
    ones have none."""
    rel, img, info_list, P = ctx.coco.rel, ctx.img, ctx.info_list, view.P
    for gt in range(ctx.n_gt or 0):
        info = info_list[gt] if info_list is not None and gt < len(info_list) else None
        if info is not None:
            n_vis = integer(info.get("px_count_visib"))
        else:
            m = view.cache.get(P.mask_visib(gt))
            n_vis = int(m.sum()) if m is not None else None
        if n_vis is None:
            continue
        if n_vis > 0 and gt not in by_gt:
            problems.add(rel, f"image {img['id']} ({P.split} scene {P.scene_id} im {P.im_id}): expected an "
                              f"annotation of gt {gt} ({n_vis} visible px), found none")
        elif n_vis == 0 and gt in by_gt:
            problems.add(rel, f"annotation {by_gt[gt]['id']}: expected no annotation of gt {gt}, which has no "
                              f"visible pixel")


def check_coco_pose(problems: Problems, rel: str, where: str, ann: dict, cid, pose: dict, P: SamplePaths) -> None:
    """A COCO annotation's category_id and T_cam_obj (m) against its ``scene_gt.json`` pose (mm)."""
    scene_gt = f"{P.scene_dir}/scene_gt.json"
    if cid != pose["obj_id"]:
        problems.add(rel, f"{where}: expected category_id = {scene_gt} obj_id {pose['obj_id']}, found {cid!r}")
    if "T_cam_obj" not in ann:
        return
    T = array(ann["T_cam_obj"], 16)
    if T is None:
        problems.add(rel, f"{where}: expected T_cam_obj as a 4x4 matrix, found {ann['T_cam_obj']!r:.200}")
        return
    T = T.reshape(4, 4)
    dt = float(np.abs(T[:3, 3] * 1000.0 - pose["cam_t_m2c"].ravel()).max())
    R = pose.get(TRUE_ROTATION_KEY, pose["cam_R_m2c"])  # a sphere's cam_R_m2c is canonical (identity)
    if dt > TOL_POSE_T_MM or not np.allclose(T[:3, :3], R, atol=TOL_POSE_R):
        problems.add(rel, f"{where}: expected T_cam_obj to equal {scene_gt}'s pose (image {P.im_id}), found a "
                          f"different one (translation off by {dt:.3f} mm)")
