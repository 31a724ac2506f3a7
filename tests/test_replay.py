import math

import numpy as np
import pytest

from tablesim.dataset.generate import GenerateConfig, generate
from tablesim.eval.replay import moving_frames, replay_scene, static_frames
from tablesim.geometry import rotation_angle
from tablesim.io import read_json, read_png

from conftest import SMALL_CAMERA


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "ds"
    generate(out, GenerateConfig(num=3, preset="clutter", seed=11, split="train=1", camera=dict(SMALL_CAMERA)),
             show_progress=False)
    return out


def test_replayed_scene_renders_the_stored_image(dataset, renderer):
    rec = read_json(dataset / "records" / "0000002.json")
    frame = renderer.render(replay_scene(dataset, 2))
    assert np.array_equal(frame.rgb, read_png(dataset / rec["rgb"], "rgb"))
    for o in rec["objects"]:
        assert np.array_equal(frame.visible_mask(o["instance_id"]), read_png(dataset / o["mask_visib"], "gray") > 0)


def test_static_protocol_gives_the_stored_truth_at_10_hz(dataset, renderer):
    rec = read_json(dataset / "records" / "0000000.json")
    frames = list(static_frames(replay_scene(dataset, 0), renderer, hz=10, seconds=1.0))
    assert [round(t, 3) for t, _ in frames] == [round(0.1 * k, 3) for k in range(11)]
    for _, frame in (frames[0], frames[-1]):
        for o, stored in zip(frame.objects, rec["objects"], strict=True):
            assert np.allclose(o.T_cam_obj.ravel(), stored["T_cam_obj"], atol=1e-9)


def test_moving_protocol_respects_speed_limits_and_is_seeded(dataset, renderer):
    hz = 10.0
    runs = [list(moving_frames(replay_scene(dataset, 1), renderer, np.random.default_rng(4), hz=hz, seconds=2.0))
            for _ in range(2)]
    frames = [f for _, f in runs[0]]
    for prev, cur in zip(frames, frames[1:]):
        for a, b in zip(prev.objects, cur.objects):
            assert np.linalg.norm(b.T_world_obj[:3, 3] - a.T_world_obj[:3, 3]) * hz <= 0.3 + 1e-6
            assert abs(b.T_world_obj[2, 3] - a.T_world_obj[2, 3]) < 1e-9
            assert rotation_angle(b.T_world_obj[:3, :3], a.T_world_obj[:3, :3]) * hz <= math.pi / 2 + 1e-6
    moved = max(np.linalg.norm(a.T_world_obj[:3, 3] - b.T_world_obj[:3, 3])
                for a, b in zip(frames[0].objects, frames[10].objects))
    assert moved > 0.01
    assert not np.array_equal(frames[0].rgb, frames[10].rgb)
    assert all(np.array_equal(a.rgb, b.rgb) for (_, a), (_, b) in zip(*runs))
