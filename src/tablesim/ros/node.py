"""``tablesim ros2``: a thin ROS 2 node (rclpy) on the message builders the MCAP writer uses.

- ``--publish``: run a policy in ``TableTopEnv`` and publish each step live: the topics of an MCAP recording
  (:class:`tablesim.ros.messages.Topics`) plus ``/clock`` (simulation time, for ``use_sim_time``);
- ``--subscribe``: take rgb ``Image``, depth ``Image`` and ``CameraInfo`` (approximately synchronised,
  ``message_filters``), run a perception ``Pipeline`` on each triple and publish the estimated poses as
  ``TFMessage`` (image frame -> ``estimate/<source>/<id>_<label>``) on ``/tablesim/estimates`` and ``/tf``,
  and their mesh markers.

rclpy is not on PyPI: source a ROS 2 installation (``source /opt/ros/<distro>/setup.bash``) in the Python that
runs tablesim. What does not need rclpy is here and tested without it: :func:`to_ros` (dicts -> message objects,
with a stand-in type lookup) and :class:`PerceptionBridge` (decoded messages -> pipeline -> messages). The rclpy
calls themselves (:class:`RclpySink`, :func:`run_publish`, :func:`run_subscribe`) are untested here.
"""

from __future__ import annotations

import array
import re
import time

from tablesim.envs.demo import make_demo_env, make_policy
from tablesim.errors import ConfigError, TablesimError
from tablesim.perception.pipeline import Pipeline
from tablesim.perception.types import Observation
from tablesim.ros.messages import (
    DEFAULT_TOPICS,
    NSEC,
    TYPES,
    MessageStream,
    Out,
    Topics,
    camera_of_info,
    clock,
    estimate_objects,
    estimate_transforms,
    image_depth,
    image_rgb,
    stamp_ns,
    stamp_seconds,
)

ROS_INSTALL = ("needs ROS 2's Python client rclpy (not on PyPI): install ROS 2 (Humble or later) and run "
               "`source /opt/ros/<distro>/setup.bash` before tablesim")
SYNC_SLOP = 0.05  # s: rgb, depth and camera info stamps this close form one triple
DEFAULT_DT = 0.1  # s between frames when the stamps do not tell (first frame, equal stamps)


def require_rclpy():
    """The ``rclpy`` module; a ConfigError with what to install when there is none."""
    try:
        import rclpy
    except ImportError as exc:
        raise ConfigError(f"tablesim ros2 {ROS_INSTALL} (found: {exc})") from exc
    return rclpy


def _ros_message_type(name: str):
    from rosidl_runtime_py.utilities import get_message

    return get_message(name)


def _element_type(field_type: str) -> str:
    """``geometry_msgs/TransformStamped`` of ``sequence<geometry_msgs/TransformStamped>`` (or ``...[3]``)."""
    m = re.fullmatch(r"sequence<([^,>]+)(?:,\s*\d+)?>", field_type) or re.fullmatch(r"([^\[]+)\[\d*\]", field_type)
    return m.group(1) if m else field_type


def to_ros(msgtype: str, data: dict, get_message=None):
    """The rclpy message of ``msgtype`` (``pkg/msg/Name``) with the fields of a builder's dict: nested dicts fill
    nested messages, lists of dicts become lists of messages, ``bytes`` become ``array('B')`` (rclpy's fast
    path for ``uint8[]``). ``get_message(name) -> class`` defaults to ``rosidl_runtime_py``'s."""
    get_message = get_message or _ros_message_type
    return _fill(get_message(msgtype)(), data, get_message)


def _fill(msg, data: dict, get_message):
    types = msg.get_fields_and_field_types()
    for name, value in data.items():
        if name not in types:
            raise ConfigError(f"expected fields of {type(msg).__name__} ({sorted(types)}), found {name!r}")
        if isinstance(value, dict):
            _fill(getattr(msg, name), value, get_message)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            cls = get_message(_element_type(types[name]))
            setattr(msg, name, [_fill(cls(), v, get_message) for v in value])
        elif isinstance(value, bytes):
            setattr(msg, name, array.array("B", value))
        else:
            setattr(msg, name, value)
    return msg


class PerceptionBridge:
    """Runs a ``Pipeline`` on (rgb, depth, camera info) messages and returns the messages to publish.

    Messages may be rclpy's, rosbags' or builder dicts (fields read by name). The first triple initialises the
    pipeline, later ones update it with ``dt`` from the stamps. ``source`` names the estimates' frames; ``meshes``
    (``label -> (vertices, faces)``) gives their markers; ``near`` / ``far``: the depth sensor's range (m)."""

    def __init__(self, pipeline, meshes, source: str = "pipeline", topics: Topics = DEFAULT_TOPICS, near: float = 0.4,
                 far: float = 7.0):
        self.pipeline, self.source, self.topics = pipeline, source, topics
        self.near, self.far = float(near), float(far)
        self.stream = MessageStream(meshes, topics)
        self._last: float | None = None
        self.estimates: list = []

    def on_images(self, rgb_msg, depth_msg, info_msg) -> list[Out]:
        camera = camera_of_info(info_msg, self.near, self.far)
        rgb, depth = image_rgb(rgb_msg), image_depth(depth_msg)
        if rgb.shape[:2] != camera.intrinsics.shape or depth.shape != camera.intrinsics.shape:
            raise ConfigError(f"expected rgb and depth of the camera info's size {camera.intrinsics.shape}, found "
                              f"{rgb.shape[:2]} and {depth.shape}")
        hdr = depth_msg["header"] if isinstance(depth_msg, dict) else depth_msg.header
        t = stamp_seconds(hdr)
        frame_id = hdr["frame_id"] if isinstance(hdr, dict) else hdr.frame_id
        obs = Observation(rgb, depth, camera)
        if self._last is None:
            self.estimates = self.pipeline.initialize(obs)
        else:
            dt = t - self._last
            self.estimates = self.pipeline.update(obs, dt if dt > 0 else DEFAULT_DT)
        self._last = t
        t_ns = stamp_ns(t)
        tfs = estimate_transforms(self.estimates, t_ns, frame_id, self.source)
        out = [Out(self.topics.estimates, TYPES["tf"], tfs, t_ns), Out(self.topics.tf, TYPES["tf"], tfs, t_ns)]
        return out + self.stream.markers(estimate_objects(self.estimates, self.source), t_ns)


