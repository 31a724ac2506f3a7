"""MCAP recordings of ROS 2 messages (``ros2`` profile, CDR, ``ros2msg`` schemas): ``McapRecorder`` for any
loop, ``McapRecordWrapper`` for a Gymnasium env, ``export_mcap`` for a generated dataset.

    with McapRecorder("run.mcap") as rec:            # needs the extra: pip install 'tablesim[ros]'
        rec.write(frame_of_env(env, obs, info))      # a tablesim.ros.messages.RosFrame

    env = McapRecordWrapper(TableTopEnv(...), "run.mcap")   # records every reset and step; env.close() ends it

Messages, frames and topics: :mod:`tablesim.ros.messages`. Log and publish times are the messages' stamps
(simulation time, ns). The file is written beside its target and renamed when closed, so an interrupted run
leaves no half file under the name; a recording whose ``with`` block raised is removed.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import gymnasium as gym

from tablesim.catalog import load_catalog
from tablesim.dataset.reader import DatasetReader, images_in
from tablesim.errors import ConfigError, DatasetError
from tablesim.io import current_umask
from tablesim.ros.definitions import schema_text
from tablesim.ros.messages import DEFAULT_TOPICS, NSEC, MessageStream, RosFrame, Topics
from tablesim.ros.sources import frame_of_env, frame_of_sample
from tablesim.version import __version__

INSTALL = "pip install 'tablesim[ros]' (the mcap and mcap-ros2-support packages)"


COMPRESSIONS = ("zstd", "lz4", "none")


def _ros2_writer(path: Path, compression: str):
    """An ``mcap_ros2`` writer on a new file at ``path``, chunks compressed with ``compression``."""
    if compression not in COMPRESSIONS:
        raise ConfigError(f"expected a compression among {', '.join(COMPRESSIONS)}, found {compression!r}")
    try:
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer
    except ImportError as exc:
        raise ConfigError(f"MCAP recording needs mcap-ros2-support, found it missing ({exc}); {INSTALL}") from exc
    file = open(path, "wb")  # noqa: SIM115 (the recorder closes it)
    return file, Writer(file, compression=CompressionType[compression.upper()])


def catalog_meshes(catalog=None):
    """``label -> (vertices, faces)`` of a catalog's classes (default: the built-in catalog)."""
    catalog = catalog or load_catalog()
    return lambda label: (catalog.get(label).vertices, catalog.get(label).faces)


class McapRecorder:
    """Writes ``RosFrame`` s to an MCAP file at ``path`` (ending in ``.mcap``).

    ``topics``: topic names; ``points``: also write a ``PointCloud2`` per frame; ``nan_depth``: NaN where depth
    has no measurement (default 0, as tablesim); ``catalog``: meshes of the object markers; ``metadata``: extra
    ``str -> str`` pairs of the file's ``tablesim`` metadata record; ``compression``: of the MCAP chunks,
    ``zstd`` (default), ``lz4`` or ``none``. ``frames`` and ``messages`` count what
    was written."""

    def __init__(self, path: str | Path, topics: Topics = DEFAULT_TOPICS, points: bool = False, nan_depth: bool = False,
                 catalog=None, metadata: dict | None = None, compression: str = "zstd"):
        self.path = Path(path)
        if self.path.suffix.lower() != ".mcap":
            raise ConfigError(f"expected a recording path ending in .mcap, found {self.path.name!r}")
        self.stream = MessageStream(catalog_meshes(catalog), topics, points, nan_depth)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._file, self._writer = _ros2_writer(self._tmp, compression)
        self._schemas: dict = {}
        self.frames = self.messages = 0
        self._writer.add_metadata("tablesim", {"version": __version__, **{str(k): str(v) for k, v in
                                                                          (metadata or {}).items()}})

    @property
    def last_stamp(self) -> float | None:
        """Seconds of the last frame written (None before the first)."""
        return None if self.stream.last_ns is None else self.stream.last_ns / NSEC

    def write(self, frame: RosFrame) -> None:
        if self._file is None:
            raise ConfigError(f"{self.path}: expected an open recording, found it closed")
        for out in self.stream.messages(frame):
            self._writer.write_message(out.topic, self._schema(out.msgtype), out.message, log_time=out.stamp_ns,
                                       publish_time=out.stamp_ns, sequence=self.messages)
            self.messages += 1
        self.frames += 1

    def _schema(self, msgtype: str):
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.register_msgdef(msgtype, schema_text(msgtype))
        return self._schemas[msgtype]

    def close(self) -> Path:
        """Finish the file and put it in place; returns its path (closing twice is harmless)."""
        if self._file is not None:
            self._writer.finish()
            self._file.close()
            self._file = None
            os.chmod(self._tmp, 0o666 & ~current_umask())
            os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the recording: nothing is left at ``path`` or beside it."""
        if self._file is not None:
            self._file.close()
            self._file = None
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class McapRecordWrapper(gym.Wrapper):
    """Records every ``reset`` and ``step`` of a ``TableTopEnv`` (or a wrapper of one, e.g. a
    ``PerceptionWrapper``, whose estimates are recorded too) to ``recording``: a path, an ``McapRecorder`` or any
    sink with the recorder's ``write(RosFrame)``, ``last_stamp`` and ``close()`` (the ROS 2 node's publisher).

    Stamps are the scene's simulation time; a reset that would go back in time (a new episode) is shifted to
    start one ``control_dt`` after the last recorded frame, so the file's times only grow. ``close()`` finishes the
    recording and closes the env."""

    def __init__(self, env: gym.Env, recording, **recorder_kwargs):
        super().__init__(env)
        is_path = isinstance(recording, str | os.PathLike)
        self.recorder = McapRecorder(recording, **recorder_kwargs) if is_path else recording
        self.dt = float(getattr(env.unwrapped, "control_dt", 0.1))
        self._offset = 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        t, last = float(self.env.unwrapped.scene.data.time), self.recorder.last_stamp
        self._offset = 0.0 if last is None or t > last else last + self.dt - t
        self._record(obs, info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._record(obs, info)
        return obs, reward, terminated, truncated, info

    def _record(self, obs, info) -> None:
        frame = frame_of_env(self.env, obs, info)
        self.recorder.write(replace(frame, stamp=frame.stamp + self._offset) if self._offset else frame)

    def close(self):
        try:
            self.recorder.close()
        finally:
            super().close()


def export_mcap(dataset: str | Path, out: str | Path, splits: list[str] | None = None, hz: float = 1.0,
                points: bool = False, nan_depth: bool = False) -> dict:
    """Write a generated dataset's images (``splits`` in order, default all) to the MCAP file ``out``, one frame
    per image stamped ``k / hz`` s. Returns ``{"path", "frames", "splits": {split: images}}``."""
    if not hz > 0:
        raise ConfigError(f"expected --hz > 0, found {hz!r}")
    reader = DatasetReader(dataset)
    wanted = list(dict.fromkeys(splits)) if splits else [s for s in reader.splits if _has_images(reader, s)]
    parts = {s: reader.split(s) for s in wanted}
    counts = {}
    with McapRecorder(out, points=points, nan_depth=nan_depth, catalog=reader.catalog,
                      metadata={"source": str(dataset), "splits": ",".join(wanted)}) as rec:
        for split, samples in parts.items():
            for sample in samples:
                rec.write(frame_of_sample(sample, rec.frames / hz))
            counts[split] = len(samples)
        frames = rec.frames
    return {"path": str(out), "frames": frames, "splits": counts}


def _has_images(reader: DatasetReader, split: str) -> bool:
    try:
        return len(images_in(reader.manifest, split, reader.root)) > 0
    except DatasetError:
        return False
