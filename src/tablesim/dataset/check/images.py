"""Checks of one image's PNG files and the ground truth that describes them: rgb and depth PNGs (size, depth
values and scale), each GT's ``mask`` / ``mask_visib`` PNGs against ``scene_gt_info.json``, and each pose of
``scene_gt.json`` against the models, the masks and the depth."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from tablesim.dataset.bop import TRUE_ROTATION_KEY
from tablesim.dataset.check.content import Surface, check_model_depth, image_points
from tablesim.dataset.check.report import Problems, Tally
from tablesim.dataset.check.values import TOL_FRACTION, box, few, integer, is_rotation, mask_box, number
from tablesim.dataset.files import SamplePaths
from tablesim.errors import DatasetError
from tablesim.io import read_png

REPROJECTION_MIN_FRACTION = 0.9  # of the vertices projected inside the image, this many must hit the mask
REPROJECTION_MIN_VERTICES = 5  # fewer projected vertices inside the image: too few to judge
MAX_DEPTH_MM = 10000.0
DEPTH_SCALE_RANGE = (1e-3, 100.0)  # mm per PNG unit that is plausible (BOP uses 0.1 .. 1)
MIN_VALID_DEPTH_FRACTION = 0.2  # a tabletop view with less valid depth is broken
DEFAULT_SENSOR_RANGE_MM = (400.0, 7000.0)  # DESIGN.md's default; the preset's range when it loads
DEPTH_RANGE_SLACK = (0.1, 100.0)  # tolerance on the sensor range: 10 % + 100 mm (noise is added after the cut)
DEPTH_POSE_MIN_PIXELS = 50  # visible pixels with depth needed to compare the pose's z with the depth


@dataclass
class Model:
    """The part of a BOP model the pose checks use."""

    pts: np.ndarray  # (<= REPROJECTION_VERTICES, 3) mm, model frame
    radius: float  # mm, largest vertex distance from the model origin
    surface: Surface | None = None  # points on its surface for the model-depth check (None: not checked)


@dataclass
class Models:
    """``models_info.json`` keyed by obj_id (None until it loads) and each obj_id's :class:`Model` (None when its
    PLY did not load)."""

    info: dict[int, dict] | None = None
    by_id: dict[int, Model | None] = field(default_factory=dict)


@dataclass
class Sensor:
    """What the manifest's config says of the camera: its depth range (mm) and intrinsics (None: unknown)."""

    range_mm: tuple[float, float] = DEFAULT_SENSOR_RANGE_MM
    intrinsics: object | None = None
    noise: str | None = None  # the config's depth noise model (None: unknown, the largest tolerance)
    focal: tuple[float, float] | None = None  # the preset's randomize.camera.focal: per-image fx, fy scale range


def decode_once(problems: Problems, tally: Tally, rel: str, expect: str, cache: dict | None = None, shape=None):
    """Decode ``rel`` once (per image, via ``cache``); a Problem and None when missing, corrupt or misshapen.

    ``expect`` is ``read_png``'s kind; a ``"gray"`` mask comes back as (H, W) bool; ``shape`` is (H, W)."""
    if cache is not None and rel in cache:
        return cache[rel]
    image = None
    try:
        image = read_png(problems.root / rel, expect)
    except DatasetError as exc:
        problems.fail(rel, exc)
    if image is not None:
        tally.checked["files"] += 1
        if shape is not None and image.shape[:2] != tuple(shape):
            problems.add(rel, f"expected a {expect} image of {shape[1]}x{shape[0]} px (the camera's), found "
                              f"{image.shape[1]}x{image.shape[0]}")
            image = None
        elif expect == "gray":
            if ((image != 0) & (image != 255)).any():
                problems.add(rel, f"expected a 0/255 mask, found values {few(np.unique(image).tolist())}")
            image = image > 0
    if cache is not None:
        cache[rel] = image
    return image


def depth_scale_ok(problems: Problems, rel: str, value, where: str) -> bool:
    """Whether ``value`` is a sane depth scale (mm per PNG unit); a Problem when not."""
    x = number(value)
    if x is None or not DEPTH_SCALE_RANGE[0] <= x <= DEPTH_SCALE_RANGE[1]:
        problems.add(rel, f"expected {where} > 0 in mm per depth PNG unit (sane: {DEPTH_SCALE_RANGE[0]} .. "
                          f"{DEPTH_SCALE_RANGE[1]}), found {value!r}")
        return False
    return True


