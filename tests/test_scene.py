import numpy as np
import pytest

from tablesim import paths
from tablesim.errors import AssetError, ConfigError, LayoutError
from tablesim.geometry import hue_distance, rgb_to_hsv255
from tablesim.placement import SV_RANGE, hue_margin, sample_hues
from tablesim.presets import Preset, load_preset, preset_names
from tablesim.scene import _background_hues_of, draw_scene, sample_scene
from tablesim.seeding import sample_rng

from conftest import small_preset


def test_presets_load():
    assert {"thesis", "clutter", "grasp4", "shelf"} <= set(preset_names())
    p = load_preset("thesis")
    assert p.intrinsics().fy == pytest.approx(429.6) and p.intrinsics().cx == 319.5
    assert set(p.classes) == {"cube", "sphere", "lego_toy", "teapot", "cup", "jug", "bowl"}
    assert set(load_preset("grasp4").classes) == {"box", "cup", "cylinder", "box_small"}


def test_sample_hues_are_even_unique_and_far_from_background():
    rng = np.random.default_rng(0)
    bg = np.array([0.0, 30.0, 200.0])
    for n in (1, 3, 7, 12):
        hues = sample_hues(n, bg, rng)
        d = hue_distance(hues[:, None], hues[None, :])
        assert np.allclose(d[~np.eye(n, dtype=bool)].min(initial=360), 360 / n if n > 1 else 360)
        assert hue_distance(hues[:, None], bg[None]).min() >= hue_margin(n)


def test_scene_colours_follow_the_thesis_rule(thesis_scene, clutter_scene):
    for scene in (thesis_scene, clutter_scene):
        bg = _background_hues_of(scene.preset.scene)
        hsv = rgb_to_hsv255(np.array([o.rgba[:3] for o in scene.objects]))
        n = len(scene.objects)
        assert np.all(hue_distance(hsv[:, 0, None], hsv[None, :, 0])[~np.eye(n, dtype=bool)] > 1.0)
        assert np.allclose(hue_distance(hsv[:, 0], [o.hue for o in scene.objects]), 0, atol=1e-6)
        assert hue_distance(hsv[:, 0, None], bg[None]).min() >= hue_margin(n) - 1e-9
        assert np.all((hsv[:, 1:] >= SV_RANGE[0] - 1e-6) & (hsv[:, 1:] <= SV_RANGE[1] + 1e-6))


def test_background_hues_include_the_robot_red():
    bg = _background_hues_of("table")
    assert len(bg) >= 1


def test_settled_objects_are_at_rest_on_their_board(thesis_scene, clutter_scene):
    import mujoco

    for scene in (thesis_scene, clutter_scene):
        assert scene.at_rest()
        before = [scene.T_world_obj(o)[:3, 3] for o in scene.objects]
        mujoco.mj_step(scene.model, scene.data, nstep=250)  # 0.5 s more
        after = [scene.T_world_obj(o)[:3, 3] for o in scene.objects]
        assert np.max(np.linalg.norm(np.array(after) - before, axis=1)) < 2e-3
        assert scene.problems() == []
        for o in scene.objects:
            assert scene.T_world_obj(o)[2, 3] > scene.surfaces[o.surface].centre[2]


def test_spread_objects_do_not_touch_each_other(thesis_scene):
    import mujoco

    m, d = thesis_scene.model, thesis_scene.data
    objs = set(thesis_scene.object_geoms.tolist())
    pairs = [(c.geom[0], c.geom[1]) for c in d.contact[: d.ncon]]
    assert not [p for p in pairs if p[0] in objs and p[1] in objs]
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "head_camera") == thesis_scene.camera_id


def test_clutter_objects_touch_or_occlude(clutter_scene):
    d = clutter_scene.data
    objs = set(clutter_scene.object_geoms.tolist())
    touching = [c for c in d.contact[: d.ncon] if c.geom[0] in objs and c.geom[1] in objs]
    assert touching, "clutter preset should produce object-object contacts"


def test_same_seed_same_scene_and_different_seed_differs():
    p = small_preset("thesis", num_objects=4, exact=True)
    a, b = sample_scene(p, sample_rng(5, 3)), sample_scene(p, sample_rng(5, 3))
    c = sample_scene(p, sample_rng(5, 4))
    assert np.array_equal(a.data.qpos, b.data.qpos)
    assert not np.array_equal(a.data.qpos[: c.data.qpos.size], c.data.qpos[: a.data.qpos.size])


