"""Domain randomization (``randomize:`` in a preset): what each part draws reaches the compiled scene, the
rendered ground truth stays exact, the draws are seeded, and presets without the block draw nothing."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tablesim import paths
from tablesim.errors import ConfigError
from tablesim.geometry import hue_distance, rgb_to_hsv255
from tablesim.presets import load_preset
from tablesim.randomize import Randomization, blackbody_rgb
from tablesim.render import Renderer
from tablesim.scene import draw_scene, sample_scene, saturated_hues
from tablesim.seeding import sample_rng
from test_render import _check_amodal_is_projection, _table_depth_error

from conftest import SMALL_CAMERA


def _preset(base: str = "thesis", **randomize):
    from dataclasses import replace

    return replace(load_preset(base, camera=dict(SMALL_CAMERA), num_objects=4, exact=True),
                   randomize=Randomization.from_dict(randomize))


def _yaw_pitch(T_world_cam):
    z = T_world_cam[:3, 2]  # the optical axis (OpenCV z) in the world
    return math.atan2(z[1], z[0]), math.asin(-z[2])


def test_camera_pan_and_tilt_turn_the_view_by_the_drawn_angles():
    base = sample_scene(_preset(camera={}), sample_rng(5, 0))
    turned = sample_scene(_preset(camera={"pan": 0.1, "tilt": 0.05}), sample_rng(5, 0))
    assert turned.randomized.view.pan == 0.1 and turned.view.tilt == 0.05
    (y0, p0), (y1, p1) = _yaw_pitch(base.camera().T_world_cam), _yaw_pitch(turned.camera().T_world_cam)
    assert y1 - y0 == pytest.approx(0.1, abs=2e-3)  # the head turns about the vertical
    assert p1 - p0 == pytest.approx(0.05, abs=2e-3)  # the camera looks further down
    shifted = sample_scene(_preset(camera={"shift": 0.03}), sample_rng(5, 0))
    assert 0 < np.abs(shifted.view.shift).max() <= 0.03


def test_a_randomized_scene_renders_exact_ground_truth():
    p = _preset(camera={"pan": [-0.1, 0.1], "tilt": [-0.05, 0.05], "roll": [-0.03, 0.03], "shift": 0.03},
                lights={}, materials={})
    scene = sample_scene(p, sample_rng(2, 0))
    with Renderer(160, 120) as r:
        f = r.render(scene)
        assert _table_depth_error(r, scene, f) < 1e-3
    _check_amodal_is_projection(f)


@pytest.mark.parametrize("camera", [None, {"fx": 115.0, "fy": 101.0, "cx": 83.0, "cy": 57.5}])
def test_a_drawn_focal_length_renders_exactly_with_the_image_s_own_k(camera):
    """``focal`` scales the preset's fx and fy per view; the frame's K is the drawn one and the render follows it
    (table depth along its rays, masks = the models projected through it), for a centred camera (MuJoCo's field
    of view) and an off-centre one with fx != fy (MuJoCo's intrinsic camera)."""
    from dataclasses import replace

    p = _preset(camera={"focal": [0.8, 1.25]})
    if camera is not None:
        p = replace(p, camera=replace(p.camera, **camera))
    base = p.intrinsics()
    with Renderer(160, 120) as r:
        for k in range(2):
            scene = sample_scene(p, sample_rng(3, k))
            factor = scene.view.focal
            assert 0.8 <= factor <= 1.25 and factor != 1.0
            f = r.render(scene)
            np.testing.assert_allclose(f.camera.K[[0, 1], [0, 1]], [base.fx * factor, base.fy * factor])
            np.testing.assert_allclose(f.camera.K[:2, 2], [base.cx, base.cy])
            assert _table_depth_error(r, scene, f) < 1e-3
            _check_amodal_is_projection(f)
    plain = sample_scene(_preset(camera={"pan": [-0.1, 0.1]}), sample_rng(3, 0))
    assert plain.view.focal == 1.0 and plain.intrinsics == _preset().intrinsics()  # no focal: nothing drawn


def test_a_focal_draw_is_refused_with_a_distorted_camera(tmp_path):
    (tmp_path / "p.yaml").write_text("scene: table\nclasses: [cube]\nnum_objects: 1\n"
                                     "camera: {distortion: [-0.2, 0.0, 0.0, 0.0, 0.0]}\n"
                                     "randomize: {camera: {focal: [0.9, 1.1]}}\n")
    with pytest.raises(ConfigError, match="focal scales a pinhole K, but the camera has lens distortion"):
        load_preset(str(tmp_path / "p.yaml"))


def test_lights_and_materials_reach_the_model():
    p = _preset(lights={"count": [3, 3], "temperature": [2700, 2700], "shadows": 1.0}, materials={"table": "checker"})
    scene = sample_scene(p, sample_rng(1, 0))
    m, drawn = scene.model, scene.randomized
    assert len(drawn.lights) == 3 and m.nlight >= 3
    on = np.flatnonzero(m.light_diffuse.max(1) > 0)
    assert len(on) == 3 and m.light_castshadow[on].sum() == 1
    warm = m.light_diffuse[on[0]]
    assert warm[0] > warm[1] > warm[2]  # 2700 K: orange
    table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, "scene_table")
    tex = m.mat_texid[table, mujoco.mjtTextureRole.mjTEXROLE_RGB]
    assert tex >= 0 and m.tex_width[tex] == 256 and drawn.textures["table"].kind == "checker"
    # the object hues keep the thesis margin from the table's saturated colours
    table_hues = saturated_hues(drawn.colours())
    if table_hues.size:
        hues = np.array([o.hue for o in scene.objects])
        assert hue_distance(hues[:, None], table_hues[None, :]).min() >= 15.0 - 1e-9


