"""The Stable-Baselines3 recipe of the README: flat state vectors without "unconventional shape" warnings, and
PPO's MultiInputPolicy sending rgb and depth (``image_channels="first"``) through CNNs (a few steps, 64x48)."""

from __future__ import annotations

import warnings

import pytest

from tablesim.envs.tabletop import TableTopEnv

W, H = 64, 48


def test_sb3_ppo_sends_rgb_and_depth_through_cnns():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.torch_layers import NatureCNN

    env = TableTopEnv(width=W, height=H, obs_mode="state", flat_pose=True, task="pick")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env)
    assert [str(w.message) for w in caught if "unconventional shape" in str(w.message)] == []
    env.close()
    kwargs = {"obs_mode": "rgbd", "image_channels": "first", "width": W, "height": H, "max_episode_steps": 8}
    venv = make_vec_env("tablesim.envs:tablesim/TableTop-v0", n_envs=2, env_kwargs=kwargs)
    model = sb3.PPO("MultiInputPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu",
                    policy_kwargs={"features_extractor_kwargs": {"normalized_image": True}})
    extractors = model.policy.features_extractor.extractors
    assert isinstance(extractors["rgb"], NatureCNN) and isinstance(extractors["depth"], NatureCNN)
    assert sum(p.numel() for p in model.policy.parameters()) < 1_000_000
    model.learn(16)
    assert model.num_timesteps == 16
    venv.close()
