"""The ROS 2 node's parts that need no rclpy: builder dicts copied into message objects (``to_ros``, on stand-in
classes shaped like rclpy's), and the perception bridge on messages read back from a recording by rosbags."""

from __future__ import annotations

import array
import re
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from tablesim.catalog import load_catalog
from tablesim.cli import main
from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics
from tablesim.perception.pipeline import Pipeline
from tablesim.perception.types import Observation
from tablesim.ros import messages as rm
from tablesim.ros.definitions import MSG, short_name
from tablesim.ros.mcap import McapRecorder, catalog_meshes
from tablesim.ros.node import PerceptionBridge, require_rclpy, to_ros
from tablesim.ros.sources import frame_of_render


def read_back(path) -> list:
    """(topic, msgtype, log time ns, message) of every message, decoded by rosbags."""
    with AnyReader([Path(path)]) as reader:
        return [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]

RCLPY_NAMES = {"float64": "double", "float32": "float", "byte": "octet"}


def _standin_classes() -> dict:
    """A class per definition with rclpy's ``get_fields_and_field_types`` spelling (``sequence<...>``, ``T[n]``)."""
    classes = {}

    def fields_of(name):
        out = {}
        for line in MSG[name].splitlines():
            if "=" in line:
                continue
            kind, field = line.split()
            base, arr = re.fullmatch(r"([^\[]+)(\[\d*\])?", kind).groups()
            base = RCLPY_NAMES.get(base, base)
            out[field] = f"sequence<{base}>" if arr == "[]" else f"{base}{arr}" if arr else base
        return out

    def make(name):
        fields = fields_of(name)

        def __init__(self):
            for f, t in fields.items():
                setattr(self, f, get(t)() if "/" in t and "<" not in t else [] if "<" in t else None)

        return type(name.replace("/", "_"), (), {"__init__": __init__,
                                                  "get_fields_and_field_types": lambda self: dict(fields)})

    def get(name):
        key = short_name(name)
        if key not in classes:
            classes[key] = make(key)
        return classes[key]

    return get


def test_to_ros_fills_nested_messages_lists_of_messages_and_byte_arrays():
    get = _standin_classes()
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.2, 0.3]
    tf = to_ros(rm.TYPES["tf"], rm.tf_message([rm.transform(T, 1_500_000_000, "world", "truth/1_cup")]), get)
    (ts,) = tf.transforms
    assert type(ts).__name__ == "geometry_msgs_TransformStamped"
    assert (ts.header.stamp.sec, ts.header.stamp.nanosec, ts.header.frame_id) == (1, 500_000_000, "world")
    assert ts.child_frame_id == "truth/1_cup" and ts.transform.translation.y == -0.2 and ts.transform.rotation.w == 1
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    img = to_ros(rm.TYPES["image"], rm.rgb_image(rgb, 0), get)
    assert isinstance(img.data, array.array) and img.data.typecode == "B" and img.data.tobytes() == rgb.tobytes()
    with pytest.raises(ConfigError, match="found 'colour'"):
        to_ros(rm.TYPES["image"], {"colour": 1}, get)


def test_without_rclpy_the_node_names_what_to_install(monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "rclpy", None)
    with pytest.raises(ConfigError, match=r"source /opt/ros/<distro>/setup.bash"):
        require_rclpy()
    assert main(["ros2", "--publish"]) == 2 and "needs ROS 2's Python client rclpy" in capsys.readouterr().err


@pytest.fixture(scope="module")
def recorded_frames(thesis_scene, renderer, tmp_path_factory):
    """Two stamps of one rendered scene, written to MCAP and read back by rosbags."""
    frame = renderer.render(thesis_scene, amodal=False)
    path = tmp_path_factory.mktemp("node") / "cam.mcap"
    with McapRecorder(path) as rec:
        for t in (0.0, 0.1):
            rec.write(frame_of_render(t, frame, thesis_scene))
    stamps: dict = {}
    for topic, _, t, msg in read_back(path):
        stamps.setdefault(t, {})[topic] = msg
    return frame, [stamps[t] for t in sorted(stamps)]


