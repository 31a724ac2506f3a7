"""ROS 2 messages of tablesim frames, as plain dicts: the one set of builders the MCAP writer
(:mod:`tablesim.ros.mcap`) and the rclpy node (:mod:`tablesim.ros.node`) both use. Pure numpy, no ROS.

A message is a nested ``dict`` of the ROS 2 fields (``uint8[]`` as ``bytes``, other arrays as lists), which
``mcap_ros2``'s writer encodes and :func:`tablesim.ros.node.to_ros` copies into rclpy message objects.

Frames (REP 103 / REP 105 names):

- ``world``: MuJoCo's world (z up), the fixed frame;
- ``head_camera``: the camera body in ROS' body convention (x forward, y left, z up), child of ``world`` (on
  ``/tf``, every frame);
- ``head_camera_optical_frame``: ROS' optical frame (x right, y down, z forward), child of ``head_camera`` by the
  fixed rotation ``R_LINK_OPTICAL`` (on ``/tf_static``). It is tablesim's camera frame (OpenCV's), so
  ``T_world_cam`` = world -> head_camera -> head_camera_optical_frame, and the images and camera info carry it;
- ``truth/<instance id>_<label>``: each object's true pose (model frame at its bounding-box centre), child of
  ``world``; ``estimate/<source>/<track id>_<label>``: each estimated pose (``source`` names the pipeline,
  e.g. the tracker), child of ``world`` in recordings, of the image's frame in the live node.

Stamps are simulation time: ``stamp`` seconds -> ``t_ns`` integer nanoseconds (rounded; every builder takes it)
-> ``{"sec", "nanosec"}``.

Topics (``Topics``): rgb ``Image`` (``rgb8``) and depth ``Image`` (``32FC1``, metres, 0 = no measurement as in
tablesim: depth values equal the frame's; ``nan_depth=True`` writes NaN there instead, REP 118's "invalid"),
one ``CameraInfo`` beside each (plumb_bob with the camera's ``d = [k1, k2, p1, p2, k3]``, zeros for a pinhole;
``P = [K | 0]``), an optional ``PointCloud2``
(x, y, z float32 m in the optical frame and PCL's packed ``rgb``, valid pixels only, row-major), ``/tf``,
``/tf_static``, ``JointState`` and a ``MarkerArray`` of the object meshes.

Markers: one ``TRIANGLE_LIST`` per object (the catalog mesh's triangles, model frame), ``frame_locked`` to the
object's own tf frame with an identity pose, so a viewer moves it with ``/tf`` and it needs sending only when the
set of objects changes (``MessageStream`` sends a ``DELETEALL`` and the full set then). Triangles, not a
``MESH_RESOURCE`` with a ``file://`` URI: the recording then plays on any machine, in RViz and Foxglove alike,
without the tablesim assets at the same path; sending the meshes once keeps that cheap.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from tablesim import lens
from tablesim.errors import ConfigError
from tablesim.geometry import (
    Camera,
    CameraIntrinsics,
    dist_coefficients,
    hsv255_to_rgb,
    invert,
    make_pose,
    mat_to_quat,
    quat_to_mat,
)

WORLD = "world"
CAMERA_LINK = "head_camera"
OPTICAL_FRAME = "head_camera_optical_frame"
#: Rotation of the optical frame (x right, y down, z forward) in the camera body frame (x forward, y left, z up).
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_LINK_OPTICAL = make_pose(R_LINK_OPTICAL)
NS_TRUTH = "truth"
NS_ESTIMATE = "estimate"
TRUTH_SV = (150.0, 150.0)  # saturation, value (0..255) of a true object's marker colour drawn from its hue alone
ESTIMATE_RGBA = (1.0, 0.55, 0.0, 0.6)  # markers of estimated poses: translucent orange
LOST_RGBA = (0.5, 0.5, 0.5, 0.3)  # ... of estimates whose track is lost
MARKER_TRIANGLE_LIST, MARKER_ADD, MARKER_DELETEALL = 11, 0, 3
POINT_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
PLUMB_BOB = "plumb_bob"  # CameraInfo's distortion model of OpenCV's k1 k2 p1 p2 k3 (camera_calibration_parsers)
NSEC = 1_000_000_000

#: ROS 2 message types tablesim writes, by topic role.
TYPES = {
    "image": "sensor_msgs/msg/Image",
    "camera_info": "sensor_msgs/msg/CameraInfo",
    "points": "sensor_msgs/msg/PointCloud2",
    "tf": "tf2_msgs/msg/TFMessage",
    "markers": "visualization_msgs/msg/MarkerArray",
    "joints": "sensor_msgs/msg/JointState",
    "clock": "rosgraph_msgs/msg/Clock",
}


@dataclass(frozen=True)
class Topics:
    """Topic names (a head RGB-D camera in the layout of ROS camera drivers)."""

    rgb: str = "/head_camera/color/image_raw"
    rgb_info: str = "/head_camera/color/camera_info"
    depth: str = "/head_camera/depth/image_raw"
    depth_info: str = "/head_camera/depth/camera_info"
    points: str = "/head_camera/depth/points"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    markers: str = "/tablesim/object_markers"
    joints: str = "/joint_states"
    estimates: str = "/tablesim/estimates"  # the live node's estimated poses (TFMessage, camera frame -> estimate)
    clock: str = "/clock"  # the live node's simulation time (rosgraph_msgs/Clock), for use_sim_time


DEFAULT_TOPICS = Topics()


@dataclass(frozen=True, eq=False)
class PosedObject:
    """One object to publish: marker namespace ``ns`` (``truth`` or ``estimate/<source>``), ``id`` (instance or
    track id), ``label`` (catalog class), ``T_world_obj`` (4, 4) m, marker colour ``rgba`` in [0, 1]."""

    ns: str
    id: int
    label: str
    T_world_obj: np.ndarray = field(repr=False)
    rgba: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)

    @property
    def frame_id(self) -> str:
        return object_frame(self.ns, self.id, self.label)


@dataclass(frozen=True, eq=False)
class JointSample:
    """Joint ``names``, ``position`` (n,) rad or m and ``velocity`` (n,) rad/s or m/s."""

    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class RosFrame:
    """Everything published at one instant: ``stamp`` s (simulation time), the posed ``camera`` (OpenCV frame),
    ``rgb`` (H, W, 3) uint8 and ``depth`` (H, W) float32 m (either may be None), ``objects`` (true and estimated
    poses) and ``joints`` (or None)."""

    stamp: float
    camera: Camera
    rgb: np.ndarray | None = field(default=None, repr=False)
    depth: np.ndarray | None = field(default=None, repr=False)
    objects: tuple[PosedObject, ...] = ()
    joints: JointSample | None = None


@dataclass(frozen=True)
class Out:
    """One message to send: ``topic``, ROS 2 ``msgtype`` (``pkg/msg/Name``), the message dict, ``stamp_ns``."""

    topic: str
    msgtype: str
    message: dict = field(repr=False)
    stamp_ns: int


# ------------------------------------------------------------------------------------------------ names, time


def object_frame(ns: str, id: int, label: str) -> str:
    """The tf frame of an object: ``truth/3_teapot``, ``estimate/particle/2_cup``."""
    return f"{ns}/{int(id)}_{label}"


def stamp_ns(t: float) -> int:
    """Seconds -> integer nanoseconds (rounded); a ConfigError for a negative or non-finite time."""
    if not np.isfinite(t) or t < 0:
        raise ConfigError(f"expected a stamp in seconds >= 0, found {t!r}")
    return int(round(float(t) * NSEC))


def time_msg(t_ns: int) -> dict:
    return {"sec": int(t_ns // NSEC), "nanosec": int(t_ns % NSEC)}


def header(t_ns: int, frame_id: str) -> dict:
    return {"stamp": time_msg(t_ns), "frame_id": frame_id}


def stamp_seconds(hdr) -> float:
    """Seconds of a ``std_msgs/Header`` (a dict, an rclpy or a rosbags message)."""
    stamp = _get(hdr, "stamp")
    return _get(stamp, "sec") + _get(stamp, "nanosec") * 1e-9


def _get(msg, name: str):
    return msg[name] if isinstance(msg, dict) else getattr(msg, name)


# ------------------------------------------------------------------------------------------------ builders


def rgb_image(rgb: np.ndarray, t_ns: int, frame_id: str = OPTICAL_FRAME) -> dict:
    """``sensor_msgs/Image`` ``rgb8`` of an (H, W, 3) uint8 image (row 0 at the top)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ConfigError(f"expected an rgb image (H, W, 3) uint8, found {rgb.shape} {rgb.dtype}")
    H, W = rgb.shape[:2]
    return {"header": header(t_ns, frame_id), "height": H, "width": W, "encoding": "rgb8", "is_bigendian": 0,
            "step": 3 * W, "data": np.ascontiguousarray(rgb).tobytes()}


