"""The walk over a split's BOP scenes and their images: which scenes and images should exist, stray files, and
per image the camera, the rgb and depth PNGs, each GT, the scene_gt_coco entry and the COCO annotations."""

from __future__ import annotations

import os
from dataclasses import dataclass

from tablesim.dataset.check.bop import check_gt_coco, check_scene_camera, load_scene_files
from tablesim.dataset.check.coco import AnnotationContext, Coco, check_annotations, check_coco_image
from tablesim.dataset.check.images import ImageView, Models, check_depth, check_gt, decode_once
from tablesim.dataset.check.manifest import Plan
from tablesim.dataset.check.report import Problems, Tally
from tablesim.dataset.check.values import few, integer
from tablesim.dataset.files import BOP_DIR, IMAGES_PER_SCENE, SamplePaths

SCENE_FILES = ("scene_camera.json", "scene_gt.json", "scene_gt_info.json", "scene_gt_coco.json")
IMAGE_DIRS = ("rgb", "depth", "mask", "mask_visib")


@dataclass(frozen=True)
class Reference:
    """What the scenes are checked against: the catalog (None when it did not load), the plan, ``camera.json``
    (None when unusable; with ``K`` (3, 3) and ``shape`` (H, W)), the models, the sensor's depth range (mm) and
    the depth noise model (None: unknown)."""

    catalog: object | None
    plan: Plan
    camera: dict | None
    models: Models
    sensor_mm: tuple[float, float]
    noise: str | None = None


@dataclass(frozen=True)
class SceneFiles:
    """A scene's loaded files (each None when it did not load), by image id, and its COCO images by im_id."""

    cams: dict | None
    gts: dict | None
    infos: dict | None
    gcoco: tuple | None
    coco: Coco | None
    coco_ims: dict