def test_blackbody_colours():
    white, warm, cold = blackbody_rgb(6500), blackbody_rgb(2700), blackbody_rgb(12000)
    assert white.min() > 0.8 and warm[0] == 1.0 and warm[2] < 0.5 and cold[2] == 1.0 and cold[0] < 0.95
    hsv = rgb_to_hsv255(np.stack([warm, cold]))
    assert hsv[0, 0] < 60 and 180 < hsv[1, 0] < 260  # orange vs blue


def test_bad_blocks_are_refused(tmp_path):
    for block, message in (({"camera": {"pan": [0.2, -0.2]}}, "low <= high"),
                           ({"camera": {"zoom": 1}}, "unknown keys"),
                           ({"camera": {"focal": [0.2, 1.0]}}, "camera.focal"),
                           ({"lights": {"count": [0, 9]}}, "lights.count"),
                           ({"materials": {"table": ["marble"]}}, "texture kinds"),
                           ({"materials": {"textures": str(tmp_path)}}, "PNG images"),
                           ({"materials": {"image_share": 0.5}}, "no textures folder"),
                           ({"wind": {}}, "unknown keys")):
        with pytest.raises(ConfigError, match=message):
            Randomization.from_dict(block)


def test_the_randomized_preset_gives_the_same_bytes_with_1_and_2_workers(tmp_path_factory):
    from tablesim.dataset.generate import GenerateConfig, generate

    digests = []
    for workers in (1, 2):
        ds = tmp_path_factory.mktemp(f"rand{workers}") / "ds"
        generate(ds, GenerateConfig(camera=dict(SMALL_CAMERA), num=4, preset="randomized", seed=3,
                                    split="train=0.5,val=0.5", shard_size=1), workers=workers, show_progress=False)
        h = hashlib.sha256()
        for f in sorted(p for p in ds.rglob("*") if p.is_file() and p.suffix == ".png"):
            h.update(f.relative_to(ds).as_posix().encode() + f.read_bytes())
        digests.append(h.hexdigest())
    assert digests[0] == digests[1]


def test_a_dataset_of_drawn_focal_lengths_keeps_each_image_s_k(tmp_path):
    """randomized_k: camera.json holds the preset's K, each image's cam_K (BOP and COCO) its own drawn one, the
    dataset reader and `tablesim check` take them; a cam_K off the drawn form is a named problem."""
    import json

    from tablesim.dataset.check import check_dataset
    from tablesim.dataset.generate import GenerateConfig, generate
    from tablesim.dataset.reader import DatasetReader

    ds = tmp_path / "ds"
    generate(ds, GenerateConfig(camera=dict(SMALL_CAMERA), num=4, preset="randomized_k", seed=3,
                                split="train=1"), workers=1, show_progress=False)
    base = load_preset("randomized_k", camera=dict(SMALL_CAMERA)).intrinsics()
    cam = json.loads((ds / "bop" / "camera.json").read_text())
    assert (cam["fx"], cam["fy"], cam["cx"], cam["cy"]) == (base.fx, base.fy, base.cx, base.cy)
    path = ds / "bop" / "train" / "000000" / "scene_camera.json"
    scene_camera = json.loads(path.read_text())
    fx = [v["cam_K"][0] / base.fx for v in scene_camera.values()]
    assert len(set(fx)) == 4 and all(0.85 <= f <= 1.3 for f in fx)
    coco = json.loads((ds / "coco" / "train.json").read_text())
    assert sorted(im["cam_K"][0][0] for im in coco["images"]) == sorted(v["cam_K"][0] for v in scene_camera.values())
    read = [s.camera.K[0, 0] for s in DatasetReader(ds).split("train")]
    assert read == [v["cam_K"][0] for v in scene_camera.values()]
    assert check_dataset(ds) == []
    first = next(iter(scene_camera.values()))
    first["cam_K"][2] += 3.0  # the principal point moved: no focal draw gives that
    path.write_text(json.dumps(scene_camera))
    assert any("scaled by one factor in [0.85, 1.3]" in p.message for p in check_dataset(ds))


