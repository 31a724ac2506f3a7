"""RGB augmentation presets (tablesim.augment) on small synthetic images."""

import numpy as np
import pytest

from tablesim import augment as A
from tablesim.errors import ConfigError

H, W = 120, 160


def test_none_returns_equal_copies():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    d = np.full((H, W), 1.2, np.float32)
    d[30:70, 20:60] = 0.9
    d[90:110, 120:150] = 0.0
    masks = [d > 1.0, d < 1.0]
    o_rgb, o_masks, o_depth = A.augmentation("none", seed=0)(rgb, masks, d)
    assert o_rgb is not rgb and np.array_equal(o_rgb, rgb)
    assert o_depth is not d and np.array_equal(o_depth, d)
    assert all(a is not b and np.array_equal(a, b) for a, b in zip(o_masks, masks))



def rgbd_sample(seed=0):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    masks = np.zeros((2, H, W), bool)
    masks[0, 20:60, 30:80] = True
    masks[1, 70:110, 90:150] = True
    depth = np.full((H, W), 1.2, np.float32)
    depth[masks[0]] = 0.9
    depth[masks[1]] = 1.0
    return rgb, masks, depth


@pytest.mark.parametrize("preset", A.AUGMENT_PRESETS)
def test_augmentation_presets_shapes_types_and_seeding(preset):
    rgb, masks, depth = rgbd_sample()
    keep = rgb.copy(), masks.copy(), depth.copy()
    aug = A.augmentation(preset, seed=7)
    outs = [aug(rgb, list(masks), depth) for _ in range(4)]
    for o_rgb, o_masks, o_depth in outs:
        assert o_rgb.shape == rgb.shape and o_rgb.dtype == np.uint8
        assert isinstance(o_masks, list) and len(o_masks) == 2
        assert all(m.dtype == bool and m.shape == (H, W) for m in o_masks)
        assert o_depth.shape == (H, W) and o_depth.dtype == np.float32 and np.isfinite(o_depth).all()
        # masks and depth go through the same geometric transforms with nearest sampling: still consistent
        assert set(np.unique(o_depth)) <= {0.0, np.float32(0.9), np.float32(1.0), np.float32(1.2)}
        assert (o_depth[o_masks[0]] == np.float32(0.9)).all() and (o_depth[o_masks[1]] == np.float32(1.0)).all()
    assert all(np.array_equal(a, b) for a, b in zip(keep, (rgb, masks, depth)))  # inputs untouched
    again = A.augmentation(preset, seed=7)(rgb, list(masks), depth)
    assert again[0].tobytes() == outs[0][0].tobytes() and again[2].tobytes() == outs[0][2].tobytes()
    assert all(np.array_equal(a, b) for a, b in zip(again[1], outs[0][1]))
    # array in -> array out; an rng passed per call decides alone
    a1 = A.augmentation(preset, seed=1)(rgb, masks, depth, rng=np.random.default_rng(42))
    a2 = A.augmentation(preset, seed=2)(rgb, masks, depth, rng=np.random.default_rng(42))
    assert isinstance(a1[1], np.ndarray) and a1[1].shape == masks.shape and a1[1].dtype == bool
    assert a1[0].tobytes() == a2[0].tobytes() and np.array_equal(a1[1], a2[1])
    if preset != "none":
        assert len({o[0].tobytes() for o in outs}) > 1  # successive calls differ


def test_flip_moves_image_masks_and_depth_together():
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[10, 20] = (255, 0, 0)
    mask = np.zeros((H, W), bool)
    mask[10, 20] = True
    depth = np.full((H, W), 1.0, np.float32)
    depth[10, 20] = 0.5
    aug = A.augmentation("flip", seed=3)
    seen = set()
    for _ in range(12):
        o_rgb, (o_mask,), o_depth = aug(rgb, [mask], depth)
        (v,), (u,) = np.nonzero(o_mask)
        assert v == 10 and u in (20, W - 1 - 20)
        assert tuple(o_rgb[v, u]) == (255, 0, 0) and o_rgb.sum() == 255
        assert o_depth[v, u] == np.float32(0.5) and (o_depth == np.float32(0.5)).sum() == 1
        seen.add(int(u))
    assert seen == {20, W - 1 - 20}


@pytest.mark.parametrize("preset", ["medium", "heavy"])
def test_depth_gets_no_photometric_changes(preset):
    rgb, masks, _ = rgbd_sample(1)
    depth = np.full((H, W), 1.25, np.float32)
    aug = A.augmentation(preset, seed=11)
    changed = 0
    for _ in range(12):
        o_rgb, o_masks, o_depth = aug(rgb, masks, depth)
        assert set(np.unique(o_depth)) <= {0.0, np.float32(1.25)}  # only moved or padded, never recoloured
        changed += not np.array_equal(o_rgb, rgb)
        assert o_masks.dtype == bool
    assert changed >= 10


def test_augmentation_errors():
    rgb, masks, depth = rgbd_sample()
    with pytest.raises(ConfigError, match="augmentation preset.*flip, heavy, medium, none"):
        A.augmentation("extreme")
    aug = A.augmentation("medium", seed=0)
    with pytest.raises(ConfigError, match="uint8"):
        aug(rgb.astype(np.float32))
    with pytest.raises(ConfigError, match="masks"):
        aug(rgb, [masks[0][:10]])
    with pytest.raises(ConfigError, match="depth"):
        aug(rgb, None, depth[:10])
    o_rgb, o_masks, o_depth = aug(rgb)
    assert o_masks is None and o_depth is None and o_rgb.shape == rgb.shape
    assert aug(rgb, [], depth)[1] == []


def test_importing_augment_does_not_import_albumentations():
    import subprocess
    import sys

    code = "import sys, tablesim.augment; print('albumentations' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
