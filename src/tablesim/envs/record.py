"""Episodes to HDF5 and back: ``RecordEpisodes`` (a Gymnasium wrapper), ``EpisodeFile`` (the reader),
``replay`` (restore the recorded states, step the recorded actions, render again) and ``collect`` (scripted
grasps for imitation learning).

    env = RecordEpisodes(TableTopEnv(obs_mode="rgbd", control_mode="ee_delta", task="pick"), "demos.h5")
    ...reset / step as usual...; env.close()          # the file appears under its name only when closed
    result = replay("demos.h5", render="replay.mp4")  # result["demos"]["demo_0"]["states_equal"] is True

The layout is robomimic's / robosuite's (``h5py``; one group per episode, N = the episode's actions)::

    /                  attrs: tablesim_format = "tablesim.episodes", format_version, tablesim_version,
                              mujoco_version, env_name, env_config (JSON: TableTopEnv's arguments),
                              state_spec (mjtState bits of ``states``: mjSTATE_INTEGRATION)
    /data              attrs: total (steps in all demos), env_args (JSON, robomimic's {env_name, type, env_kwargs})
    /data/demo_K       attrs: num_samples = N, seed (-1: reset without a seed, then np_random_state is the
                              generator's state before reset, JSON), reset_options (JSON), model_digest,
                              ended (terminated | truncated | reset | closed), success (when the task says)
        obs/<key>      (N, ...) the observation before each action, dtype and shape of the env's space
        actions        (N, A) float32, as given to step (before clipping)
        rewards        (N,) float64;  dones, terminated, truncated (N,) uint8 (dones = terminated or truncated)
        states         (N, S) float64: mj_getState(mjSTATE_INTEGRATION) before each action (qpos, qvel, act,
                       ctrl, warm start, mocap, applied forces, time, ...: all that the next step depends on)
        final_state    (S,) float64: the state after the last action

A scene is composed at each reset (its objects are part of the model), so ``replay`` makes the env again from
``env_config``, resets it from the recorded seed (or generator state) and checks the model's digest before it
restores a state. Recording and replay must run on the same tablesim and MuJoCo versions (checked).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

from tablesim.envs.demo import make_policy
from tablesim.envs.policies import run_episode
from tablesim.envs.tabletop import TableTopEnv
from tablesim.errors import ConfigError, DatasetError
from tablesim.io import current_umask, json_ready
from tablesim.version import __version__
from tablesim.viz import check_video_path, write_video

INSTALL = "pip install 'tablesim[record]' (h5py)"
try:
    import h5py
except ImportError as exc:  # an optional extra: say how to get it
    raise ImportError(f"recording episodes needs h5py, found it missing ({exc}); {INSTALL}") from exc

FORMAT = "tablesim.episodes"
FORMAT_VERSION = 1
STATE_SPEC = int(mujoco.mjtState.mjSTATE_INTEGRATION)
COMPRESSIONS = ("gzip", "none")
CHUNK_BYTES = 1 << 16  # HDF5 chunks of about 64 kB (or one row, an image, when a row is larger)


# ----------------------------------------------------------------------------------------------- MuJoCo state
def get_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(S,) float64 ``mj_getState(..., mjSTATE_INTEGRATION)``: everything ``mj_step`` reads."""
    state = np.empty(mujoco.mj_stateSize(model, STATE_SPEC))
    mujoco.mj_getState(model, data, state, STATE_SPEC)
    return state


def set_state(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray) -> None:
    """Restore a ``get_state`` vector and recompute positions, contacts and sensors (``mj_forward``)."""
    size = mujoco.mj_stateSize(model, STATE_SPEC)
    if state.shape != (size,):
        raise DatasetError(f"expected a MuJoCo state of {size} values for this scene, found shape {state.shape}")
    mujoco.mj_setState(model, data, np.asarray(state, np.float64), STATE_SPEC)
    mujoco.mj_forward(model, data)