def check_depth(problems: Problems, rel: str, depth: np.ndarray, scale: float, sensor_mm) -> np.ndarray:
    """(H, W) float32 mm of the (H, W) uint16 depth PNG ``depth``; Problems when too little of it is valid or
    its values lie outside the sensor range ``sensor_mm`` (near, far)."""
    mm = depth.astype(np.float32) * np.float32(scale)
    valid = depth > 0
    frac = float(valid.mean())
    if frac < MIN_VALID_DEPTH_FRACTION:
        problems.add(rel, f"expected depth at >= {MIN_VALID_DEPTH_FRACTION:.0%} of the pixels, found {frac:.1%}")
    if valid.any():
        lo, hi = float(mm[valid].min()), float(mm[valid].max())
        near, far = sensor_mm
        rel_slack, abs_slack = DEPTH_RANGE_SLACK
        if hi > MAX_DEPTH_MM:
            problems.add(rel, f"expected depth (value x depth_scale {scale}) in (0, {MAX_DEPTH_MM:.0f}] mm where "
                              f"nonzero, found up to {hi:.1f} mm")
        elif lo < near * (1 - rel_slack) - abs_slack or hi > far * (1 + rel_slack) + abs_slack:
            problems.add(rel, f"expected depth in the sensor range {near:.0f}..{far:.0f} mm where nonzero, found "
                              f"{lo:.1f}..{hi:.1f} mm (wrong depth_scale?)")
    return mm


@dataclass(frozen=True)
class ImageView:
    """What one image's GT checks share: its paths, camera (3, 3) ``K`` (None: unknown), depth in mm (None:
    unknown), (H, W) ``shape``, the decoded PNG ``cache``, the PNG names ``seen`` per image folder and the depth
    ``noise`` model (None: unknown) and ``dist`` the lens's OpenCV coefficients (``()``: a pinhole camera)."""

    P: SamplePaths
    K: np.ndarray | None
    depth_mm: np.ndarray | None
    shape: tuple[int, int] | None
    cache: dict
    seen: dict
    noise: str | None = None
    dist: tuple[float, ...] = ()


def check_gt(problems: Problems, tally: Tally, view: ImageView, gt: int, info, pose, models: Models,
             sensor_mm) -> None:
    """GT ``gt`` of an image: its masks, its ``scene_gt_info.json`` entry ``info`` and ``scene_gt.json`` pose
    ``pose`` (either None when missing); counts it in ``tally``."""
    P = view.P
    sdir = P.scene_dir
    name = f"{P.im_id:06d}_{gt:06d}.png"
    view.seen["mask"].add(name)
    view.seen["mask_visib"].add(name)
    amodal = decode_once(problems, tally, P.mask(gt), "gray", view.cache, view.shape)
    visib = decode_once(problems, tally, P.mask_visib(gt), "gray", view.cache, view.shape)
    tally.checked["masks"] += (amodal is not None) + (visib is not None)
    where = f"image {P.im_id}, gt {gt}"
    if amodal is not None and visib is not None:
        outside = int((visib & ~amodal).sum())
        if outside:
            problems.add(P.mask_visib(gt), f"expected the visible mask inside the amodal mask mask/{name}, found "
                                           f"{outside} px outside it")
    if info is not None:
        rel = f"{sdir}/scene_gt_info.json"
        check_gt_info(problems, rel, where, info, amodal, visib, view.depth_mm)
        if number(info.get("visib_fract")) is not None:
            tally.visib.append(float(info["visib_fract"]))
        if pose is not None and integer(info.get("px_count_visib")) and info["px_count_visib"] > 0:
            tally.visible[pose["obj_id"]] += 1
    if pose is None:
        return
    tally.instances[pose["obj_id"]] += 1
    check_pose(problems, tally, view, gt, pose, amodal, visib, models, sensor_mm)


def check_pose(problems: Problems, tally: Tally, view: ImageView, gt: int, pose: dict, amodal, visib,
               models: Models, sensor_mm) -> None:
    """A ``scene_gt.json`` pose (``cam_R_m2c``, ``cam_t_m2c`` in mm): a rotation, of a known obj_id, in the depth
    range, reprojecting into the amodal mask and agreeing with the depth under the visible mask."""
    P = view.P
    rel = f"{P.scene_dir}/scene_gt.json"
    where = f"image {P.im_id}, gt {gt}"
    obj_id, R, t = pose["obj_id"], pose["cam_R_m2c"], pose["cam_t_m2c"].ravel()
    if not is_rotation(R):
        problems.add(rel, f"{where}: expected cam_R_m2c to be a rotation, found {R.ravel().tolist()}")
        return
    if TRUE_ROTATION_KEY in pose:  # a canonical (sphere) GT: cam_R_m2c is the identity, the simulated one beside it
        if not np.allclose(R, np.eye(3)) or not is_rotation(pose[TRUE_ROTATION_KEY]):
            problems.add(rel, f"{where}: expected cam_R_m2c = identity and {TRUE_ROTATION_KEY} a rotation, found "
                              f"{R.ravel().tolist()} and {pose[TRUE_ROTATION_KEY].ravel().tolist()}")
            return
        R = pose[TRUE_ROTATION_KEY]
    model = None
    if models.info is not None:
        if obj_id not in models.info:
            problems.add(rel, f"{where}: expected an obj_id of models_info.json {sorted(models.info)}, found "
                              f"{obj_id}")
            return
        model = models.by_id.get(obj_id)
    radius = model.radius if model is not None else 0.0
    near, far = sensor_mm
    if not near - radius <= t[2] <= far + radius:
        problems.add(rel, f"{where}: expected cam_t_m2c z in the depth range {near:.0f}..{far:.0f} mm, found "
                          f"{t[2]:.1f} mm")
        return
    if model is not None and view.K is not None and amodal is not None:
        check_reprojection(problems, tally, rel, where, model, view.K, R, t, amodal, P.mask(gt), view.dist)
    depth_mm = view.depth_mm
    if model is not None and model.surface is not None and view.K is not None and depth_mm is not None \
            and visib is not None:
        check_model_depth(problems, P.depth, where, model.surface, view.K, R, t, visib, depth_mm, view.noise,
                          P.mask_visib(gt), view.dist)
    if model is not None and depth_mm is not None and visib is not None:
        sel = visib & (depth_mm > 0)
        if int(sel.sum()) >= DEPTH_POSE_MIN_PIXELS:
            med = float(np.median(depth_mm[sel]))
            tol = radius + 50.0 + 0.05 * t[2]
            if abs(med - t[2]) > tol:
                problems.add(rel, f"{where}: expected the depth under the visible mask near the pose's z {t[2]:.1f} "
                                  f"mm (within {tol:.0f} mm), found a median of {med:.1f} mm in {P.depth}")