def depth_image(depth: np.ndarray, t_ns: int, frame_id: str = OPTICAL_FRAME, nan_depth: bool = False) -> dict:
    """``sensor_msgs/Image`` ``32FC1`` (little-endian float32 m) of an (H, W) depth; 0 stays 0 (no measurement)
    unless ``nan_depth``, which writes NaN there."""
    depth = np.asarray(depth)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise ConfigError(f"expected a depth image (H, W) float32 in metres, found {depth.shape} {depth.dtype}")
    d = depth.astype("<f4")
    if nan_depth:
        d = np.where(d > 0, d, np.float32(np.nan)).astype("<f4")
    H, W = d.shape
    return {"header": header(t_ns, frame_id), "height": H, "width": W, "encoding": "32FC1", "is_bigendian": 0,
            "step": 4 * W, "data": np.ascontiguousarray(d).tobytes()}


def camera_info(intrinsics: CameraIntrinsics, t_ns: int, frame_id: str = OPTICAL_FRAME) -> dict:
    """``sensor_msgs/CameraInfo`` of a camera: K, R = I, P = [K | 0], the size and ``plumb_bob`` distortion
    ``d = [k1, k2, p1, p2, k3]`` (OpenCV's model and order, as ``intrinsics.dist``; zeros for a pinhole)."""
    K = intrinsics.K
    P = np.hstack([K, np.zeros((3, 1))])
    d = list(dist_coefficients(intrinsics.dist) or (0.0,) * 5)
    return {"header": header(t_ns, frame_id), "height": int(intrinsics.height), "width": int(intrinsics.width),
            "distortion_model": PLUMB_BOB, "d": d, "k": K.ravel().tolist(),
            "r": np.eye(3).ravel().tolist(), "p": P.ravel().tolist(), "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def point_cloud(depth: np.ndarray, K: np.ndarray, t_ns: int, rgb: np.ndarray | None = None,
                frame_id: str = OPTICAL_FRAME, dist=()) -> dict:
    """``sensor_msgs/PointCloud2`` of the pixels with depth > 0: x, y, z float32 m (camera frame), plus ``rgb``
    (PCL's packing: 0x00RRGGBB read as float32) when ``rgb`` is given; unorganised (height 1), row-major.
    ``dist``: the lens's OpenCV coefficients (each pixel's ray undistorted, ``lens.backproject``); none: K's."""
    depth = np.asarray(depth)
    v, u = np.nonzero(depth > 0)
    if dist_coefficients(dist):
        K = np.asarray(K, np.float64)
        H, W = depth.shape
        intr = CameraIntrinsics.from_K(K, W, H, dist)
        xyz = lens.backproject(depth, intr).astype("<f4")
    else:
        z = depth[v, u].astype(np.float64)
        xyz = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=1).astype("<f4")
    names = ["x", "y", "z"]
    columns = [xyz]
    if rgb is not None:
        c = np.asarray(rgb)[v, u].astype(np.uint32)
        packed = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
        columns.append(packed.astype("<u4").view("<f4")[:, None])
        names.append("rgb")
    data = np.ascontiguousarray(np.hstack(columns), dtype="<f4")
    step = 4 * len(names)
    fields = [{"name": n, "offset": 4 * i, "datatype": POINT_FLOAT32, "count": 1} for i, n in enumerate(names)]
    return {"header": header(t_ns, frame_id), "height": 1, "width": len(data), "fields": fields,
            "is_bigendian": False, "point_step": step, "row_step": step * len(data), "data": data.tobytes(),
            "is_dense": True}