def model_digest(model: mujoco.MjModel) -> str:
    """SHA-1 (hex) of what makes a composed scene: sizes, bodies, geoms, meshes, lights, materials, qpos0."""
    h = hashlib.sha1()
    h.update(np.array([model.nq, model.nv, model.nu, model.nbody, model.ngeom, model.nmesh, model.nlight]).tobytes())
    for arr in (model.body_pos, model.body_quat, model.body_mass, model.geom_size, model.geom_pos, model.geom_rgba,
                model.geom_type, model.mesh_vertnum, model.light_pos, model.light_diffuse, model.mat_rgba,
                model.qpos0, model.opt.timestep):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def installed_versions() -> dict[str, str]:
    return {"tablesim_version": __version__, "mujoco_version": mujoco.__version__}


def _json(obj) -> str:
    return json.dumps(json_ready(obj), sort_keys=True, default=str)


# ----------------------------------------------------------------------------------------------- recording
@dataclass
class _Episode:
    """One episode being recorded: buffered steps not yet written, and what is written so far."""

    name: str
    attrs: dict
    group: h5py.Group | None = None
    written: int = 0
    buffer: dict = field(default_factory=dict)

    def append(self, key: str, value) -> None:
        self.buffer.setdefault(key, []).append(np.asarray(value))


