"""Bad image content that ``tablesim check`` must catch (each passed as "ok" before the depth-vs-model and hue
checks), and clean datasets under every noise model that must still pass.

Each case: how the corruption is made, the file the problem must name and a fragment of its message."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from tablesim.dataset.check import check_dataset, format_problems
from tablesim.io import read_json, write_json

from conftest import small_dataset

SCENE = "bop/train/000000"
RGB0, RGB1 = f"{SCENE}/rgb/000000.png", f"{SCENE}/rgb/000001.png"
DEPTH0, DEPTH1 = f"{SCENE}/depth/000000.png", f"{SCENE}/depth/000001.png"
DEPTH_MSG = "to agree with the posed model"
HUE_MSG = "expected a mean hue of"
COLOURED_MSG = "of its pixels coloured"


def read(path: Path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def write(path: Path, image: np.ndarray) -> None:
    assert cv2.imwrite(str(path), image)


def edit(rel: str, change):
    """A corruption that replaces the PNG ``rel`` by ``change(its pixels)``."""
    def corrupt(ds: Path) -> None:
        write(ds / rel, change(read(ds / rel)))
    return corrupt


def swap(a: str, b: str):
    """A corruption that swaps the files ``a`` and ``b``."""
    def corrupt(ds: Path) -> None:
        tmp = ds / "swap.tmp"
        (ds / a).rename(tmp)
        (ds / b).rename(ds / a)
        tmp.rename(ds / b)
    return corrupt


def both(*corruptions):
    def corrupt(ds: Path) -> None:
        for c in corruptions:
            c(ds)
    return corrupt


def constant_depth(d: np.ndarray) -> np.ndarray:
    """Every pixel at the median of the valid depth (mostly the floor and table)."""
    return np.full_like(d, int(np.median(d[d > 0])))


def constant_object_depth(ds: Path) -> None:
    """Image 0's depth everywhere at the median depth under its objects' visible masks (the old coarse check of
    the pose's z against the depth passes it)."""
    d = read(ds / DEPTH0)
    visible = np.zeros(d.shape, bool)
    for mask in sorted((ds / SCENE / "mask_visib").glob("000000_*.png")):
        visible |= read(mask) > 0
    write(ds / DEPTH0, np.full_like(d, int(np.median(d[visible & (d > 0)]))))


def shifted_depth(ds: Path) -> None:
    """Image 0's valid depth 50 mm farther (in PNG units of camera.json's depth_scale, mm per unit)."""
    step = 50.0 / read_json(ds / "bop/camera.json")["depth_scale"]
    d = read(ds / DEPTH0)
    write(ds / DEPTH0, np.where(d > 0, d + round(step), 0).astype(d.dtype))


def wrong_coco_hue(ds: Path) -> None:
    """The first annotation's hue turned by 90 degrees."""
    coco = read_json(ds / "coco/train.json")
    ann = coco["annotations"][0]
    ann["hue"] = (ann["hue"] + 90.0) % 360.0
    write_json(ds / "coco/train.json", coco)


#: (name, corruption, the file the problem names, a fragment of its message)
CASES = [
    ("black rgb", edit(RGB0, np.zeros_like), RGB0, COLOURED_MSG),
    ("grey rgb", edit(RGB0, lambda im: cv2.cvtColor(cv2.cvtColor(im, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)),
     RGB0, COLOURED_MSG),
    ("rgb channels rotated (hues turned by 120 deg)", edit(RGB0, lambda im: im[..., [1, 2, 0]].copy()), RGB0,
     HUE_MSG),
    ("rgb mirrored left-right", edit(RGB0, lambda im: im[:, ::-1].copy()), RGB0, HUE_MSG),
    ("rgb swapped between two images", swap(RGB0, RGB1), RGB1, HUE_MSG),
    ("constant depth (the image's median)", edit(DEPTH0, constant_depth), DEPTH0, DEPTH_MSG),
    ("constant depth (the objects' median)", constant_object_depth, DEPTH0, DEPTH_MSG),
    ("depth 50 mm too far", shifted_depth, DEPTH0, DEPTH_MSG),
    ("depth mirrored left-right", edit(DEPTH0, lambda d: d[:, ::-1].copy()), DEPTH0, DEPTH_MSG),
    ("depth swapped between two images", swap(DEPTH0, DEPTH1), DEPTH1, DEPTH_MSG),
    ("rgb and depth swapped between two images (rgb)", both(swap(RGB0, RGB1), swap(DEPTH0, DEPTH1)), RGB0,
     HUE_MSG),
    ("rgb and depth swapped between two images (depth)", both(swap(RGB0, RGB1), swap(DEPTH0, DEPTH1)), DEPTH0,
     DEPTH_MSG),
    ("COCO annotation hue turned by 90 deg", wrong_coco_hue, RGB0, HUE_MSG),
]


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    return small_dataset(tmp_path_factory, "bad_input", num=4, preset="clutter", shard_size=2)


@pytest.mark.parametrize("corrupt, rel, fragment", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_content_is_found(clean, tmp_path, corrupt, rel, fragment):
    ds = tmp_path / "ds"
    shutil.copytree(clean, ds)
    corrupt(ds)
    problems = check_dataset(ds)
    hits = [p for p in problems if p.path == rel and fragment in p.message]
    assert hits, f"expected a problem of {rel} with {fragment!r}, found:\n{format_problems(problems)}"
    assert "expected" in hits[0].message and "found" in hits[0].message


@pytest.mark.parametrize("noise", ["none", "kinect", "heavy"])
def test_clean_dataset_with_noise_passes(tmp_path_factory, noise):
    ds = small_dataset(tmp_path_factory, f"noise_{noise}", num=4, preset="clutter", noise=noise,
                       split="train=0.5,val=0.5")
    problems = check_dataset(ds)
    assert problems == [], format_problems(problems)