def transform(T_parent_child: np.ndarray, t_ns: int, parent: str, child: str) -> dict:
    """``geometry_msgs/TransformStamped``: the pose of ``child`` in ``parent`` (4x4, m); quaternion (x, y, z, w)."""
    T = np.asarray(T_parent_child, dtype=np.float64)
    w, x, y, z = mat_to_quat(T[:3, :3])
    t = T[:3, 3]
    return {"header": header(t_ns, parent), "child_frame_id": child,
            "transform": {"translation": {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])},
                          "rotation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}}}


def pose_of_transform(msg) -> np.ndarray:
    """4x4 pose of a ``geometry_msgs/Transform`` (dict or message object); the inverse of :func:`transform`."""
    t, q = _get(msg, "translation"), _get(msg, "rotation")
    R = quat_to_mat([_get(q, "w"), _get(q, "x"), _get(q, "y"), _get(q, "z")])
    return make_pose(R, [_get(t, "x"), _get(t, "y"), _get(t, "z")])


def tf_message(transforms: Sequence[dict]) -> dict:
    return {"transforms": list(transforms)}


def joint_state(joints: JointSample, t_ns: int) -> dict:
    """``sensor_msgs/JointState`` (no effort)."""
    n = len(joints.names)
    pos = np.asarray(joints.position, dtype=np.float64)
    vel = np.zeros(0) if joints.velocity is None else np.asarray(joints.velocity, dtype=np.float64)
    if pos.shape != (n,) or vel.shape not in ((0,), (n,)):
        raise ConfigError(f"expected {n} joint positions (and velocities), found {pos.shape} and {vel.shape}")
    return {"header": header(t_ns, ""), "name": list(joints.names), "position": pos.tolist(),
            "velocity": vel.tolist(), "effort": []}


