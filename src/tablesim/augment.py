"""RGB augmentation presets: seeded albumentations pipelines that move rgb, instance masks and depth together.

``augmentation(preset, seed)`` returns an :class:`Augmenter` for one of :data:`AUGMENT_PRESETS`, after the
thesis' Table 4.1 ("medium and heavy augmentations; a small x indicates lighter application"). Geometric
transforms move rgb, instance masks and depth together (masks and depth with nearest-neighbour sampling, padding
with False / 0 = no measurement); colour, blur and noise transforms touch rgb only. albumentations (2.0.8) is
imported on first use, so importing this module stays light.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence

import cv2
import numpy as np

from tablesim.depth import check_depth
from tablesim.errors import ConfigError, unknown
from tablesim.seeding import check_rng

__all__ = ["AUGMENT_PRESETS", "Augmenter", "augmentation"]

AUGMENT_PRESETS = ("none", "flip", "medium", "heavy")




def _albumentations():
    os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")  # no network version check on import
    import albumentations

    return albumentations


@functools.cache
def _custom_transforms():
    """Transforms albumentations 2.0.8 lacks (or has only too slowly), defined on first use."""
    A = _albumentations()

    class EdgeDetect(A.ImageOnlyTransform):
        """imgaug's ``SimplexNoiseAlpha(EdgeDetect(alpha))``: a Laplacian edge image, blended in with strength
        ``alpha`` inside smooth random blobs."""

        def __init__(self, alpha: tuple[float, float] = (0.5, 1.0), blob_cells: int = 4, p: float = 0.5):
            super().__init__(p=p)
            self.alpha = tuple(alpha)
            self.blob_cells = int(blob_cells)

        def get_transform_init_args_names(self):
            return ("alpha", "blob_cells")

        def get_params(self):
            n = self.blob_cells + 1
            alpha = float(self.random_generator.uniform(*self.alpha))
            return {"alpha": alpha, "blobs": self.random_generator.random((n, n))}

        def apply(self, img, alpha=1.0, blobs=None, **params):
            H, W = img.shape[:2]
            lap = np.array([[0, 1, 0], [1, -4, 1], [0, 1, 0]], np.float32)
            edges = np.clip(np.abs(cv2.filter2D(img.astype(np.float32), -1, lap)), 0, 255)
            field = cv2.resize(blobs.astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
            mask = alpha * np.clip((field - 0.35) / 0.3, 0.0, 1.0)  # soft blobs covering about half the image
            if img.ndim == 3:
                mask = mask[..., None]
            out = mask * edges + (1.0 - mask) * img.astype(np.float32)
            return np.clip(np.rint(out), 0, 255).astype(img.dtype)

    class GridWarp(A.DualTransform):
        """Piecewise (bilinear) warp after imgaug's ``PiecewiseAffine(scale)``: the points of an
        ``nb_rows x nb_cols`` grid move by N(0, scale * image size) and the displacement is interpolated in between.
        Replaces ``A.PiecewiseAffine``, which takes seconds per 640x480 image in 2.0.8. Masks: nearest neighbour."""

        def __init__(self, scale=(0.01, 0.05), nb_rows: int = 4, nb_cols: int = 4, p: float = 0.5):
            super().__init__(p=p)
            self.scale = tuple(scale)
            self.nb_rows, self.nb_cols = int(nb_rows), int(nb_cols)

        def get_transform_init_args_names(self):
            return ("scale", "nb_rows", "nb_cols")

        def get_params_dependent_on_data(self, params, data):
            img = data["image"] if "image" in data else data["images"][0]
            H, W = img.shape[:2]
            s = float(self.random_generator.uniform(*self.scale))
            d = self.random_generator.normal(0.0, s, (self.nb_rows, self.nb_cols, 2)) * np.array([W, H])
            dx = cv2.resize(d[..., 0].astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
            dy = cv2.resize(d[..., 1].astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
            gx, gy = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
            return {"map_x": gx + dx, "map_y": gy + dy}

        def _remap(self, img, map_x, map_y, interp):
            return cv2.remap(img, map_x, map_y, interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

        def apply(self, img, map_x=None, map_y=None, **params):
            return self._remap(img, map_x, map_y, cv2.INTER_LINEAR)

        def apply_to_mask(self, mask, map_x=None, map_y=None, **params):
            return self._remap(mask, map_x, map_y, cv2.INTER_NEAREST)

    return EdgeDetect, GridWarp


def _transforms(preset: str) -> list:
    """The albumentations transforms of a preset (see :func:`augmentation` for the Table 4.1 mapping)."""
    A = _albumentations()
    EdgeDetect, GridWarp = _custom_transforms()
    if preset == "flip":
        return [A.HorizontalFlip(p=0.5)]
    heavy = preset == "heavy"

    # "frequently used": the imgaug example's Fliplr(0.5), Flipud(0.2), sometimes(CropAndPad), sometimes(Affine)
    frequent = [
        A.HorizontalFlip(p=0.5),
        A.VerticalFlip(p=0.2 if heavy else 0.1),  # medium: x (lighter)
        A.CropAndPad(percent=(-0.05, 0.1), keep_size=True, fill=0, fill_mask=0, p=0.5),
        A.Affine(
            scale={"x": (0.8, 1.2), "y": (0.8, 1.2)},
            translate_percent={"x": (-0.2, 0.2), "y": (-0.2, 0.2)},
            rotate=(-45, 45),
            shear=(-16, 16),
            fill=0,
            fill_mask=0,
            p=0.5,
        ),
    ]
    if not heavy:
        frequent += [
            # light contrast: imgaug LinearContrast((0.75, 1.5)) = blend with mean grey, as ColorJitter's contrast
            A.ColorJitter(brightness=(1, 1), contrast=(0.75, 1.5), saturation=(1, 1), hue=(0, 0), p=0.5),
            # multiply colour: imgaug Multiply((0.8, 1.2), per_channel=0.2)
            A.OneOf(
                [
                    A.MultiplicativeNoise(multiplier=(0.8, 1.2), per_channel=False, p=0.8),
                    A.MultiplicativeNoise(multiplier=(0.8, 1.2), per_channel=True, p=0.2),
                ],
                p=0.5,
            ),
        ]

    X = 0.6 if heavy else 0.5  # probability of a "rarely used" transform once SomeOf picked it
    x = 0.25  # medium's lighter application
    rare = [
        A.OneOf(
            [
                A.GaussianBlur(sigma_limit=(0.0, 3.0), p=1.0),
                A.Blur(blur_limit=(3, 7), p=1.0),
                A.MedianBlur(blur_limit=(3, 11 if heavy else 7), p=1.0),
            ],
            p=X,
        ),
        A.Sharpen(alpha=(0.0, 1.0), lightness=(0.75, 1.5), p=X),
        A.Emboss(alpha=(0.0, 1.0), strength=(0.0, 2.0), p=X),
        EdgeDetect(alpha=(0.5, 1.0) if heavy else (0.0, 0.5), p=X if heavy else x),
        A.OneOf(
            [
                A.GaussNoise(std_range=(0.0, 0.05 if heavy else 0.02), per_channel=True, p=1.0),
                A.GaussNoise(std_range=(0.0, 0.05 if heavy else 0.02), per_channel=False, p=1.0),
            ],
            p=X if heavy else x,
        ),
        (
            A.OneOf(
                [
                    A.PixelDropout(dropout_prob=0.05, drop_value=0, p=1.0),
                    A.CoarseDropout(
                        num_holes_range=(10, 40),
                        hole_height_range=(0.02, 0.06),
                        hole_width_range=(0.02, 0.06),
                        fill=0,
                        fill_mask=None,
                        p=1.0,
                    ),
                ],
                p=X,
            )
            if heavy
            else A.PixelDropout(dropout_prob=0.02, drop_value=0, p=x)
        ),
        A.InvertImg(p=0.15 if heavy else 0.05),
        # add colour: imgaug Add((-10, 10), per_channel=0.5) and AddToHueAndSaturation((-20, 20))
        A.OneOf(
            [
                A.RGBShift(r_shift_limit=10, g_shift_limit=10, b_shift_limit=10, p=1.0),
                A.HueSaturationValue(hue_shift_limit=14, sat_shift_limit=20, val_shift_limit=10, p=1.0),
            ],
            p=X,
        ),
        # grayscale: imgaug Grayscale(alpha=(0, 1)) = saturation factor 1 - alpha
        A.ColorJitter(brightness=(1, 1), contrast=(1, 1), saturation=(0.0, 1.0), hue=(0, 0), p=X),
    ]
    if heavy:
        rare += [
            A.OneOf(
                [
                    A.MultiplicativeNoise(multiplier=(0.5, 1.5), per_channel=False, p=0.5),
                    A.MultiplicativeNoise(multiplier=(0.5, 1.5), per_channel=True, p=0.5),
                ],
                p=X,
            ),
            A.ColorJitter(brightness=(1, 1), contrast=(0.5, 2.0), saturation=(1, 1), hue=(0, 0), p=X),
            A.ElasticTransform(alpha=40.0, sigma=5.0, fill=0, fill_mask=0, p=0.3),
            GridWarp(scale=(0.01, 0.05), nb_rows=4, nb_cols=4, p=0.3),
        ]
    return frequent + [A.SomeOf(rare, n=5 if heavy else 3, replace=False, p=1.0)]


def _seed_tree(node, seed_seq: np.random.SeedSequence) -> None:
    """Give every transform of a (nested) albumentations pipeline its own seed drawn from ``seed_seq``.

    albumentations 2.0.8's ``set_random_seed`` hands the *same* seed to every child, which makes e.g. two
    transforms with p=0.5 always fire together; parents are seeded before their children, which then override.
    """
    A = _albumentations()
    nodes = []

    def walk(t):
        if isinstance(t, (A.BasicTransform, A.BaseCompose)):
            nodes.append(t)
        if isinstance(t, A.BaseCompose):
            for child in t.transforms:
                walk(child)

    walk(node)
    seeds = seed_seq.generate_state(len(nodes), np.uint32)
    for t, s in zip(nodes, seeds):
        t.set_random_seed(int(s))


class Augmenter:
    """A seeded RGB(-D) augmentation pipeline; build one with :func:`augmentation`.

    ``aug(rgb, masks=None, depth=None, rng=None) -> (rgb, masks, depth)``:

    - ``rgb`` (H, W, 3) uint8 -> (H, W, 3) uint8 (the image size is kept: crops are resized back, affine warps
      pad with black).
    - ``masks``: a list of (H, W) bool or an (N, H, W) bool array of instance masks -> the same kind of container
      of bool masks, moved with the image (nearest neighbour; padding False). Colour, noise, blur and dropout never
      change them (dropout hides pixels of the image only, like an occluder the masks do not know of).
    - ``depth`` (H, W) float metres -> float32 moved with the image (nearest neighbour, so no mixed depths;
      padding 0 = no measurement); it never sees colour, noise or blur transforms.
    - Randomness: with ``rng`` (a ``numpy.random.Generator``) one 128-bit seed is drawn from it for the call;
      without, from the augmenter's own generator seeded by ``seed``. Either way the same seed gives the same
      bytes. The pipeline's state is re-seeded on each call, so one Augmenter must not be shared between threads.
    """

    def __init__(self, preset: str, seed: int | None = None):
        if preset not in AUGMENT_PRESETS:
            raise unknown("augmentation preset", preset, AUGMENT_PRESETS)
        self.preset = preset
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._compose = None

    def __repr__(self) -> str:
        return f"Augmenter(preset={self.preset!r}, seed={self.seed!r})"

    @property
    def compose(self):
        """The underlying ``albumentations.Compose`` (None for preset ``"none"``)."""
        if self._compose is None and self.preset != "none":
            A = _albumentations()
            self._compose = A.Compose(
                _transforms(self.preset),
                additional_targets={"depth": "mask"},
                mask_interpolation=cv2.INTER_NEAREST,
                seed=0,
            )
        return self._compose

    def __call__(self, rgb, masks=None, depth=None, rng: np.random.Generator | None = None):
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or rgb.size == 0:
            raise ConfigError(f"rgb must be an (H, W, 3) uint8 image; got shape {rgb.shape}, dtype {rgb.dtype}")
        H, W = rgb.shape[:2]
        as_array = isinstance(masks, np.ndarray)
        mask_stack = None
        if masks is not None:
            mask_stack = np.asarray(masks) if as_array else _stack_masks(masks, (H, W))
            if mask_stack.ndim != 3 or mask_stack.shape[1:] != (H, W):
                raise ConfigError(f"masks must be (H, W) = {(H, W)} each; got shape {mask_stack.shape}")
        if depth is not None:
            depth = check_depth(depth)
            if depth.shape != (H, W):
                raise ConfigError(f"depth must have the image's shape {(H, W)}; got {depth.shape}")
        if rng is not None:
            check_rng(rng)
        seed = (rng if rng is not None else self._rng).integers(0, 2**32, size=4, dtype=np.uint64)

        if self.preset == "none":
            out_rgb, out_masks = rgb.copy(), None if mask_stack is None else mask_stack.astype(bool, copy=True)
            out_depth = None if depth is None else depth.astype(np.float32, copy=True)
        else:
            compose = self.compose
            _seed_tree(compose, np.random.SeedSequence([int(s) for s in seed]))
            data = {"image": np.ascontiguousarray(rgb)}
            if mask_stack is not None and len(mask_stack):
                data["masks"] = [np.ascontiguousarray(m, dtype=np.uint8) for m in mask_stack]
            if depth is not None:
                data["depth"] = np.ascontiguousarray(depth, dtype=np.float32)
            res = compose(**data)
            out_rgb = np.ascontiguousarray(res["image"], dtype=np.uint8)
            out_masks = None
            if mask_stack is not None:
                out_masks = (
                    np.stack([np.asarray(m) > 0 for m in res["masks"]])
                    if len(mask_stack)
                    else np.zeros((0, H, W), bool)
                )
            out_depth = None if depth is None else np.ascontiguousarray(res["depth"], dtype=np.float32)
        if out_masks is not None and not as_array:
            out_masks = list(out_masks)
        if out_rgb.shape != rgb.shape:  # every preset keeps the size; guard against albumentations changes
            raise ConfigError(f"augmentation changed the image shape {rgb.shape} -> {out_rgb.shape}")
        return out_rgb, out_masks, out_depth


def _stack_masks(masks: Sequence, shape: tuple[int, int]) -> np.ndarray:
    masks = [np.asarray(m) for m in masks]
    if not masks:
        return np.zeros((0,) + shape, bool)
    bad = [m.shape for m in masks if m.shape != shape]
    if bad:
        raise ConfigError(f"masks must be (H, W) = {shape} each; got {bad[0]}")
    return np.stack(masks)


def augmentation(preset: str, seed: int | None = None) -> Augmenter:
    """A seeded :class:`Augmenter` for ``preset`` in :data:`AUGMENT_PRESETS`, after the thesis' Table 4.1.

    - ``"none"``: copies. ``"flip"``: horizontal flip with p = 0.5 (the thesis' "flip only" training).
    - ``"medium"`` / ``"heavy"``: the "frequently used" transforms in sequence (each with its own probability),
      then ``SomeOf`` 3 (medium) / 5 (heavy) of the "rarely used" ones, each applied with probability 0.5 / 0.6
      once picked (0.25 for medium's lighter "x" entries). Table 4.1 mirrors the imgaug README's example pipeline
      ("apply to most images" + "SomeOf((0, 5)) less important augmenters"); its parameters are used here:

    ==================  ===============================================  ========================================
    Table 4.1           medium                                           heavy
    ==================  ===============================================  ========================================
    flip horizontal     HorizontalFlip p .5                              same
    flip vertical (x)   VerticalFlip p .1                                VerticalFlip p .2
    chop & fill         CropAndPad(percent -5..10 %, keep size) p .5     same
    affine              Affine(scale .8-1.2, translate +-20 %, rotate    same
                        +-45 deg, shear +-16 deg) p .5
    light contrast      ColorJitter(contrast .75-1.5) p .5               --
    multiply colour     MultiplicativeNoise .8-1.2 (20 % per channel)    (rare) MultiplicativeNoise .5-1.5
    blur                OneOf GaussianBlur s 0-3, Blur 3-7, MedianBlur   same, MedianBlur 3-11
                        3-7
    sharpen             Sharpen(alpha 0-1, lightness .75-1.5)            same
    emboss              Emboss(alpha 0-1, strength 0-2)                  same
    edge detection (x)  EdgeDetect(alpha 0-.5) in blobs, p .25           EdgeDetect(alpha .5-1) in blobs
    noise (x)           GaussNoise(std 0-2 % of 255), p .25              GaussNoise(std 0-5 %)
    dropout (x)         PixelDropout 2 %, p .25                          OneOf PixelDropout 5 %, CoarseDropout
    invert colour (x)   InvertImg p .05                                  InvertImg p .15
    add colour          OneOf RGBShift +-10, HueSaturationValue          same
                        (hue +-14 = +-28 deg, sat +-20, val +-10)
    contrast            --                                               ColorJitter(contrast .5-2)
    grayscale           ColorJitter(saturation 0-1) = partial gray       same
    elastic             --                                               ElasticTransform(alpha 40, sigma 5) p .3
    piecewise affine    --                                               GridWarp(scale 1-5 %, 4x4) p .3
    ==================  ===============================================  ========================================
    """
    return Augmenter(preset, seed)
