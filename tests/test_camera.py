import json
import math
import subprocess
import sys

import pytest

from tablesim.camera import DEFAULT_CAMERA, CameraConfig
from tablesim.errors import ConfigError
from tablesim.presets import load_preset


def test_default_camera_is_the_thesis_head_camera():
    c = DEFAULT_CAMERA
    assert (c.width, c.height, c.fx, c.fy, c.cx, c.cy) == (640, 480, 429.6, 429.6, 319.5, 239.5)
    assert (c.near, c.far, c.mount, c.shadow_size) == (0.4, 7.0, "head_camera", None)
    assert c.is_centred and c.size == (640, 480)
    assert math.isclose(c.intrinsics().fovy, 2 * math.atan(240 / 429.6))


def test_a_camera_without_fy_keeps_the_default_field_of_view():
    for w, h in ((160, 120), (320, 240), (1280, 960), (640, 360)):
        c = CameraConfig(w, h)
        assert c.fy == DEFAULT_CAMERA.scaled(w, h).fy and c.fx == c.fy
        assert (c.cx, c.cy) == ((w - 1) / 2, (h - 1) / 2)
    assert CameraConfig(160, 120).fy == 0.895 * 120  # the thesis camera's focal length per pixel of height


def test_scaled_keeps_the_field_of_view_and_the_pixel_centre_convention():
    c = CameraConfig(640, 480, fx=500.0, fy=430.0, cx=330.0, cy=250.0, near=0.3, far=5.0, mount="m")
    s = c.scaled(160, 120)
    assert (s.width, s.height, s.fx, s.fy) == (160, 120, 125.0, 107.5)
    assert (s.cx, s.cy) == ((330.0 + 0.5) / 4 - 0.5, (250.0 + 0.5) / 4 - 0.5)
    assert (s.near, s.far, s.mount) == (0.3, 5.0, "m")
    a, b = c.intrinsics(), s.intrinsics()
    assert math.isclose(a.fovy, b.fovy)
    k = a.scaled(0.25)
    assert (k.fx, k.fy, k.cx, k.cy) == (b.fx, b.fy, b.cx, b.cy)
    assert DEFAULT_CAMERA.scaled(160, 120).is_centred
    assert DEFAULT_CAMERA.scaled(640, 480) == DEFAULT_CAMERA


def test_the_config_holds_the_full_K():
    c = CameraConfig.from_dict({"width": 320, "height": 240, "fx": 220.0, "fy": 214.8, "cx": 150.0, "cy": 121.0})
    K = c.intrinsics().K
    assert K.tolist() == [[220.0, 0.0, 150.0], [0.0, 214.8, 121.0], [0.0, 0.0, 1.0]]
    assert not c.is_centred


def test_from_dict_parses_yaml_and_cli_values():
    c = CameraConfig.from_dict({"width": 320.0, "height": 240, "fy": 214, "near": 0.5, "far": 6, "mount": "head_camera",
                                "shadow_size": 2048})
    assert (c.width, c.height, c.fy, c.fx, c.near, c.far, c.shadow_size) == (320, 240, 214.0, 214.0, 0.5, 6.0, 2048)
    assert isinstance(c.width, int) and isinstance(c.fy, float)
    assert CameraConfig.from_dict({}) == DEFAULT_CAMERA


@pytest.mark.parametrize("d, match", [
    ({"widht": 320}, r"camera: unknown keys \['widht'\]; expected some of \['width', 'height'"),
    ({"width": 320.5}, r"camera.width: expected a whole number, found 320.5"),
    ({"width": "640"}, r"camera.width: expected a whole number, found '640'"),
    ({"fy": "wide"}, r"camera.fy: expected a number, found 'wide'"),
    ({"fy": True}, r"camera.fy: expected a number, found True"),
    ({"width": 0}, r"expected a positive image size in pixels, found 0x480"),
    ({"fy": -1.0}, r"expected positive focal lengths, found fx=-1.0, fy=-1.0"),
    ({"near": 8.0}, r"expected a sensor range 0 <= near < far \(m\), found near=8.0, far=7.0"),
    ({"mount": 3}, r"camera.mount: expected the MJCF camera's name \(text\), found 3"),
    ({"shadow_size": 0}, r"expected shadow_size to be a positive number of texels, found 0"),
    ([640, 480], r"camera: expected a mapping of camera fields, found \[640, 480\]"),
])
def test_bad_camera_blocks_are_clear_errors(d, match):
    with pytest.raises(ConfigError, match=match):
        CameraConfig.from_dict(d)


def test_presets_parse_their_camera_block_and_overrides():
    p = load_preset("thesis")
    assert p.camera == DEFAULT_CAMERA
    small = load_preset("thesis", camera={"width": 160, "height": 120, "fy": 107.4})
    assert small.camera == DEFAULT_CAMERA.scaled(160, 120)
    assert small.intrinsics() == DEFAULT_CAMERA.scaled(160, 120).intrinsics()
    assert load_preset("thesis", camera={"fy": 400.0}).camera.fx == 400.0  # fx follows an overridden fy
    whole = CameraConfig(320, 240, near=0.5)
    assert load_preset("clutter", camera=whole).camera is whole
    with pytest.raises(ConfigError, match=r"preset 'thesis' camera.fy: expected a number, found 'x'"):
        load_preset("thesis", camera={"fy": "x"})
    with pytest.raises(ConfigError, match=r"preset 'thesis' camera: unknown keys \['zoom'\]"):
        load_preset("thesis", camera={"zoom": 2})