def test_presets_without_the_block_draw_nothing():
    for name in ("thesis", "clutter", "grasp4", "shelf"):
        assert load_preset(name).randomize is None
    scene = sample_scene(load_preset("thesis", camera=dict(SMALL_CAMERA)), sample_rng(0, 0))
    assert scene.randomized is None


def _views_preset(tmp_path, views: int = 3):
    text = (Path(paths.scenes_dir()) / "presets" / "randomized.yaml").read_text()
    path = tmp_path / "views.yaml"
    path.write_text(text + f"views: {views}\n")
    return path


def test_views_of_one_layout_share_the_world_and_differ_in_camera(tmp_path_factory):
    from tablesim.dataset.generate import GenerateConfig, generate
    from tablesim.dataset.reader import DatasetReader

    preset = _views_preset(tmp_path_factory.mktemp("viewspreset"))
    digests, records = [], None
    for workers in (1, 2):
        ds = tmp_path_factory.mktemp(f"views{workers}") / "ds"
        generate(ds, GenerateConfig(camera=dict(SMALL_CAMERA), num=6, preset=str(preset), seed=4,
                                    split="train=0.5,val=0.5", shard_size=2), workers=workers, show_progress=False)
        h = hashlib.sha256()
        for f in sorted(p for p in ds.rglob("*") if p.is_file() and p.suffix in (".png", ".json")
                        and p.name != "dataset.json"):
            h.update(f.relative_to(ds).as_posix().encode() + f.read_bytes())
        digests.append(h.hexdigest())
        records = records or [json.loads(p.read_text()) for p in sorted((ds / "records").glob("*.json"))]
    assert digests[0] == digests[1]  # shards of 2 split a layout's 3 views across workers: same bytes
    for group in (records[0:3], records[3:6]):
        worlds = [{o["instance_id"]: o["T_world_obj"] for o in r["objects"]} for r in group]
        assert worlds[0] == worlds[1] == worlds[2]  # one settled layout
        cams = [np.asarray(r["T_world_cam"]) for r in group]
        assert not np.allclose(cams[0], cams[1]) and not np.allclose(cams[1], cams[2])
    assert records[0]["objects"] != records[3]["objects"]
    split = DatasetReader(ds).split("train")
    assert len(split) == 3


def test_views_need_aligned_splits_and_a_camera_block(tmp_path):
    from dataclasses import replace

    from tablesim.dataset.generate import GenerateConfig, generate

    with pytest.raises(ConfigError, match="randomize.camera"):
        replace(load_preset("thesis"), views=2)
    with pytest.raises(ConfigError, match="multiple of 3"):
        generate(tmp_path / "ds", GenerateConfig(num=4, preset=str(_views_preset(tmp_path)),
                                                 split="train=0.5,val=0.5"), show_progress=False)