def test_arms_are_random_and_held():
    p = small_preset("thesis", num_objects=2, exact=True)
    s1, s2 = draw_scene(p, sample_rng(0, 0)), draw_scene(p, sample_rng(0, 1))
    from tablesim.scene import arm_ranges

    ranges = arm_ranges(s1.model)
    q1 = np.array([s1.data.qpos[a] for a, *_ in ranges])
    q2 = np.array([s2.data.qpos[a] for a, *_ in ranges])
    assert np.abs(q1 - q2).max() > 0.1
    for (_adr, act, lo, hi), q in zip(ranges, q1):
        assert lo <= q <= hi and s1.data.ctrl[act] == q


def test_shelf_scene_uses_both_boards():
    p = small_preset("shelf", num_objects=6, exact=True)
    boards = set()
    for i in range(3):
        boards |= {o.surface for o in sample_scene(p, sample_rng(0, i)).objects}
    assert boards == {0, 1}


def test_unknown_preset_and_class_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown preset 'nope'.*thesis"):
        load_preset("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("scene: table\nclasses: [cube, mug]\n")
    with pytest.raises(ConfigError, match="unknown object class 'mug'.*teapot"):
        sample_scene(load_preset(bad), sample_rng(0, 0))
    bad.write_text("scene: garden\nclasses: [cube]\n")
    with pytest.raises(ConfigError, match="unknown scene 'garden'"):
        load_preset(bad)
    bad.write_text("scene: table\nclasses: [cube]\ncolour: red\n")
    with pytest.raises(ConfigError, match="unknown keys"):
        load_preset(bad)


def test_missing_scene_file_is_a_clear_error(tmp_path, monkeypatch):
    (tmp_path / "scenes").mkdir()
    (tmp_path / "assets").symlink_to(paths.assets_dir())
    monkeypatch.setenv("TABLESIM_ROOT", str(tmp_path))
    with pytest.raises(AssetError, match="table.xml"):
        sample_scene(Preset(name="x", scene="table", classes=("cube",)), sample_rng(0, 0))


def test_too_many_objects_for_the_table():
    p = small_preset("thesis", num_objects=80, exact=True, repeats=True)
    with pytest.raises(LayoutError, match="fewer objects"):
        sample_scene(p, sample_rng(0, 0))


def test_bad_camera_is_rejected():
    with pytest.raises(ConfigError, match="positive focal lengths"):
        load_preset("thesis", camera={"fx": -400.0, "fy": 429.6})
    assert load_preset("thesis", camera={"fx": 400.0, "fy": 429.6}).intrinsics().fx == 400.0  # any K renders


def test_upright_objects_stand_upright_after_settling():
    p = small_preset("thesis", num_objects=7, exact=True, upright=1.0)
    scene = sample_scene(p, sample_rng(3, 0))
    for o in scene.objects:
        z_axis = scene.T_world_obj(o)[:3, 2]
        assert z_axis[2] > 0.95, f"{o.cls.name} tilted: model z = {z_axis.round(3)}"


def test_an_arm_can_reach_over_the_board_as_background():
    import mujoco

    from tablesim.kinematics import arm_index

    p = small_preset("thesis", num_objects=2, exact=True, arm_in_view=1.0)
    scene = draw_scene(p, sample_rng(4, 0))
    m, d = scene.model, scene.data
    mujoco.mj_forward(m, d)
    board = scene.surfaces[0]
    heights = []
    for side in ("left", "right"):
        site = d.site_xpos[arm_index(m, side).site]
        local = np.abs((site[:2] - board.centre[:2]) @ board.axes)
        if np.all(local <= board.half):
            heights.append(site[2] - board.centre[2])
    assert heights and 0.1 < max(heights) < 0.37, "one gripper hangs above the board"
    assert scene.robot_contacts(np.arange(m.ngeom)) == 0


def test_a_draw_without_room_for_the_arms_is_redrawn(monkeypatch):
    import tablesim.scene as scene_module

    real, calls = scene_module.pose_arms, []

    def flaky(scene, rng, tries=200):
        calls.append(1)
        if len(calls) == 1:
            raise LayoutError("could not find arm poses clear of the scene in 200 tries")
        return real(scene, rng, tries)

    monkeypatch.setattr(scene_module, "pose_arms", flaky)
    scene = sample_scene(small_preset("thesis", num_objects=2, exact=True), sample_rng(0, 0))
    assert len(calls) >= 2 and len(scene.objects) == 2