class RecordEpisodes(gym.Wrapper):
    """Records every episode of a ``TableTopEnv`` (or a wrapper of one) to the HDF5 file ``path`` (layout in the
    module docstring). ``obs_keys``: the observation keys to write (None = all); ``compression``: ``gzip``
    (level ``compression_level``, readable everywhere) or ``none``; ``buffer_steps``: steps kept in memory
    before they are appended to the file. An episode is written when the next ``reset`` or ``close`` comes
    (episodes without a step are not); the file is written beside ``path`` and renamed on ``close``."""

    def __init__(self, env: gym.Env, path: str | Path, obs_keys=None, compression: str = "gzip",
                 compression_level: int = 4, buffer_steps: int = 32):
        super().__init__(env)
        base = env.unwrapped
        if not hasattr(base, "scene") or not hasattr(base, "config"):
            raise ConfigError(f"expected a tablesim TableTopEnv to record, found {type(base).__name__}")
        if compression not in COMPRESSIONS:
            raise ConfigError(f"expected compression among {', '.join(COMPRESSIONS)}, found {compression!r}")
        keys = list(env.observation_space.spaces) if obs_keys is None else list(obs_keys)
        bad = sorted(set(keys) - set(env.observation_space.spaces))
        if bad:
            raise ConfigError(f"unknown obs_keys {bad}; expected some of: {', '.join(env.observation_space.spaces)}")
        self.path, self.obs_keys, self.buffer_steps = Path(path), keys, max(1, int(buffer_steps))
        self._filters = {} if compression == "none" else {"compression": "gzip", "compression_opts": compression_level}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._file = h5py.File(self._tmp, "w")
        self._write_header(base, env)
        self._episode: _Episode | None = None
        self._obs = self._state = None
        self.episodes = self.steps = 0

    def _write_header(self, base, env) -> None:
        name = env.spec.id if env.spec is not None else type(base).__name__
        config = _json(base.config)
        self._file.attrs.update({"tablesim_format": FORMAT, "format_version": FORMAT_VERSION, "env_name": name,
                                 "env_config": config, "state_spec": STATE_SPEC, **installed_versions()})
        data = self._file.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": name, "type": "tablesim", "env_kwargs": json.loads(config)})
        data.attrs["total"] = 0

    # ---------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._end_episode("reset")
        base = self.env.unwrapped
        attrs = {"seed": -1 if seed is None else int(seed), "reset_options": _json(options or {}),
                 "np_random_state": "" if seed is not None else _json(base.np_random.bit_generator.state)}
        obs, info = self.env.reset(seed=seed, options=options)
        attrs["model_digest"] = model_digest(base.scene.model)
        self._episode = _Episode(f"demo_{self.episodes}", attrs)
        self._obs, self._state = obs, get_state(base.scene.model, base.scene.data)
        return obs, info

    def step(self, action):
        ep = self._episode
        if ep is None:
            return self.env.step(action)  # the env raises its own "expected reset() before step()"
        obs, reward, terminated, truncated, info = self.env.step(action)
        for key in self.obs_keys:
            ep.append(f"obs/{key}", self._obs[key])
        ep.append("actions", np.asarray(action, np.float32).reshape(self.action_space.shape))
        ep.append("rewards", np.float64(reward))
        ep.append("terminated", np.uint8(terminated))
        ep.append("truncated", np.uint8(truncated))
        ep.append("dones", np.uint8(terminated or truncated))
        ep.append("states", self._state)
        base = self.env.unwrapped
        self._obs, self._state = obs, get_state(base.scene.model, base.scene.data)
        if "success" in info:
            ep.attrs["success"] = bool(info["success"])
        if len(ep.buffer["actions"]) >= self.buffer_steps:
            self._flush(ep)
        if terminated or truncated:
            self._end_episode("terminated" if terminated else "truncated")
        return obs, reward, terminated, truncated, info

    def close(self):
        """Write the episode under way and the totals, and rename the file to ``path``."""
        if self._file is not None:
            try:
                self._end_episode("closed")
                self._file["data"].attrs["total"] = self.steps
                self._file.close()
                os.chmod(self._tmp, 0o666 & ~current_umask())
                os.replace(self._tmp, self.path)
            finally:
                self._file = None
                self._tmp.unlink(missing_ok=True)
        super().close()

    def abort(self) -> None:
        """Close without keeping the file (e.g. after an error)."""
        if self._file is not None:
            self._file.close()
            self._file = None
            self._tmp.unlink(missing_ok=True)
        super().close()

    # ---------------------------------------------------------------- writing
    def _flush(self, ep: _Episode) -> None:
        if not ep.buffer.get("actions"):
            return
        if ep.group is None:
            ep.group = self._file["data"].create_group(ep.name)
        n = len(ep.buffer["actions"])
        for key, values in ep.buffer.items():
            block = np.stack(values)
            if key not in ep.group:
                rows = int(np.clip(CHUNK_BYTES // max(1, block[0].nbytes), 1, 256))  # one image, or many rows
                ep.group.create_dataset(key, shape=(0, *block.shape[1:]), maxshape=(None, *block.shape[1:]),
                                        dtype=block.dtype, chunks=(rows, *block.shape[1:]), **self._filters)
            ds = ep.group[key]
            ds.resize(ep.written + n, axis=0)
            ds[ep.written:] = block
        ep.written += n
        ep.buffer.clear()

    def _end_episode(self, how: str) -> None:
        ep, self._episode = self._episode, None
        if ep is None or (ep.written == 0 and not ep.buffer.get("actions")):
            return
        self._flush(ep)
        ep.group.create_dataset("final_state", data=self._state)
        ep.group.attrs.update({**ep.attrs, "num_samples": ep.written, "ended": how})
        self.episodes += 1
        self.steps += ep.written
        self._file.flush()


# ----------------------------------------------------------------------------------------------- reading
@dataclass
class Episode:
    """One recorded episode (arrays as in the module docstring; ``seed`` -1 = reset without a seed)."""

    name: str
    obs: dict
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    states: np.ndarray
    final_state: np.ndarray
    attrs: dict

    @property
    def seed(self) -> int:
        return int(self.attrs["seed"])

    def __len__(self) -> int:
        return len(self.actions)


EPISODE_ARRAYS = ("actions", "rewards", "dones", "terminated", "truncated", "states")


class EpisodeFile:
    """A file written by ``RecordEpisodes``, open for reading. Raises ``DatasetError`` for a file that is missing,
    not HDF5, truncated, not a tablesim episode file or inconsistent, and (with ``check_versions``) for one
    recorded with another tablesim or MuJoCo version."""

    def __init__(self, path: str | Path, check_versions: bool = True):
        self.path = Path(path)
        if not self.path.is_file():
            raise DatasetError(f"expected a tablesim episode file at {self.path}, found none")
        try:
            self._file = h5py.File(self.path, "r")
        except OSError as exc:
            raise DatasetError(f"expected an HDF5 episode file at {self.path}, found one h5py cannot open "
                               f"(not HDF5, or truncated): {exc}") from exc
        try:
            self._check_header(check_versions)
        except BaseException:
            self._file.close()
            raise

    def _check_header(self, check_versions: bool) -> None:
        attrs = dict(self._file.attrs)
        if attrs.get("tablesim_format") != FORMAT or "data" not in self._file:
            raise DatasetError(f"expected a tablesim episode file ({self.path.name} with attribute tablesim_format = "
                               f"{FORMAT!r} and a data group), found attributes {sorted(attrs)}")
        if int(attrs.get("format_version", -1)) != FORMAT_VERSION:
            raise DatasetError(f"expected episode format version {FORMAT_VERSION} in {self.path.name}, found "
                               f"{attrs.get('format_version')}")
        if int(attrs.get("state_spec", -1)) != STATE_SPEC:
            raise DatasetError(f"expected states of mjtState {STATE_SPEC} in {self.path.name}, found "
                               f"{attrs.get('state_spec')}")
        here = installed_versions()
        recorded = {k: str(attrs.get(k)) for k in here}
        if check_versions and recorded != here:
            raise DatasetError(
                f"{self.path.name} was recorded with tablesim {recorded['tablesim_version']} and mujoco "
                f"{recorded['mujoco_version']}, found tablesim {here['tablesim_version']} and mujoco "
                f"{here['mujoco_version']} here: states replay exactly only on the recording's versions (install "
                "them, or pass check_versions=False / --allow-other-versions to try anyway)")
        self.attrs = attrs
        self.config = json.loads(attrs["env_config"])
        self.demos = sorted(self._file["data"], key=lambda n: (len(n), n))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self._file.close()

    def episode(self, name: str) -> Episode:
        """The episode ``name`` (``demo_K``), all arrays read into memory and checked for consistent lengths."""
        if name not in self.demos:
            raise DatasetError(f"unknown episode {name!r} in {self.path.name}; expected one of: "
                               f"{', '.join(self.demos)}")
        g = self._file["data"][name]
        missing = [k for k in (*EPISODE_ARRAYS, "obs", "final_state") if k not in g]
        if missing or "num_samples" not in g.attrs:
            raise DatasetError(f"expected {name} in {self.path.name} to hold {', '.join(EPISODE_ARRAYS)}, obs, "
                               f"final_state and num_samples, found {missing} missing")
        try:
            arrays = {k: g[k][()] for k in (*EPISODE_ARRAYS, "final_state")}
            obs = {k: g["obs"][k][()] for k in g["obs"]}
        except OSError as exc:
            raise DatasetError(f"could not read {name} of {self.path.name} (truncated or corrupt): {exc}") from exc
        n = int(g.attrs["num_samples"])
        wrong = {k: len(v) for k, v in {**arrays, **obs}.items() if k != "final_state" and len(v) != n}
        if wrong:
            raise DatasetError(f"expected {n} rows in every array of {name} of {self.path.name}, found {wrong}")
        return Episode(name, obs, attrs=dict(g.attrs), **arrays)


# ----------------------------------------------------------------------------------------------- replay
def make_env(config: dict):
    """A ``TableTopEnv`` from a recorded ``env_config``; DatasetError when this version does not take it."""
    try:
        return TableTopEnv(**config)
    except TypeError as exc:
        raise DatasetError(f"expected env_config arguments TableTopEnv takes, found {sorted(config)}: {exc}") from exc


def reset_like(env, ep: Episode):
    """``env.reset`` as the recording did: from its seed, or from the generator state it had before reset."""
    options = json.loads(ep.attrs.get("reset_options", "{}")) or None
    if ep.seed >= 0:
        return env.reset(seed=ep.seed, options=options)
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = json.loads(ep.attrs["np_random_state"])
    env.unwrapped.np_random = rng
    return env.reset(options=options)


def recorded_frame(ep: Episode, t: int) -> np.ndarray | None:
    """The recorded rgb (H, W, 3) uint8 of step ``t`` whatever its channel layout, None without rgb."""
    rgb = ep.obs.get("rgb")
    if rgb is None:
        return None
    img = rgb[t]
    return np.moveaxis(img, 0, -1) if img.shape[0] == 3 and img.shape[-1] != 3 else img


def replay_episode(env, ep: Episode, frames: list | None = None) -> dict:
    """Replay ``ep`` in ``env`` (made from the file's config): reset as recorded, then for each step restore the
    recorded state, render it, step the recorded action and compare the new state with the recorded one.

    Returns ``{"steps", "states_equal": bool (every state after a step equals the recorded one bit for bit),
    "first_state_mismatch": step or None, "frames_equal": bool or None (no rgb recorded), "first_frame_mismatch"}``;
    rendered rgb frames (H, W, 3) are appended to ``frames`` when it is given."""
    reset_like(env, ep)
    base = env.unwrapped
    if model_digest(base.scene.model) != ep.attrs["model_digest"]:
        raise DatasetError(f"expected the scene of {ep.name} (model digest {ep.attrs['model_digest'][:12]}) from its "
                           f"seed, found another ({model_digest(base.scene.model)[:12]}): the env config or the "
                           "scene code differ from the recording's")
    m, d = base.scene.model, base.scene.data
    state_bad = frame_bad = None
    if not np.array_equal(get_state(m, d), ep.states[0]):
        state_bad = 0
    after = [*ep.states[1:], ep.final_state]
    for t in range(len(ep)):
        set_state(m, d, ep.states[t])
        rgb = base.renderer.render(base.scene, amodal=False).rgb
        want = recorded_frame(ep, t)
        if want is not None and frame_bad is None and not np.array_equal(rgb, want):
            frame_bad = t
        if frames is not None:
            frames.append(rgb.copy())
        env.step(ep.actions[t])
        if state_bad is None and not np.array_equal(get_state(m, d), after[t]):
            state_bad = t + 1
    if frames is not None:
        set_state(m, d, ep.final_state)
        frames.append(base.renderer.render(base.scene, amodal=False).rgb.copy())
    has_rgb = "rgb" in ep.obs
    return {"steps": len(ep), "states_equal": state_bad is None, "first_state_mismatch": state_bad,
            "frames_equal": (frame_bad is None) if has_rgb else None, "first_frame_mismatch": frame_bad}


def replay(path: str | Path, demos=None, render: str | Path | None = None, check_versions: bool = True) -> dict:
    """Replay the episodes ``demos`` (names; None = all) of the file ``path``; with ``render`` also write the
    re-rendered head-camera frames, one episode after the other, as a GIF or MP4 (``tablesim.viz.write_video``).

    Returns ``{"path", "demos": {name: replay_episode's dict}, "render": path or None}``."""
    out = None if render is None else check_video_path(render)
    frames = [] if out is not None else None
    results = {}
    with EpisodeFile(path, check_versions) as f:
        names = f.demos if demos is None else list(demos)
        env = make_env(f.config)
        try:
            for name in names:
                results[name] = replay_episode(env, f.episode(name), frames)
        finally:
            env.close()
        fps = 1.0 / env.control_dt
    if out is not None:
        write_video(out, frames, fps)
    return {"path": Path(path), "demos": results, "render": out}


# ----------------------------------------------------------------------------------------------- collect
def collect(out: str | Path, policy: str = "scripted", episodes: int = 10, seed: int = 0, obs_mode: str = "rgbd",
            width: int = 160, height: int = 120, max_steps: int = 150, preset: str = "thesis",
            compression: str = "gzip") -> dict:
    """Record ``episodes`` of ``policy`` (``scripted`` grasps | ``random``) in a ``pick`` env with ``ee_delta``
    control from seeds ``seed, seed + 1, ...`` to the HDF5 file ``out``.

    Returns ``{"path", "episodes", "steps", "successes": [bool, ...]}``."""
    if episodes < 1:
        raise ConfigError(f"expected episodes >= 1, found {episodes}")
    env = TableTopEnv(preset=preset, obs_mode=obs_mode, control_mode="ee_delta", task="pick", width=width,
                      height=height, max_episode_steps=max_steps, visibility=False)
    rec = RecordEpisodes(env, out, compression=compression)
    successes = []
    try:
        pol = make_policy(policy, env, seed)
        for k in range(episodes):
            successes.append(run_episode(rec, pol, seed + k, max_steps)["success"])
    except BaseException:
        rec.abort()
        raise
    rec.close()
    return {"path": Path(out), "episodes": rec.episodes, "steps": rec.steps, "successes": successes}
