"""MCAP recordings of ROS 2 messages, read back by an independent reader (rosbags' AnyReader, and its ROS 2
Humble type store for a byte-for-byte re-encoding): images, camera info, tf chains, markers, joints, stamps."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from tablesim.catalog import load_catalog
from tablesim.cli import main
from tablesim.dataset.reader import DatasetReader
from tablesim.errors import ConfigError, DatasetError
from tablesim.geometry import backproject, invert, make_pose
from tablesim.kinematics import ARM_JOINTS
from tablesim.ros.definitions import schema_text
from tablesim.ros.mcap import McapRecorder, McapRecordWrapper, export_mcap
from tablesim.ros.messages import (
    CAMERA_LINK,
    OPTICAL_FRAME,
    TYPES,
    WORLD,
    RosFrame,
    camera_of_info,
    image_depth,
    image_rgb,
    object_frame,
)

from conftest import SMALL_CAMERA, small_dataset

HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
TOL = 1e-6
STEPS = 6  # steps of the first episode (it ends after the second one's reset time); the second has one


# ------------------------------------------------------------------------------------------------ helpers


def read_back(path: Path) -> list[tuple[str, str, int, object, bytes]]:
    """(topic, msgtype, log time ns, decoded message, raw CDR) of every message, in log-time order."""
    with AnyReader([Path(path)]) as reader:
        return [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype), raw) for c, t, raw in reader.messages()]


def by_stamp(messages) -> dict[int, dict[str, list]]:
    out: dict[int, dict[str, list]] = {}
    for topic, _, t, msg, _ in messages:
        out.setdefault(t, {}).setdefault(topic, []).append(msg)
    return out


def pose(tf_msg) -> np.ndarray:
    t, q = tf_msg.transform.translation, tf_msg.transform.rotation
    x, y, z, w = q.x, q.y, q.z, q.w  # an independent quaternion -> matrix (x, y, z, w order)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return make_pose(R, [t.x, t.y, t.z])


class TfTree:
    """child -> (parent, T_parent_child) of the static transforms and one stamp's /tf."""

    def __init__(self, *tf_messages):
        self.edges = {tf.child_frame_id: (tf.header.frame_id, pose(tf)) for m in tf_messages for tf in m.transforms}

    def T_world(self, frame: str) -> np.ndarray:
        T = np.eye(4)
        while frame != WORLD:
            parent, T_pc = self.edges[frame]
            T, frame = T_pc @ T, parent
        return T


def depth_of(msg) -> np.ndarray:
    assert msg.encoding == "32FC1" and msg.is_bigendian == 0 and msg.step == 4 * msg.width
    return np.frombuffer(msg.data.tobytes(), "<f4").reshape(msg.height, msg.width)


def rgb_of(msg) -> np.ndarray:
    assert msg.encoding == "rgb8" and msg.step == 3 * msg.width
    return np.frombuffer(msg.data.tobytes(), np.uint8).reshape(msg.height, msg.width, 3)


# ------------------------------------------------------------------------------------------------ a recording


@pytest.fixture(scope="module")
def env_run(tmp_path_factory):
    """Two episodes of a small env inside a PerceptionWrapper (gt masks, mask pose), recorded with points."""
    from tablesim.envs.perception_wrapper import PerceptionWrapper
    from tablesim.envs.tabletop import TableTopEnv
    from tablesim.perception.pipeline import Pipeline

    path = tmp_path_factory.mktemp("ros") / "run.mcap"
    base = TableTopEnv(width=SMALL_CAMERA["width"], height=SMALL_CAMERA["height"], fy=SMALL_CAMERA["fy"],
                       max_episode_steps=None)
    env = McapRecordWrapper(PerceptionWrapper(base, Pipeline("gt", None, "mask", None)), path, points=True)
    steps = []
    rng = np.random.default_rng(0)
    for seed, n in ((0, STEPS), (1, 1)):
        obs, info = env.reset(seed=seed)
        steps.append((obs, info, base.scene.data.time, base.scene.data.qpos.copy()))
        for _ in range(n):
            obs, _, _, _, info = env.step(rng.uniform(-1, 1, base.action_space.shape))
            steps.append((obs, info, base.scene.data.time, base.scene.data.qpos.copy()))
    env.close()
    messages = read_back(path)
    return {"path": path, "steps": steps, "messages": messages, "stamps": by_stamp(messages),
            "joint_names": [base.scene.model.joint(j).name for j in range(base.scene.model.njnt)]}