def triangle_points(vertices: np.ndarray, faces: np.ndarray) -> list[dict]:
    """The ``geometry_msgs/Point`` list of a mesh's triangles (3 per face, model frame, m)."""
    return [{"x": x, "y": y, "z": z} for x, y, z in np.asarray(vertices, float)[np.asarray(faces)].reshape(-1, 3)
            .tolist()]


def mesh_marker(obj: PosedObject, points: list[dict], t_ns: int) -> dict:
    """``visualization_msgs/Marker``: a ``TRIANGLE_LIST`` of ``points`` locked to the object's tf frame."""
    r, g, b, a = (float(c) for c in obj.rgba)
    return {"header": header(t_ns, obj.frame_id), "ns": obj.ns, "id": int(obj.id), "type": MARKER_TRIANGLE_LIST,
            "action": MARKER_ADD, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                           "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "scale": {"x": 1.0, "y": 1.0, "z": 1.0}, "color": {"r": r, "g": g, "b": b, "a": a},
            "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": True, "points": points, "colors": [],
            "text": obj.label, "mesh_resource": "", "mesh_use_embedded_materials": False}


def clock(t_ns: int) -> dict:
    """``rosgraph_msgs/Clock`` of a stamp in ns."""
    return {"clock": time_msg(t_ns)}


def delete_all_marker(t_ns: int) -> dict:
    return {"header": header(t_ns, WORLD), "ns": "", "id": 0, "type": 0, "action": MARKER_DELETEALL}


def camera_transforms(T_world_cam: np.ndarray, t_ns: int) -> dict:
    """world -> head_camera (the camera body, ROS axes) of an OpenCV-frame ``T_world_cam``."""
    return transform(np.asarray(T_world_cam, float) @ invert(T_LINK_OPTICAL), t_ns, WORLD, CAMERA_LINK)


# ------------------------------------------------------------------------------------------------ objects


def hue_rgba(hue: float | None, alpha: float = 1.0) -> tuple[float, float, float, float]:
    """A marker colour of a hue in degrees (saturation and value ``TRUTH_SV``); light grey without a hue."""
    if hue is None:
        return (0.8, 0.8, 0.8, alpha)
    r, g, b = hsv255_to_rgb(np.array([hue, *TRUTH_SV]))
    return (float(r), float(g), float(b), alpha)


def truth_object(instance_id: int, label: str, T_world_obj: np.ndarray, rgba=None, hue=None) -> PosedObject:
    return PosedObject(NS_TRUTH, int(instance_id), label, np.asarray(T_world_obj, float),
                       tuple(float(c) for c in rgba) if rgba is not None else hue_rgba(hue))


def estimate_objects(estimates, source: str = "pipeline") -> tuple[PosedObject, ...]:
    """``PosedObject`` of each ``tablesim.perception.types.Estimate`` at its ``T_world_obj``, namespace
    ``estimate/<source>``; lost tracks are grey."""
    ns = f"{NS_ESTIMATE}/{source}"
    return tuple(PosedObject(ns, int(e.track_id), e.label, np.asarray(e.T_world_obj, float),
                             LOST_RGBA if e.status == "lost" else ESTIMATE_RGBA) for e in estimates)


# ------------------------------------------------------------------------------------------------ a stream