# ------------------------------------------------------------------------------------------------ rclpy glue


class RclpySink:
    """Publishes ``RosFrame`` s on a node (the ``McapRecordWrapper`` sink interface: ``write``, ``last_stamp``,
    ``close``), with ``/clock`` beside each frame."""

    def __init__(self, node, meshes, topics: Topics = DEFAULT_TOPICS, points: bool = False):
        self.node, self.topics = node, topics
        self.stream = MessageStream(meshes, topics, points)
        self._pubs: dict = {}

    @property
    def last_stamp(self) -> float | None:
        return None if self.stream.last_ns is None else self.stream.last_ns / NSEC

    def write(self, frame) -> None:
        outs = self.stream.messages(frame)
        t_ns = self.stream.last_ns
        for out in [Out(self.topics.clock, TYPES["clock"], clock(t_ns), t_ns), *outs]:
            self.publish(out)

    def publish(self, out: Out) -> None:
        pub = self._pubs.get(out.topic)
        if pub is None:
            latched = out.topic in (self.topics.tf_static, self.topics.markers)  # late subscribers get them
            pub = self._pubs[out.topic] = self.node.create_publisher(_ros_message_type(out.msgtype), out.topic,
                                                                     _qos(latched))
        pub.publish(to_ros(out.msgtype, out.message))

    def close(self) -> None:
        self._pubs.clear()


def _qos(latched: bool):
    from rclpy.qos import DurabilityPolicy, QoSProfile

    if latched:
        return QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(depth=10)


def run_publish(policy: str = "scripted", episodes: int = 1, seed: int = 0, width: int = 320, height: int = 240,
                max_steps: int = 100, realtime: bool = True, points: bool = False) -> int:
    """Publish ``episodes`` of ``policy`` in a ``pick`` env (as ``env-demo`` runs it); returns the steps."""
    rclpy = require_rclpy()
    from tablesim.ros.mcap import McapRecordWrapper, catalog_meshes

    rclpy.init()
    node = rclpy.create_node("tablesim")
    base = make_demo_env(width, height, max_steps)
    env = McapRecordWrapper(base, RclpySink(node, catalog_meshes(base.catalog), points=points))
    steps = 0
    try:
        pol = make_policy(policy, base, seed)
        for k in range(episodes):
            obs, info = env.reset(seed=seed + k)
            pol.reset()
            done = False
            while not done and rclpy.ok():
                t0 = time.perf_counter()
                obs, _, terminated, truncated, info = env.step(pol(obs, info))
                done, steps = terminated or truncated, steps + 1
                if realtime:
                    time.sleep(max(0.0, base.control_dt - (time.perf_counter() - t0)))
    finally:
        env.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return steps


def run_subscribe(segmenter: str = "learned", tracker: str = "particle", topics: Topics = DEFAULT_TOPICS,
                  near: float = 0.4, far: float = 7.0, seed: int = 0) -> None:
    """Run the pipeline on every synchronised (rgb, depth, camera info) triple until interrupted."""
    rclpy = require_rclpy()
    import message_filters
    from rclpy.qos import QoSProfile

    from tablesim.ros.mcap import catalog_meshes

    pipeline = Pipeline(segmenter, None, "mesh", tracker, seed=seed)
    bridge = PerceptionBridge(pipeline, catalog_meshes(pipeline.catalog), source=tracker or "pipeline",
                              topics=topics, near=near, far=far)
    rclpy.init()
    node = rclpy.create_node("tablesim_perception")
    sink = RclpySink(node, bridge.stream.meshes, topics)
    Image, CameraInfo = _ros_message_type(TYPES["image"]), _ros_message_type(TYPES["camera_info"])
    subs = [message_filters.Subscriber(node, Image, topics.rgb), message_filters.Subscriber(node, Image, topics.depth),
            message_filters.Subscriber(node, CameraInfo, topics.depth_info, qos_profile=QoSProfile(depth=10))]
    sync = message_filters.ApproximateTimeSynchronizer(subs, queue_size=10, slop=SYNC_SLOP)

    def on_triple(rgb, depth, info):
        try:
            outs = bridge.on_images(rgb, depth, info)
        except TablesimError as exc:  # a bad message is reported and skipped; the node goes on
            node.get_logger().error(f"tablesim: {exc}")
            return
        for out in outs:
            sink.publish(out)

    sync.registerCallback(on_triple)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