def check_gt_info(problems: Problems, rel: str, where: str, info: dict, amodal, visib, depth_mm) -> None:
    """A ``scene_gt_info.json`` entry against the GT's (H, W) bool masks and the depth in mm (any may be None)."""
    counts = {k: integer(info.get(k)) for k in ("px_count_all", "px_count_visib", "px_count_valid")}
    for k, v in counts.items():
        if v is None or v < 0:
            problems.add(rel, f"{where}: expected {k} to be a pixel count, found {info.get(k)!r}")
    masks = {"px_count_all": amodal, "px_count_visib": visib}
    if amodal is not None and depth_mm is not None:
        masks["px_count_valid"] = amodal & (depth_mm > 0)
    for k, m in masks.items():
        if m is not None and counts[k] is not None and int(m.sum()) != counts[k]:
            src = {"px_count_all": "mask", "px_count_visib": "mask_visib",
                   "px_count_valid": "mask with depth"}[k]
            problems.add(rel, f"{where}: {k} is {counts[k]}, but the {src} has {int(m.sum())} px")
    for k, m in (("bbox_obj", amodal), ("bbox_visib", visib)):
        b = box(info.get(k))
        if b is None:
            problems.add(rel, f"{where}: expected {k} as [x, y, w, h] integers, found {info.get(k)!r}")
        elif m is not None and b != mask_box(m):
            problems.add(rel, f"{where}: {k} is {b}, but the {'mask' if k == 'bbox_obj' else 'mask_visib'} box is "
                              f"{mask_box(m)}")
    vf, n_all, n_vis = number(info.get("visib_fract")), counts["px_count_all"], counts["px_count_visib"]
    if vf is None or not 0.0 <= vf <= 1.0:
        problems.add(rel, f"{where}: expected visib_fract in [0, 1], found {info.get('visib_fract')!r}")
    elif n_all is not None and n_vis is not None:
        want = n_vis / n_all if n_all > 0 else 0.0
        if abs(vf - want) > TOL_FRACTION:
            problems.add(rel, f"{where}: expected visib_fract = px_count_visib / px_count_all = {want:.6f}, "
                              f"found {vf:.6f}")


def check_reprojection(problems: Problems, tally: Tally, rel: str, where: str, model: Model, K, R, t, amodal,
                       mask_rel: str, dist=()) -> None:
    """Whether the model's vertices, posed by (3, 3) ``R`` and (3,) ``t`` in mm and projected by (3, 3) ``K``
    through the lens ``dist`` (OpenCV's coefficients, ``()``: none), land in the (H, W) bool amodal mask dilated
    by 1 px."""
    H, W = amodal.shape
    P = model.pts @ R.T + t
    P = P[P[:, 2] > 1e-6]
    uv, seen = image_points(P, K, dist, (H, W))
    uv = np.clip(np.rint(uv), -1, max(W, H)).astype(np.int64)
    inside = seen & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    n_in = int(inside.sum())
    n_mask = int(amodal.sum())
    tally.checked["poses"] += 1
    if n_in >= REPROJECTION_MIN_VERTICES:
        dilated = cv2.dilate(amodal.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        hits = int(dilated[uv[inside, 1], uv[inside, 0]].sum())
        if hits < REPROJECTION_MIN_FRACTION * n_in:
            problems.add(rel, f"{where}: expected the pose to reproject into {mask_rel} (>= "
                              f"{REPROJECTION_MIN_FRACTION:.0%} of the model vertices in the image), found "
                              f"{hits / n_in:.0%} ({hits} of {n_in})")
    elif n_in == 0 and n_mask > 20 * REPROJECTION_MIN_VERTICES:
        problems.add(rel, f"{where}: expected the pose to reproject into {mask_rel} ({n_mask} px), found no model "
                          f"vertex inside the image")
