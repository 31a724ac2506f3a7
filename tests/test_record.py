"""Episode recording (tablesim.envs.record): the HDF5 layout read by h5py itself, exact replay of states and
frames, MP4 output read by OpenCV, and clear errors for files that are not ours, truncated or of other versions."""

from __future__ import annotations

import json
import shutil

import cv2
import h5py
import mujoco
import numpy as np
import pytest

from tablesim import cli
from tablesim.envs.record import EpisodeFile, RecordEpisodes, get_state, replay
from tablesim.envs.tabletop import TableTopEnv
from tablesim.errors import ConfigError, DatasetError

W, H = 64, 48
STEPS = (4, 3)  # steps of the seeded episode and of the one reset without a seed


def _env(**kwargs):
    kwargs = {"obs_mode": "rgbd_seg", "control_mode": "ee_delta", "task": "pick", "width": W, "height": H,
              "visibility": False, **kwargs}
    return TableTopEnv(**kwargs)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Two episodes of random actions (the second reset without a seed), what the env returned, and the file."""
    path = tmp_path_factory.mktemp("rec") / "demos.h5"
    env = RecordEpisodes(_env(image_channels="first"), path)
    rng = np.random.default_rng(0)
    seen = []
    for seed, steps in zip((3, None), STEPS):
        obs, _ = env.reset(seed=seed)
        episode = {"obs": [obs], "actions": [], "rewards": [], "states": [get_state(env.unwrapped.scene.model,
                                                                                     env.unwrapped.scene.data)]}
        for _ in range(steps):
            a = rng.uniform(-1, 1, 10).astype(np.float32)
            obs, reward, *_ = env.step(a)
            episode["obs"].append(obs)
            episode["actions"].append(a)
            episode["rewards"].append(reward)
            episode["states"].append(get_state(env.unwrapped.scene.model, env.unwrapped.scene.data))
        seen.append(episode)
    assert not path.exists()  # written beside its name until closed
    env.close()
    assert path.exists() and list(path.parent.glob(".*tmp")) == []
    return path, seen


def test_the_file_has_the_robomimic_layout_when_h5py_reads_it(recording):
    path, seen = recording
    with h5py.File(path, "r") as f:
        assert f.attrs["tablesim_format"] == "tablesim.episodes" and f.attrs["mujoco_version"] == mujoco.__version__
        assert f.attrs["state_spec"] == int(mujoco.mjtState.mjSTATE_INTEGRATION)
        config = json.loads(f.attrs["env_config"])
        assert config["obs_mode"] == "rgbd_seg" and config["width"] == W and config["image_channels"] == "first"
        env_args = json.loads(f["data"].attrs["env_args"])
        assert env_args["env_kwargs"] == config and env_args["type"] == "tablesim"
        assert sorted(f["data"]) == ["demo_0", "demo_1"] and f["data"].attrs["total"] == sum(STEPS)
        for name, ep, steps in zip(("demo_0", "demo_1"), seen, STEPS):
            g = f["data"][name]
            assert g.attrs["num_samples"] == steps and g["actions"].shape == (steps, 10)
            assert sorted(g["obs"]) == ["depth", "joints", "rgb", "segmentation", "target_category"]
            assert g["obs/rgb"].shape == (steps, 3, H, W) and g["obs/rgb"].dtype == np.uint8
            assert g["obs/depth"].shape == (steps, 1, H, W) and g["obs/depth"].dtype == np.float32
            for key in g["obs"]:  # the observation before each action, as the env returned it
                np.testing.assert_array_equal(g["obs"][key][()], np.stack([o[key] for o in ep["obs"][:-1]]))
            np.testing.assert_array_equal(g["actions"][()], np.stack(ep["actions"]))
            np.testing.assert_array_equal(g["rewards"][()], ep["rewards"])
            np.testing.assert_array_equal(g["states"][()], np.stack(ep["states"][:-1]))
            np.testing.assert_array_equal(g["final_state"][()], ep["states"][-1])
            assert g["dones"][()].tolist() == [0] * steps  # 200-step limit, nothing picked
        assert f["data/demo_0"].attrs["seed"] == 3 and f["data/demo_0"].attrs["np_random_state"] == ""
        assert f["data/demo_1"].attrs["seed"] == -1
        assert json.loads(f["data/demo_1"].attrs["np_random_state"])["bit_generator"] == "PCG64"


def test_replay_restores_states_and_frames_bit_for_bit_and_writes_an_mp4(recording, tmp_path):
    path, _ = recording
    result = replay(path, render=tmp_path / "replay.mp4")
    for name, steps in zip(("demo_0", "demo_1"), STEPS):
        r = result["demos"][name]
        assert r == {"steps": steps, "states_equal": True, "first_state_mismatch": None, "frames_equal": True,
                     "first_frame_mismatch": None}
    video = cv2.VideoCapture(str(result["render"]))  # an independent reader of the MP4
    assert video.get(cv2.CAP_PROP_FRAME_COUNT) == sum(STEPS) + 2  # every step and each episode's last state
    ok, first = video.read()
    assert ok and first.shape == (H, W, 3)
    with EpisodeFile(path) as f:
        want = np.moveaxis(f.episode("demo_0").obs["rgb"][0], 0, -1)[..., ::-1].astype(int)
    assert np.abs(first.astype(int) - want).mean() < 12  # lossy H.264 of the recorded head camera frame
    video.release()


def test_a_changed_state_is_found_at_its_step(recording, tmp_path):
    path, _ = recording
    bad = tmp_path / "changed.h5"
    shutil.copy(path, bad)
    with h5py.File(bad, "r+") as f:
        env = _env()
        env.reset(seed=3)
        obj = env.scene.objects[0]
        adr = env.scene.model.jnt_qposadr[env.scene.model.body_jntadr[obj.body_id]]
        env.close()
        states = f["data/demo_0/states"]
        s = states[2]
        s[1 + adr : 1 + adr + 3] += [0.0, 0.0, 0.05]  # state = [time, qpos, ...]: lift object 1 by 5 cm at step 2
        states[2] = s
    r = replay(bad, ["demo_0"])["demos"]["demo_0"]
    assert r["first_frame_mismatch"] == 2 and r["frames_equal"] is False
    assert r["first_state_mismatch"] == 2 and r["states_equal"] is False  # stepping from state 1 gives the true 2


def test_files_that_are_not_ours_truncated_or_of_other_versions_raise(recording, tmp_path):
    path, _ = recording
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    with pytest.raises(DatasetError, match=r"expected an HDF5 episode file .*\(not HDF5, or truncated\)"):
        EpisodeFile(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=np.zeros(3))
    with pytest.raises(DatasetError, match="expected a tablesim episode file .* found attributes \\[\\]"):
        EpisodeFile(other)
    cut = tmp_path / "cut.h5"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="truncated"):
        EpisodeFile(cut)
    with pytest.raises(DatasetError, match="expected a tablesim episode file at .*missing.h5, found none"):
        EpisodeFile(tmp_path / "missing.h5")
    old = tmp_path / "old.h5"
    shutil.copy(path, old)
    with h5py.File(old, "r+") as f:
        f.attrs["mujoco_version"] = "3.1.0"
    with pytest.raises(DatasetError, match="recorded with tablesim 0.1.0 and mujoco 3.1.0, found tablesim 0.1.0 "
                                           f"and mujoco {mujoco.__version__} here"):
        replay(old)
    with EpisodeFile(old, check_versions=False) as f:
        assert f.demos == ["demo_0", "demo_1"]
        with pytest.raises(DatasetError, match="unknown episode 'demo_7' in old.h5; expected one of: demo_0, demo_1"):
            f.episode("demo_7")


def test_bad_recorder_arguments_raise(tmp_path):
    env = _env(obs_mode="state")
    with pytest.raises(ConfigError, match=r"unknown obs_keys \['rgb'\]; expected some of: joints"):
        RecordEpisodes(env, tmp_path / "x.h5", obs_keys=["rgb"])
    with pytest.raises(ConfigError, match="expected compression among gzip, none, found 'lz4'"):
        RecordEpisodes(env, tmp_path / "x.h5", compression="lz4")
    env.close()
    assert not (tmp_path / "x.h5").exists()


def test_collect_and_replay_commands(tmp_path, capsys):
    out = tmp_path / "demos.h5"
    assert cli.main(["collect", "--policy", "random", "--episodes", "1", "--max-steps", "2", "--width", str(W),
                     "--height", str(H), "--obs-mode", "state", "--out", str(out)]) == 0
    assert "1 episodes, 2 steps" in capsys.readouterr().out
    assert cli.main(["replay", str(out), "--render", str(tmp_path / "r.gif")]) == 0
    printed = capsys.readouterr().out
    assert "demo_0: 2 steps; states equal (bit for bit); frames not recorded" in printed
    assert (tmp_path / "r.gif").exists()
    assert cli.main(["replay", str(out), "--render", str(tmp_path / "r.avi")]) == 2
    assert "expected an output path ending in .gif or .mp4, found 'r.avi'" in capsys.readouterr().err