class MessageStream:
    """Turns ``RosFrame`` s into the messages to send (``Out``), remembering what needs sending once: the static
    camera transform (first frame) and the mesh markers (again whenever the objects or their colours change).

    ``meshes(label) -> (vertices (n, 3) m, faces (m, 3))`` gives a class's mesh (e.g. from the catalog);
    ``points``: also a ``PointCloud2``; ``nan_depth``: NaN instead of 0 where depth has no measurement.
    Stamps must not go back in time (a ConfigError)."""

    def __init__(self, meshes: Callable[[str], tuple[np.ndarray, np.ndarray]], topics: Topics = DEFAULT_TOPICS,
                 points: bool = False, nan_depth: bool = False):
        self.meshes, self.topics, self.points, self.nan_depth = meshes, topics, bool(points), bool(nan_depth)
        self._static_sent = False
        self._marker_key: tuple | None = None
        self._mesh_points: dict[str, list[dict]] = {}
        self.last_ns: int | None = None

    def messages(self, frame: RosFrame) -> list[Out]:
        t_ns = stamp_ns(frame.stamp)
        if self.last_ns is not None and t_ns < self.last_ns:
            raise ConfigError(f"expected stamps that do not go back in time, found {frame.stamp} s after "
                              f"{self.last_ns / NSEC} s")
        self.last_ns = t_ns
        out = self._camera(frame, t_ns)
        out.append(self._tf(frame, t_ns))
        if frame.joints is not None:
            out.append(Out(self.topics.joints, TYPES["joints"], joint_state(frame.joints, t_ns), t_ns))
        out += self.markers(frame.objects, t_ns)
        return out

    def _camera(self, frame: RosFrame, t_ns: int) -> list[Out]:
        t, intr = self.topics, frame.camera.intrinsics
        out = []
        if not self._static_sent:
            static = transform(T_LINK_OPTICAL, t_ns, CAMERA_LINK, OPTICAL_FRAME)
            out.append(Out(t.tf_static, TYPES["tf"], tf_message([static]), t_ns))
            self._static_sent = True
        if frame.rgb is not None:
            out.append(Out(t.rgb, TYPES["image"], rgb_image(frame.rgb, t_ns), t_ns))
            out.append(Out(t.rgb_info, TYPES["camera_info"], camera_info(intr, t_ns), t_ns))
        if frame.depth is not None:
            if frame.depth.shape != intr.shape:
                raise ConfigError(f"expected a depth image of the camera's size {intr.shape}, found "
                                  f"{frame.depth.shape}")
            out.append(Out(t.depth, TYPES["image"], depth_image(frame.depth, t_ns, nan_depth=self.nan_depth), t_ns))
            out.append(Out(t.depth_info, TYPES["camera_info"], camera_info(intr, t_ns), t_ns))
            if self.points:
                out.append(Out(t.points, TYPES["points"], point_cloud(frame.depth, intr.K, t_ns, frame.rgb,
                                                                             dist=intr.dist), t_ns))
        return out

    def _tf(self, frame: RosFrame, t_ns: int) -> Out:
        tfs = [camera_transforms(frame.camera.T_world_cam, t_ns)]
        tfs += [transform(o.T_world_obj, t_ns, WORLD, o.frame_id) for o in frame.objects]
        return Out(self.topics.tf, TYPES["tf"], tf_message(tfs), t_ns)

    def markers(self, objects: Sequence[PosedObject], t_ns: int) -> list[Out]:
        """The ``MarkerArray`` of ``objects`` (``DELETEALL`` first) when they differ from the last sent (ids,
        labels, colours), else nothing: markers follow their tf frames by themselves."""
        key = tuple((o.ns, o.id, o.label, o.rgba) for o in objects)
        if key == self._marker_key:
            return []
        self._marker_key = key
        markers = [delete_all_marker(t_ns)] + [mesh_marker(o, self._points_of(o.label), t_ns) for o in objects]
        return [Out(self.topics.markers, TYPES["markers"], {"markers": markers}, t_ns)]

    def _points_of(self, label: str) -> list[dict]:
        if label not in self._mesh_points:
            self._mesh_points[label] = triangle_points(*self.meshes(label))
        return self._mesh_points[label]


# ------------------------------------------------------------------------------------------------ decoders


def _bytes(data) -> np.ndarray:
    """uint8 array of a ``uint8[]`` field: bytes, array.array('B'), a numpy array or a list of ints."""
    try:
        return np.frombuffer(data, np.uint8)
    except TypeError:
        return np.asarray(data, dtype=np.uint8)