def _frames(run):
    """(obs, info, messages by topic at that stamp) per recorded step, in order."""
    stamps = sorted(t for t, topics in run["stamps"].items() if "/tf" in topics)
    assert len(stamps) == len(run["steps"])
    return [(obs, info, run["stamps"][t]) for (obs, info, *_), t in zip(run["steps"], stamps)]


def _static(run):
    return [m for topic, _, _, m, _ in run["messages"] if topic == "/tf_static"]


def test_the_schemas_are_ros2_humbles_field_by_field():
    for msgtype in TYPES.values():
        ours = get_types_from_msg(schema_text(msgtype), msgtype)
        assert msgtype in ours
        for name, definition in ours.items():
            assert definition == HUMBLE.fielddefs[name], name


def test_every_message_re_encodes_byte_for_byte_with_the_humble_type_store(env_run):
    seen = set()
    for _, msgtype, _, _, raw in env_run["messages"]:
        assert bytes(HUMBLE.serialize_cdr(HUMBLE.deserialize_cdr(raw, msgtype), msgtype)) == bytes(raw)
        seen.add(msgtype)
    assert seen == set(TYPES.values()) - {TYPES["clock"]}


def test_images_equal_the_observations_and_depth_is_in_metres(env_run):
    for obs, _, topics in _frames(env_run):
        (rgb,), (depth,) = topics["/head_camera/color/image_raw"], topics["/head_camera/depth/image_raw"]
        assert np.array_equal(rgb_of(rgb), obs["rgb"])
        assert np.array_equal(depth_of(depth), obs["depth"])
        assert rgb.header.frame_id == depth.header.frame_id == OPTICAL_FRAME
        assert np.array_equal(image_rgb(rgb), obs["rgb"]) and np.array_equal(image_depth(depth), obs["depth"])


def test_camera_info_carries_the_cameras_K_and_size(env_run):
    for _, info, topics in _frames(env_run):
        for msg in topics["/head_camera/color/camera_info"] + topics["/head_camera/depth/camera_info"]:
            assert (msg.width, msg.height) == (SMALL_CAMERA["width"], SMALL_CAMERA["height"])
            assert np.array_equal(np.asarray(msg.k).reshape(3, 3), info["camera_K"])
            assert np.array_equal(np.asarray(msg.p).reshape(3, 4)[:, :3], info["camera_K"])
            assert msg.distortion_model == "plumb_bob" and not np.any(msg.d)
            assert np.array_equal(camera_of_info(msg).K, info["camera_K"])


def test_tf_chains_give_the_camera_true_and_estimated_poses_back(env_run):
    static = _static(env_run)
    assert len(static) == 1 and static[0].transforms[0].header.frame_id == CAMERA_LINK
    for _, info, topics in _frames(env_run):
        tree = TfTree(*static, *topics["/tf"])
        assert tree.edges[OPTICAL_FRAME][0] == CAMERA_LINK and tree.edges[CAMERA_LINK][0] == WORLD
        T_world_cam = tree.T_world(OPTICAL_FRAME)
        assert np.allclose(T_world_cam, info["T_world_cam"], atol=TOL)
        objs = info["objects"]
        for k in range(objs["num_objects"]):
            frame = object_frame("truth", objs["instance_id"][k], objs["label"][k])
            assert np.allclose(tree.T_world(frame), objs["T_world_obj"][k], atol=TOL)
            assert np.allclose(invert(T_world_cam) @ tree.T_world(frame), objs["T_cam_obj"][k], atol=TOL)
        estimates = info["perception"]["estimates"]
        assert estimates
        for e in estimates:
            assert np.allclose(tree.T_world(object_frame("estimate/pipeline", e.track_id, e.label)), e.T_world_obj,
                               atol=TOL)