def check_split(problems: Problems, tally: Tally, ref: Reference, split: str, n: int | None,
                coco: Coco | None) -> None:
    """Every scene ``split`` should have (``n`` samples; None: unknown), its COCO file lists or the folder holds."""
    split_dir = problems.root / BOP_DIR / split
    expected: dict[int, list[int]] | None = None
    if n is not None:
        expected = {s: list(range(min(IMAGES_PER_SCENE, n - s * IMAGES_PER_SCENE)))
                    for s in range((n + IMAGES_PER_SCENE - 1) // IMAGES_PER_SCENE)}
    scenes = set(expected or ())
    if coco is not None:
        scenes |= {s for s, _ in coco.images}
    if split_dir.is_dir():
        found = {int(d.name) for d in split_dir.iterdir() if d.is_dir() and d.name.isdigit() and len(d.name) == 6}
        if expected is not None:
            for s in sorted(found - set(expected)):
                problems.add(f"{BOP_DIR}/{split}/{s:06d}", f"unexpected scene folder: split {split!r} has {n} "
                                                           f"samples, so scenes 0..{len(expected) - 1}")
        else:
            scenes |= found
    for s in sorted(scenes):
        tally.checked["scenes"] += 1
        check_scene(problems, tally, ref, split, s, None if expected is None else expected.get(s), coco)


def check_scene(problems: Problems, tally: Tally, ref: Reference, split: str, scene_id: int,
                expected: list[int] | None, coco: Coco | None) -> None:
    """One scene folder: its files list exactly the ``expected`` images (None: unknown), each image is checked,
    no stray files."""
    root = problems.root
    sdir = f"{BOP_DIR}/{split}/{scene_id:06d}"
    if not (root / sdir).is_dir():
        what = f"the images of scene {scene_id} of split {split!r}"
        problems.add(sdir, f"expected a scene folder with {what}, found none")
        tally.bop_incomplete.add(split)
        return
    cams = gts = infos = gcoco = None
    if ref.plan.bop:
        cams, gts, infos, gcoco = load_scene_files(problems, tally, ref.catalog, sdir)
        if gts is None or infos is None:
            tally.bop_incomplete.add(split)
        check_scene_lists(problems, sdir, expected, (cams, gts, infos, gcoco and gcoco[0]))
        if gts is not None:
            tally.bop_images[split] += len(gts)
    ims = set(expected or ())
    for content in (cams, gts, infos):
        ims |= set(content or ())
    coco_ims = {}
    if coco is not None:
        coco_ims = {im: img for (s, im), img in coco.images.items() if s == scene_id}
        ims |= set(coco_ims)
    listing = {d: set(os.listdir(root / sdir / d)) if (root / sdir / d).is_dir() else set() for d in IMAGE_DIRS}
    seen: dict[str, set[str]] = {d: set() for d in IMAGE_DIRS}
    files = SceneFiles(cams, gts, infos, gcoco, coco, coco_ims)
    for im in sorted(i for i in ims if isinstance(i, int)):
        problems.guarded(sdir, check_image, problems, tally, ref, files, split, scene_id, im, seen)
    if ref.plan.bop and gts is not None and infos is not None:
        for d in IMAGE_DIRS:
            for name in sorted(listing[d] - seen[d]):
                problems.add(f"{sdir}/{d}/{name}", "unexpected file: no image or GT of scene_gt.json has this name")


def check_scene_lists(problems: Problems, sdir: str, expected: list[int] | None, contents: tuple) -> None:
    """Each loaded scene file (``contents`` in SCENE_FILES order, None when not loaded) has exactly the
    ``expected`` images."""
    for name, content in zip(SCENE_FILES, contents):
        if content is None:
            continue
        have = set(content)
        if expected is not None and have != set(expected):
            missing, extra = sorted(set(expected) - have, key=str), sorted(have - set(expected), key=str)
            problems.add(f"{sdir}/{name}", f"expected entries for the images 0..{len(expected) - 1}"
                                           + (f"; missing {few(missing)}" if missing else "")
                                           + (f"; unexpected {few(extra)}" if extra else ""))


def check_image(problems: Problems, tally: Tally, ref: Reference, files: SceneFiles, split: str, scene_id: int,
                im: int, seen: dict) -> None:
    """Image ``im`` of a scene: its camera, rgb and depth PNGs, every GT and its COCO annotations."""
    P = SamplePaths(-1, split, -1, scene_id, im)
    sdir = P.scene_dir
    cache: dict = {}
    tally.checked["samples"] += 1
    cams, gts, infos, coco = files.cams, files.gts, files.infos, files.coco
    img = files.coco_ims.get(im)
    if ref.plan.bop:
        for name, content in zip(SCENE_FILES[:3], (cams, gts, infos)):
            if content is not None and im not in content:
                problems.add(f"{sdir}/{name}", f"expected an entry for image {im} (it has rgb or COCO data), "
                                               "found none")
    cam = cams.get(im) if cams else None
    gt_list = gts.get(im) if gts else None
    info_list = infos.get(im) if infos else None

    # size and camera
    camera = ref.camera
    shape = camera["shape"] if camera is not None else None
    if shape is None and img is not None:
        shape = (integer(img["height"]), integer(img["width"]))
    K = camera["K"] if camera is not None else None
    scale = camera["depth_scale"] if camera is not None else None
    dist = camera["dist"] if camera is not None else None
    if cam is not None:
        K, cam_scale, dist = check_scene_camera(problems, f"{sdir}/scene_camera.json", im, cam, camera)
        scale = cam_scale if cam_scale is not None else scale
    if img is not None:
        K, scale, dist = check_coco_image(problems, coco.rel, img, P, cam, camera, K, scale, dist)

    # rgb and depth
    seen["rgb"].add(f"{im:06d}.png")
    seen["depth"].add(f"{im:06d}.png")
    rgb = decode_once(problems, tally, P.rgb, "rgb", cache, shape)
    if shape is None and rgb is not None:
        shape = rgb.shape[:2]
    depth = decode_once(problems, tally, P.depth, "depth", cache, shape)
    if ref.plan.keep_clean_depth:
        decode_once(problems, tally, P.depth_clean(), "depth", cache, shape)
    depth_mm = None
    if depth is not None and scale is not None:
        depth_mm = check_depth(problems, P.depth, depth, scale, ref.sensor_mm)
    view = ImageView(P, K, depth_mm, shape, cache, seen, ref.noise, dist or ())

    # ground truth per object
    if gt_list is not None and info_list is not None and len(gt_list) != len(info_list):
        problems.add(f"{sdir}/scene_gt_info.json", f"image {im}: expected one entry per GT of scene_gt.json "
                                                   f"({len(gt_list)}), found {len(info_list)}")
    anns = coco.anns.get(img["id"], []) if img is not None and coco is not None else []
    n_gt = count_gts(info_list, gt_list, anns)
    for gt in range(n_gt or 0):
        info = info_list[gt] if info_list is not None and gt < len(info_list) else None
        pose = gt_list[gt] if gt_list is not None and gt < len(gt_list) else None
        check_gt(problems, tally, view, gt, info, pose, ref.models, ref.sensor_mm)
    if files.gcoco is not None:
        check_gt_coco(problems, view, files.gcoco, info_list, gt_list)
    if img is not None and coco is not None:
        cat_ids = set(ref.catalog.category_ids) if ref.catalog is not None else None
        ctx = AnnotationContext(coco, img, n_gt, info_list, gt_list, cat_ids, ref.plan.polygons)
        check_annotations(problems, tally, ctx, anns, view)


def count_gts(info_list, gt_list, anns: list) -> int | None:
    """An image's number of GTs: the longer of its scene_gt_info and scene_gt lists, else from its COCO
    annotations' gt_ids; None when unknown."""
    n_gt = None
    for lst in (info_list, gt_list):
        if lst is not None:
            n_gt = len(lst) if n_gt is None else max(n_gt, len(lst))
    if n_gt is None and anns:
        n_gt = 1 + max((integer(a.get("gt_id")) or 0) for a in anns)
    return n_gt