def _rows(msg, channels: int, dtype: str) -> np.ndarray:
    """(H, W, channels) array of an image message, honouring ``step`` (row padding) and ``is_bigendian``."""
    H, W, step = int(_get(msg, "height")), int(_get(msg, "width")), int(_get(msg, "step"))
    item = np.dtype(dtype).newbyteorder(">" if _get(msg, "is_bigendian") else "<")
    row = W * channels * item.itemsize
    data = _bytes(_get(msg, "data"))
    if step < row or len(data) < step * H:
        raise ConfigError(f"expected a {_get(msg, 'encoding')} image of {H}x{W} (step >= {row}, {step * H} "
                          f"bytes), found step {step} and {len(data)} bytes")
    rows = data[: step * H].reshape(H, step)[:, :row]
    return np.ascontiguousarray(rows).view(item).reshape(H, W, channels)


def image_rgb(msg) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an ``Image`` in ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8`` or ``mono8``."""
    enc = _get(msg, "encoding")
    layouts = {"rgb8": (3, [0, 1, 2]), "bgr8": (3, [2, 1, 0]), "rgba8": (4, [0, 1, 2]), "bgra8": (4, [2, 1, 0]),
               "mono8": (1, [0, 0, 0])}
    if enc not in layouts:
        raise ConfigError(f"expected a colour image encoding among {sorted(layouts)}, found {enc!r}")
    channels, order = layouts[enc]
    return np.ascontiguousarray(_rows(msg, channels, "u1")[:, :, order].astype(np.uint8))


def image_depth(msg) -> np.ndarray:
    """(H, W) float32 metres of a depth ``Image``: ``32FC1`` (m) or ``16UC1`` (mm); NaN, inf and negative
    values become 0 (no measurement)."""
    enc = _get(msg, "encoding")
    if enc == "32FC1":
        d = _rows(msg, 1, "f4")[:, :, 0].astype(np.float32)
    elif enc in ("16UC1", "mono16"):
        d = _rows(msg, 1, "u2")[:, :, 0].astype(np.float32) / np.float32(1000.0)
    else:
        raise ConfigError(f"expected a depth image encoding 32FC1 (m) or 16UC1 (mm), found {enc!r}")
    return np.where(np.isfinite(d) & (d > 0), d, np.float32(0.0)).astype(np.float32)


def camera_of_info(msg, near: float = 0.4, far: float = 7.0, T_world_cam: np.ndarray | None = None) -> Camera:
    """The tablesim ``Camera`` of a ``CameraInfo``: K, size and lens (``plumb_bob`` ``d = [k1, k2, p1, p2, k3]``
    into ``intrinsics.dist``; world = the camera frame, ``world_up`` False, unless ``T_world_cam``, a ROS world
    frame: z up). A ConfigError for any other
    distortion model with non-zero ``d`` (rectify such images first, image_proc)."""
    K = np.asarray(_get(msg, "k"), dtype=np.float64).reshape(3, 3)
    intr = CameraIntrinsics.from_K(K, int(_get(msg, "width")), int(_get(msg, "height")), info_distortion(msg))
    if T_world_cam is None:
        return Camera(intr, np.eye(4), near, far, world_up=False)
    return Camera(intr, np.asarray(T_world_cam, float), near, far)


def info_distortion(msg) -> tuple[float, ...]:
    """OpenCV's ``(k1, k2, p1, p2, k3)`` of a ``CameraInfo``'s ``plumb_bob`` ``d`` (``()`` when all zero, for any
    model); a ConfigError for another model with non-zero ``d`` or a ``d`` of another length."""
    d = [float(x) for x in np.asarray(_get(msg, "d"), dtype=np.float64).ravel()]
    if not any(abs(x) > 1e-12 for x in d):
        return ()
    model = _get(msg, "distortion_model")
    if model != PLUMB_BOB:
        raise ConfigError(f"expected distortion_model {PLUMB_BOB!r} (OpenCV's k1 k2 p1 p2 k3) or zero d (a "
                          f"rectified image), found {model!r} with d = {d}; publish image_rect (image_proc) instead")
    if len(d) != 5:
        raise ConfigError(f"expected {PLUMB_BOB} d = [k1, k2, p1, p2, k3] (5 numbers), found {len(d)}: {d}")
    return dist_coefficients(d)


def estimate_transforms(estimates, t_ns: int, parent: str, source: str = "pipeline") -> dict:
    """``TFMessage`` of estimated poses in the image's frame: ``parent`` -> ``estimate/<source>/<id>_<label>``
    with ``T_cam_obj`` (lost tracks left out)."""
    ns_est = f"{NS_ESTIMATE}/{source}"
    return tf_message([transform(e.T_cam_obj, t_ns, parent, object_frame(ns_est, e.track_id, e.label))
                       for e in estimates if e.status != "lost"])