def test_the_optical_frame_looks_along_the_camera_links_x_axis(env_run):
    """ROS: the camera link has x forward, y left, z up; the optical frame x right, y down, z forward."""
    static = _static(env_run)
    _, info, topics = _frames(env_run)[0]
    tree = TfTree(*static, *topics["/tf"])
    R_link, R_opt = tree.T_world(CAMERA_LINK)[:3, :3], tree.T_world(OPTICAL_FRAME)[:3, :3]
    assert np.allclose(R_link[:, 0], R_opt[:, 2], atol=TOL)  # forward
    assert np.allclose(R_link[:, 1], -R_opt[:, 0], atol=TOL)  # left = -right
    assert np.allclose(R_link[:, 2], -R_opt[:, 1], atol=TOL)  # up = -down
    assert R_link[2, 2] > 0  # the head camera is upright: its up axis points up in the world (z up)
    assert np.all(info["objects"]["T_cam_obj"][: info["objects"]["num_objects"], 2, 3] > 0)  # objects in front


def test_markers_are_the_meshes_locked_to_the_object_frames(env_run):
    catalog = load_catalog()
    arrays = [(t, m) for topic, _, t, m, _ in env_run["messages"] if topic == "/tablesim/object_markers"]
    first_t, first = arrays[0]
    assert first.markers[0].action == 3  # DELETEALL, then the full set
    frames = [m.header.frame_id for m in first.markers[1:]]
    _, info, topics = _frames(env_run)[0]
    objs = info["objects"]
    truth = {object_frame("truth", objs["instance_id"][k], objs["label"][k]) for k in range(objs["num_objects"])}
    est = {object_frame("estimate/pipeline", e.track_id, e.label) for e in info["perception"]["estimates"]}
    assert set(frames) == truth | est
    tree = TfTree(*_static(env_run), *topics["/tf"])
    for m in first.markers[1:]:
        assert m.type == 11 and m.frame_locked and m.pose.orientation.w == 1.0
        cls = catalog.get(m.text)
        pts = np.array([[p.x, p.y, p.z] for p in m.points])
        assert np.array_equal(pts, cls.vertices[cls.faces].reshape(-1, 3))
        assert m.header.frame_id in tree.edges
    assert len(arrays) < len(env_run["steps"])  # re-sent only when the objects change (a new episode)


def test_joint_states_are_the_robots_joints_at_simulation_time(env_run):
    names = env_run["joint_names"]
    for k, ((obs, _, t, _), (_, _, topics)) in enumerate(zip(env_run["steps"], _frames(env_run))):
        (msg,) = topics["/joint_states"]
        assert set(ARM_JOINTS) <= set(msg.name) and "head_pan" in msg.name
        assert set(msg.name) <= set(names)
        arm = [msg.position[list(msg.name).index(j)] for j in ARM_JOINTS]
        assert np.allclose(arm, obs["joints"][:14], atol=1e-6)
        assert msg.header.stamp == topics["/tf"][0].transforms[0].header.stamp
        if k <= STEPS:  # the first episode: unshifted simulation time
            assert msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 == pytest.approx(t, abs=1e-9)


def test_stamps_are_simulation_time_and_grow_across_episodes(env_run):
    stamps = sorted(t for t, topics in env_run["stamps"].items() if "/tf" in topics)
    times = [t for *_, t, _ in env_run["steps"]]
    first = STEPS + 1
    assert np.allclose(np.array(stamps[:first]) * 1e-9, times[:first], atol=1e-9)
    assert np.all(np.diff(stamps) > 0)
    assert times[first] < times[first - 1]  # the second episode's clock restarted, the file's did not
    dt = np.diff(times[first:])
    assert np.allclose(np.diff(stamps[first:]) * 1e-9, dt, atol=1e-9)


def test_point_clouds_are_the_back_projected_valid_depth(env_run):
    obs, info, topics = _frames(env_run)[1]
    (msg,) = topics["/head_camera/depth/points"]
    assert [f.name for f in msg.fields] == ["x", "y", "z", "rgb"] and msg.height == 1 and msg.is_dense
    data = np.frombuffer(msg.data.tobytes(), "<f4").reshape(msg.width, 4)
    expected = backproject(obs["depth"], info["camera_K"])
    assert np.allclose(data[:, :3], expected, atol=1e-5)
    packed = data[:, 3].view("<u4")
    v, u = np.nonzero(obs["depth"] > 0)
    assert np.array_equal(np.stack([packed >> 16 & 255, packed >> 8 & 255, packed & 255], 1), obs["rgb"][v, u])


# ------------------------------------------------------------------------------------------------ a dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return small_dataset(tmp_path_factory, "ros_ds", num=3, seed=5, shard_size=3, split="train=0.67,val=0.33")


