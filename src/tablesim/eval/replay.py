"""Replay a dataset sample's scene live, and the two tracking protocols run on it.

A sample depends only on ``(seed, index)`` and the generation config in ``dataset.json``, so its scene can be
rebuilt exactly (``replay_scene``; a test checks the re-rendered image equals the stored one byte for byte).

- ``static_frames``: the thesis protocol: objects at rest (exactly: physics is not stepped), the camera at
  ``hz`` (10 Hz), frames for ``seconds`` (poses are read after 1 s and 3 s).
- ``moving_frames``: objects slide and turn along smooth scripted paths on their board (speed at most
  ``max_speed`` m/s, turn rate at most ``max_rate`` rad/s), moved kinematically (no physics), while one arm
  sweeps through the view. Every random choice comes from the ``rng`` passed in.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np

from tablesim.dataset.generate import MANIFEST, GenerateConfig
from tablesim.geometry import mat_to_quat, quat_to_mat, rot_z
from tablesim.io import read_json
from tablesim.presets import load_preset
from tablesim.seeding import sample_rng


def replay_scene(data_dir: str | Path, index: int):
    """The settled ``Scene`` of sample ``index`` of the dataset in ``data_dir``, rebuilt from its config."""
    from tablesim.scene import sample_scene

    cfg = GenerateConfig.from_dict(read_json(Path(data_dir) / MANIFEST)["config"])
    return sample_scene(load_preset(cfg.preset, camera=dict(cfg.camera)), sample_rng(cfg.seed, index))


def static_frames(scene, renderer, hz: float = 10.0, seconds: float = 3.0) -> Iterator[tuple[float, object]]:
    """(time s, Frame) at ``hz`` for ``seconds`` of the scene exactly as the sample has it: physics is not
    stepped (a settled clutter pile may still creep by millimetres), so the truth is the stored one; frames
    differ only where a caller adds per-frame sensor noise."""
    frame = renderer.render(scene, amodal=False)
    for k in range(int(round(seconds * hz)) + 1):
        yield k / hz, frame


def _paths(scene, rng, max_speed: float, max_rate: float):
    """Per object: (start qpos (7,), xy amplitude (2,), xy frequency (2,), phase (2,), yaw rate amplitude, freq)."""
    out = []
    for o in scene.objects:
        q0 = scene.data.qpos[o.qpos_adr : o.qpos_adr + 7].copy()
        amp = rng.uniform(0.02, 0.06, size=2)
        freq = rng.uniform(0.1, 0.4, size=2)
        # peak speed of a sinusoid is 2 pi f A per axis: scale so the combined peak stays under max_speed
        peak = np.linalg.norm(2 * math.pi * freq * amp)
        amp *= min(1.0, max_speed / peak)
        yaw_freq = rng.uniform(0.1, 0.4)
        yaw_amp = min(rng.uniform(0.2, 0.8), max_rate / (2 * math.pi * yaw_freq))
        out.append((q0, amp, freq, rng.uniform(0, 2 * math.pi, size=2), yaw_amp, yaw_freq))
    return out


def moving_frames(scene, renderer, rng: np.random.Generator, hz: float = 10.0, seconds: float = 3.0,
                  max_speed: float = 0.3, max_rate: float = math.pi / 2, arm: str = "left"):
    """(time s, Frame) with objects on smooth paths (``max_speed`` m/s, ``max_rate`` rad/s) and one arm
    sweeping; objects are moved kinematically (qpos set, ``mj_forward``), so they keep their height."""
    from tablesim.scene import arm_ranges

    m, d = scene.model, scene.data
    paths = _paths(scene, rng, max_speed, max_rate)
    joints = [r for r in arm_ranges(m) if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, r[1]).startswith(arm)]
    q_arm0 = np.array([d.qpos[adr] for adr, *_ in joints])
    sweep = np.array([0.35 * (hi - lo) for _, _, lo, hi in joints]) * rng.uniform(-1, 1, size=len(joints))
    for k in range(int(round(seconds * hz)) + 1):
        t = k / hz
        for o, (q0, amp, freq, phase, yaw_amp, yaw_freq) in zip(scene.objects, paths):
            offset = amp * (np.sin(2 * math.pi * freq * t + phase) - np.sin(phase))
            yaw = yaw_amp * math.sin(2 * math.pi * yaw_freq * t)
            R0 = quat_to_mat(q0[3:])
            d.qpos[o.qpos_adr : o.qpos_adr + 2] = q0[:2] + offset
            d.qpos[o.qpos_adr + 2] = q0[2]
            d.qpos[o.qpos_adr + 3 : o.qpos_adr + 7] = mat_to_quat(rot_z(yaw) @ R0)
            d.qvel[o.dof_adr : o.dof_adr + 6] = 0.0
        s = math.sin(math.pi * t / max(seconds, 1e-9))  # out and back over the protocol
        for (adr, act, lo, hi), q, dq in zip(joints, q_arm0, sweep):
            d.qpos[adr] = np.clip(q + s * dq, lo, hi)
            d.ctrl[act] = d.qpos[adr]
        mujoco.mj_forward(m, d)
        yield t, renderer.render(scene, amodal=False)