def test_presets_and_the_camera_import_no_mujoco():
    code = "import sys, tablesim.presets, tablesim.placement, tablesim.camera; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_preset_without_a_camera_block_has_the_default_camera(tmp_path):
    path = tmp_path / "bare.yaml"
    path.write_text("scene: table\nclasses: [cube]\n")
    assert load_preset(path).camera == DEFAULT_CAMERA
    small = load_preset(path, camera={"width": 160, "height": 120}).camera
    assert small.fy == pytest.approx(DEFAULT_CAMERA.fy / 4) and small.fx == small.fy  # same view, not zoomed 4x
    path.write_text("scene: table\nclasses: [cube]\ncamera: [640, 480]\n")
    with pytest.raises(ConfigError, match=r"preset 'bare' camera: expected the block to be a mapping"):
        load_preset(path)


def test_a_new_image_size_alone_keeps_the_field_of_view():
    """``--width/--height`` without a focal length: the same vertical field of view, fx = fy, centred."""
    for w, h in [(160, 120), (320, 320), (1280, 720)]:
        cam = load_preset("thesis", camera={"width": w, "height": h}).intrinsics()
        assert cam.fy == pytest.approx(429.6 * h / 480) and cam.fx == cam.fy
        assert (cam.cx, cam.cy) == ((w - 1) / 2, (h - 1) / 2)
    given = load_preset("thesis", camera={"width": 160, "height": 120, "fy": 300.0}).intrinsics()
    assert given.fy == 300.0  # a focal length that is given is kept


# ---------------------------------------------------------------------------------------------- named cameras


def test_named_cameras_have_their_stated_k():
    from tablesim.camera import CAMERA_MODELS, camera_fields

    fr1 = CameraConfig.from_dict({"model": "kinect_v1_tum_fr1"})
    assert (fr1.fx, fr1.fy, fr1.cx, fr1.cy, fr1.near, fr1.far) == (517.3, 516.5, 318.6, 255.3, 0.8, 4.0)
    assert not fr1.is_centred
    d435 = CameraConfig.from_dict({"model": "realsense_d435_1280", "far": 2.0})  # keys beside model replace its
    assert d435.far == 2.0 and d435.size == (1280, 720)
    assert math.degrees(2 * math.atan(640 / d435.fx)) == pytest.approx(69.4, abs=0.05)  # the datasheet's FOV
    small = CameraConfig.from_dict({"model": "realsense_d435_640"})
    assert small.fy == pytest.approx(d435.fy * 480 / 720, abs=0.1)
    for name, model in CAMERA_MODELS.items():
        assert camera_fields(name) == model.fields and model.source and model.noise == "kinect"
    with pytest.raises(ConfigError, match="camera model 'kinect_v3'.*kinect_v1"):
        CameraConfig.from_dict({"model": "kinect_v3"})


def test_camera_files_bop_json_and_yaml(tmp_path):
    from tablesim.camera import camera_fields

    bop = tmp_path / "camera.json"
    bop.write_text(json.dumps({"cx": 325.26, "cy": 242.05, "depth_scale": 0.1, "fx": 572.41, "fy": 573.57,
                               "height": 480, "width": 640}))  # LM-O's camera.json
    f = camera_fields(bop)
    assert (f["width"], f["height"], f["fx"], f["fy"], f["cx"], f["cy"]) == (640, 480, 572.41, 573.57, 325.26, 242.05)
    block = tmp_path / "cam.yaml"
    block.write_text("model: kinect_v1\nwidth: 320\nheight: 240\nfx: 262.5\nfy: 262.5\ncx: 159.5\ncy: 119.5\n")
    assert camera_fields(block)["fx"] == 262.5 and camera_fields(block)["far"] == 4.0
    for bad, message in ((tmp_path / "none.json", "found none"), ("kinect", "named camera")):
        with pytest.raises(ConfigError, match=message):
            camera_fields(bad)
    broken = tmp_path / "broken.json"
    broken.write_text('{"width": 640, "height": 480, "fx": -1}')
    with pytest.raises(ConfigError, match="positive focal"):
        camera_fields(broken)
    broken.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="mapping of camera fields"):
        camera_fields(broken)


def test_cli_camera_with_a_new_size_keeps_its_field_of_view():
    import argparse

    from tablesim.cli import _camera_overrides

    args = argparse.Namespace(camera="kinect_v1_tum_fr1", width=160, height=120, fy=None)
    c = CameraConfig.from_dict(_camera_overrides(args))
    assert (c.width, c.height) == (160, 120)
    assert c.fx == pytest.approx(517.3 / 4) and c.fy == pytest.approx(516.5 / 4)
    assert c.cx == pytest.approx((318.6 + 0.5) / 4 - 0.5)  # the pixel-centre convention of CameraConfig.scaled


def test_a_dataset_with_an_off_centre_camera_passes_the_checker(tmp_path_factory):
    """Rendered with fx != fy and an off-centre principal point: the checker's depth-vs-posed-model and
    mask-vs-projection tests pass, and the BOP files carry that K."""
    from tablesim.dataset.check import check_dataset

    from conftest import small_dataset

    camera = {"width": 160, "height": 120, "fx": 131.0, "fy": 118.0, "cx": 74.2, "cy": 63.9}
    ds = small_dataset(tmp_path_factory, "oddcam", num=4, split="train=0.5,val=0.5", camera=camera)
    assert check_dataset(ds) == []
    written = json.loads((ds / "bop" / "camera.json").read_text())
    assert {k: written[k] for k in ("fx", "fy", "cx", "cy")} == {k: camera[k] for k in ("fx", "fy", "cx", "cy")}