def test_an_exported_dataset_gives_depth_K_and_object_poses_back(dataset, tmp_path):
    out = tmp_path / "ds.mcap"
    assert main(["export", "mcap", str(dataset), "--out", str(out), "--hz", "2"]) == 0
    messages = read_back(out)
    static = [m for topic, _, _, m, _ in messages if topic == "/tf_static"]
    reader = DatasetReader(dataset)
    samples = [s for split in ("train", "val") for s in reader.split(split)]
    stamps = by_stamp(messages)
    assert sorted(stamps) == [int(k * 0.5e9) for k in range(len(samples))]
    for t, sample in zip(sorted(stamps), samples):
        topics = stamps[t]
        assert np.array_equal(depth_of(topics["/head_camera/depth/image_raw"][0]), sample.depth)
        assert np.array_equal(rgb_of(topics["/head_camera/color/image_raw"][0]), sample.rgb)
        assert np.array_equal(np.asarray(topics["/head_camera/color/camera_info"][0].k).reshape(3, 3),
                              sample.camera.K)
        tree = TfTree(*static, *topics["/tf"])
        T_world_cam = tree.T_world(OPTICAL_FRAME)
        assert np.allclose(T_world_cam, sample.camera.T_world_cam, atol=TOL)
        for g in sample.gts:
            T = invert(T_world_cam) @ tree.T_world(object_frame("truth", g.instance_id, g.label))
            assert np.allclose(T, g.T_cam_obj, atol=TOL)
        assert "/tablesim/object_markers" in topics  # every image is a new scene: its meshes are sent with it


# ------------------------------------------------------------------------------------------------ the commands


def test_env_demo_and_track_demo_record_what_they_show(tmp_path):
    run = tmp_path / "env.mcap"
    assert main(["env-demo", "--out", str(tmp_path / "d.gif"), "--width", "160", "--height", "120",
                 "--max-steps", "2", "--record", str(run)]) == 0
    topics = {topic for topic, *_ in read_back(run)}
    assert {"/head_camera/color/image_raw", "/tf", "/joint_states", "/tablesim/object_markers"} <= topics
    track = tmp_path / "track.mcap"
    assert main(["track-demo", "--out", str(tmp_path / "t.gif"), "--tracker", "gaussian", "--width", "160",
                 "--height", "120", "--seconds", "0.2", "--record", str(track)]) == 0
    messages = read_back(track)
    stamps = sorted({t for topic, _, t, *_ in messages if topic == "/tf"})
    assert stamps == [0, 100_000_000, 200_000_000]
    children = {tf.child_frame_id for topic, _, _, m, _ in messages if topic == "/tf" for tf in m.transforms}
    assert any(c.startswith("estimate/gaussian/") for c in children)
    assert any(c.startswith("truth/") for c in children)


# ------------------------------------------------------------------------------------------------ bad input


def test_bad_recordings_are_refused_and_leave_no_file(tmp_path, thesis_scene):
    with pytest.raises(ConfigError, match="ending in .mcap"):
        McapRecorder(tmp_path / "run.bag")
    cam = thesis_scene.camera()
    path = tmp_path / "run.mcap"
    with pytest.raises(ConfigError, match="go back in time"), McapRecorder(path) as rec:
        rec.write(RosFrame(1.0, cam))
        rec.write(RosFrame(0.5, cam))
    assert not path.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(ConfigError, match="depth image of the camera's size"), McapRecorder(path) as rec:
        rec.write(RosFrame(0.0, cam, depth=np.zeros((5, 5), np.float32)))
    assert not path.exists()


def test_a_missing_mcap_package_names_the_install_command(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "mcap_ros2.writer", None)
    with pytest.raises(ConfigError, match=r"pip install 'tablesim\[ros\]'"):
        McapRecorder(tmp_path / "run.mcap")


def test_dataset_export_refuses_a_bad_rate_and_unknown_splits(dataset, tmp_path):
    with pytest.raises(ConfigError, match="hz > 0"):
        export_mcap(dataset, tmp_path / "a.mcap", hz=0)
    with pytest.raises(DatasetError, match="expected a split in"):
        export_mcap(dataset, tmp_path / "a.mcap", splits=["nope"])
    assert list(tmp_path.iterdir()) == []