def test_distractors_hide_objects_but_are_never_annotated():
    """A distractor moved onto the line of sight to an object: its pixels are background in the instance image,
    the object's visible mask loses them, its amodal mask keeps them, and it is in no annotation."""
    p = _preset(distractors={"count": [3, 3], "size": [0.04, 0.05], "shapes": ["sphere"]})
    scene = sample_scene(p, sample_rng(0, 0))
    assert len(scene.distractor_bodies) >= 1 and len(scene.objects) == 4
    m, d = scene.model, scene.data
    with Renderer(160, 120) as r:
        before = r.render(scene)
        target = scene.objects[0]
        c, o = scene.camera().T_world_cam[:3, 3], scene.T_world_obj(target)[:3, 3]
        adr = m.jnt_qposadr[m.body_jntadr[scene.distractor_bodies[0]]]
        d.qpos[adr : adr + 3] = c + 0.8 * (o - c)  # between the camera and the object, nearer the object
        mujoco.mj_forward(m, d)
        f = r.render(scene)
        g2i = np.zeros(m.ngeom, np.int32)
        g2i[m.body_geomadr[scene.distractor_bodies[0]]] = 99
        extra = r.render_ids(m, d, scene.camera_id, g2i) == 99
    assert f.distractors == len(scene.distractor_bodies) and len(f.objects) == 4
    cut = f.amodal_mask(target.instance_id) & extra
    assert cut.sum() > 20
    assert not f.instances[extra].any()  # distractor pixels are background
    assert not (cut & f.visible_mask(target.instance_id)).any()
    assert np.array_equal(f.amodal_mask(target.instance_id), before.amodal_mask(target.instance_id))
    assert f.objects[0].visib_fract < before.objects[0].visib_fract


def test_a_dataset_records_its_distractors(tmp_path_factory):
    import json as _json

    from tablesim.dataset.check import check_dataset
    from tablesim.dataset.generate import GenerateConfig, generate

    ds = tmp_path_factory.mktemp("distr") / "ds"
    generate(ds, GenerateConfig(camera=dict(SMALL_CAMERA), num=2, preset="randomized", seed=1, split="val=1"),
             show_progress=False)
    assert check_dataset(ds) == []
    coco = _json.loads((ds / "coco" / "val.json").read_text())
    records = [_json.loads(p.read_text()) for p in sorted((ds / "records").glob("*.json"))]
    for img, rec in zip(coco["images"], records):
        assert img.get("tablesim_distractors", 0) == rec.get("distractors", 0)
        assert img.get("tablesim_tinted_light") is True and rec.get("tinted_light") is True  # randomized lights
        assert sum(a["image_id"] == img["id"] for a in coco["annotations"]) == len(rec["objects"])


def test_object_finish_reaches_the_compiled_model_and_hues_stay():
    p = _preset(materials={"table": "flat", "object_specular": [0.1, 0.4], "object_shininess": [0.6, 0.9]})
    scene = draw_scene(p, sample_rng(4, 0))
    finish = scene.randomized.object_finish
    assert len(finish) == len(scene.objects) == 4
    for o, f in zip(scene.objects, finish):
        mat = scene.model.geom_matid[o.geom_id]
        name = mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_MATERIAL, mat)
        assert mat >= 0 and name == f"object_finish_{o.instance_id:02d}"
        assert 0.1 <= f.specular <= 0.4 and 0.6 <= f.shininess <= 0.9
        assert scene.model.mat_specular[mat] == pytest.approx(f.specular)
        assert scene.model.mat_shininess[mat] == pytest.approx(f.shininess)
        assert np.allclose(scene.model.geom_rgba[o.geom_id], o.rgba)  # the object's hue colour is kept
    assert len({f.specular for f in finish}) == 4  # drawn per object
    only = draw_scene(_preset(materials={"object_shininess": [0.2, 0.2]}), sample_rng(4, 0)).randomized.object_finish
    assert all(f.specular is None and f.shininess == 0.2 for f in only)


def test_object_finish_is_drawn_after_everything_else():
    """With and without the finish keys a scene draws the same layout, hues and arm poses, and the finish draws
    are the stream's last: presets without them keep every draw, and so their bytes."""
    from tablesim.randomize import draw_object_finish

    plain, finished = _preset(materials={"table": "flat"}), _preset(
        materials={"table": "flat", "object_specular": [0.0, 0.5], "object_shininess": [0.0, 1.0]})
    rng_a, rng_b = sample_rng(4, 0), sample_rng(4, 0)
    a, b = draw_scene(plain, rng_a), draw_scene(finished, rng_b)
    assert a.randomized.object_finish == () and (a.model.geom_matid[a.object_geoms] == -1).all()
    assert [o.hue for o in a.objects] == [o.hue for o in b.objects]
    assert np.array_equal(a.data.qpos, b.data.qpos)  # objects and arms where they were
    draw_object_finish(finished.randomize.materials, rng_a, len(a.objects))  # the plain stream, then the finish
    assert rng_a.bit_generator.state == rng_b.bit_generator.state
    assert load_preset("randomized").randomize.materials.object_finish  # the randomized preset has it