def test_the_bridge_gives_the_pipelines_estimates_in_the_image_frame(recorded_frames):
    """The bridge's poses equal the same pipeline's on the rendered frame itself (the messages lose nothing),
    published as image frame -> estimate frame; most lie near the truth."""
    frame, stamps = recorded_frames
    topics = rm.Topics()
    catalog = load_catalog()
    bridge = PerceptionBridge(Pipeline("learned", None, "mask", None, catalog=catalog), catalog_meshes(catalog))
    direct = Pipeline("learned", None, "mask", None, catalog=catalog)
    camera = rm.camera_of_info(stamps[0][topics.depth_info])
    for k, msgs in enumerate(stamps):
        out = bridge.on_images(msgs[topics.rgb], msgs[topics.depth], msgs[topics.depth_info])
        obs = Observation(frame.rgb, frame.depth, camera)
        expected = direct.initialize(obs) if k == 0 else direct.update(obs, 0.1)
        by_topic = {o.topic: o for o in out}
        est = by_topic[topics.estimates].message
        assert by_topic[topics.tf].message == est
        assert (topics.markers in by_topic) == (k == 0)  # markers only when the estimates change
        assert all(o.stamp_ns == k * 100_000_000 for o in out)
        assert [tf["header"]["frame_id"] for tf in est["transforms"]] == [rm.OPTICAL_FRAME] * len(expected)
        assert [tf["child_frame_id"] for tf in est["transforms"]] == [f"estimate/pipeline/{e.track_id}_{e.label}"
                                                                      for e in expected]
        for tf, e in zip(est["transforms"], expected):
            assert np.allclose(rm.pose_of_transform(tf["transform"]), e.T_cam_obj, atol=1e-9)
    truth = {o.label: o.T_cam_obj[:3, 3] for o in frame.objects if o.visib_fract > 0.5}
    near = [e for e in expected if e.label in truth and np.linalg.norm(e.T_cam_obj[:3, 3] - truth[e.label]) < 0.03]
    assert len(near) > len(truth) / 2


def test_decoders_read_other_encodings_padded_rows_and_millimetre_depth():
    rgb = np.random.default_rng(0).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    bgr = np.concatenate([rgb[:, :, ::-1], np.zeros((4, 2, 3), np.uint8)], axis=1)  # 2 pixels of row padding
    msg = {"height": 4, "width": 5, "encoding": "bgr8", "is_bigendian": 0, "step": 21, "data": bgr.tobytes()}
    assert np.array_equal(rm.image_rgb(msg), rgb)
    mm = np.array([[0, 400], [1234, 65535]], ">u2")
    msg = {"height": 2, "width": 2, "encoding": "16UC1", "is_bigendian": 1, "step": 4, "data": mm.tobytes()}
    assert np.allclose(rm.image_depth(msg), mm.astype(float) / 1000.0)
    nan = rm.depth_image(np.array([[0.0, 1.5]], np.float32), 0, nan_depth=True)
    assert np.isnan(np.frombuffer(nan["data"], "<f4")[0]) and rm.image_depth(nan).tolist() == [[0.0, 1.5]]
    with pytest.raises(ConfigError, match="expected a depth image encoding"):
        rm.image_depth({**msg, "encoding": "rgb8"})
    with pytest.raises(ConfigError, match="found step 3"):
        rm.image_rgb({"height": 1, "width": 2, "encoding": "rgb8", "is_bigendian": 0, "step": 3, "data": b"\0" * 6})
    info = rm.camera_info(CameraIntrinsics(160, 120, 107.4, 107.4, 79.5, 59.5), 0)
    assert rm.camera_of_info({**info, "d": [0.1, 0, 0, 0, 0]}).intrinsics.dist == (0.1, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match="expected distortion_model 'plumb_bob'"):
        rm.camera_of_info({**info, "distortion_model": "equidistant", "d": [0.1, 0, 0, 0]})


def test_the_static_camera_transform_is_sent_once_and_is_REP_103s(thesis_scene):
    stream = rm.MessageStream(catalog_meshes())
    cam = thesis_scene.camera()
    first = stream.messages(rm.RosFrame(0.0, cam))
    second = stream.messages(rm.RosFrame(0.1, cam))
    static = [o for o in first if o.topic == "/tf_static"]
    assert len(static) == 1 and not any(o.topic == "/tf_static" for o in second)
    q = static[0].message["transforms"][0]["transform"]["rotation"]
    assert np.allclose([q["x"], q["y"], q["z"], q["w"]], [-0.5, 0.5, -0.5, 0.5])  # ROS' optical rotation
