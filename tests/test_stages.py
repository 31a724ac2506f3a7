"""The stage registry: names, validation without building (no checkpoint is loaded), building by name or object."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tablesim.errors import AssetError, ConfigError
from tablesim.perception import stages
from tablesim.perception.pose import MaskPose
from tablesim.perception.refine import DonRefiner, GrabCutRefiner
from tablesim.perception.segment import DegradedSegmenter


def test_every_kind_lists_its_names():
    assert stages.names("segmenter") == ("gt", "degraded", "color", "learned", "results")
    assert stages.names("refiner") == ("none", "don", "grabcut")
    assert stages.names("pose") == ("mask", "mask_ray", "mesh")
    assert stages.names("tracker") == ("particle", "gaussian")
    assert [stages.report_name("pose", k) for k in stages.names("pose")] == ["mask_pose", "mask_pose_ray",
                                                                             "mesh_pose"]


@pytest.mark.parametrize("kind, name, match", [
    ("segmenter", "nope", "unknown segmenter 'nope'; expected one of: gt, degraded, color, learned, results"),
    ("refiner", "canny", "unknown refiner 'canny'; expected one of: none, don, grabcut"),
    ("pose", "pnp", "unknown pose estimator 'pnp'; expected one of: mask, mask_ray, mesh"),
    ("tracker", "kalman", "unknown tracker 'kalman'; expected one of: particle, gaussian"),
    ("detector", "x", "unknown stage kind 'detector'"),
])
def test_unknown_names_are_config_errors(kind, name, match):
    with pytest.raises(ConfigError, match=match):
        stages.validate(kind, name)


def test_checkpoints_are_checked_for_a_file_not_loaded(tmp_path):
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    stages.validate("segmenter", "learned", empty)  # an unreadable file: only building would find out
    with pytest.raises(AssetError, match="no file"):
        stages.validate("segmenter", "learned", tmp_path / "missing.pt")
    with pytest.raises(ConfigError, match="checkpoint is for the learned segmenter"):
        stages.validate("segmenter", "gt", empty)


def test_validating_the_learned_segmenter_imports_no_torch():
    code = ("import sys; from tablesim.perception import stages; stages.validate('segmenter', 'learned'); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    if "needs a trained checkpoint" in out.stderr:
        pytest.skip("no shipped checkpoint here")
    assert out.stdout.strip() == "False", out.stderr


def test_build_by_name_or_object():
    assert isinstance(stages.build("segmenter", "degraded"), DegradedSegmenter)
    assert isinstance(stages.build("refiner", "don"), DonRefiner)
    assert isinstance(stages.build("refiner", "grabcut"), GrabCutRefiner)
    assert stages.build("refiner", None) is None and stages.build("tracker", "none") is None
    ray = stages.build("pose", "mask_ray")
    assert isinstance(ray, MaskPose) and ray.bias == "ray_class"
    assert stages.build("tracker", "gaussian", seed=3).rng is not None

    def seg(rgb, depth, camera, truth=None, rng=None):
        return []

    assert stages.build("segmenter", seg) is seg
    with pytest.raises(ConfigError, match="callable pose estimator"):
        stages.build("pose", 3)
    with pytest.raises(ConfigError, match="initialize/update/add/score"):
        stages.build("tracker", object())
