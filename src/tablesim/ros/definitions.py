"""ROS 2 message definitions (``.msg`` text, ROS 2 Humble) of the types tablesim writes, and the ``ros2msg``
schema text that MCAP files carry: the type's own definition followed by each dependency once, every one after a
line of 80 ``=`` and ``MSG: pkg/Name`` (the layout ``rosbag2`` and ``mcap_ros2`` use).

These are the public interface definitions of ``std_msgs``, ``builtin_interfaces``, ``geometry_msgs``,
``sensor_msgs``, ``tf2_msgs``, ``visualization_msgs`` and ``rosgraph_msgs``, comments and default values left
out; the tests compare them field by field with an independent type store (rosbags' ``ROS2_HUMBLE``).
"""

from __future__ import annotations

from tablesim.errors import ConfigError

SEPARATOR = "=" * 80

#: ``pkg/Name`` -> the ``.msg`` text (one field or constant a line, complex types spelled ``pkg/Name``).
MSG = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\n"
                                      "geometry_msgs/Transform transform",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
    "sensor_msgs/Image": "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
                         "uint8 is_bigendian\nuint32 step\nuint8[] data",
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data",
    "sensor_msgs/RegionOfInterest": "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify",
    "sensor_msgs/CameraInfo": "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
                              "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
                              "uint32 binning_y\nsensor_msgs/RegionOfInterest roi",
    "sensor_msgs/PointField": "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\n"
                              "uint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\n"
                              "string name\nuint32 offset\nuint8 datatype\nuint32 count",
    "sensor_msgs/PointCloud2": "std_msgs/Header header\nuint32 height\nuint32 width\n"
                               "sensor_msgs/PointField[] fields\nbool is_bigendian\nuint32 point_step\n"
                               "uint32 row_step\nuint8[] data\nbool is_dense",
    "sensor_msgs/JointState": "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                              "float64[] effort",
    "visualization_msgs/UVCoordinate": "float32 u\nfloat32 v",
    "visualization_msgs/MeshFile": "string filename\nuint8[] data",
    "visualization_msgs/Marker": "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\n"
                                 "int32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\n"
                                 "int32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\n"
                                 "int32 TRIANGLE_LIST=11\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\n"
                                 "int32 DELETEALL=3\n"
                                 "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
                                 "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
                                 "builtin_interfaces/Duration lifetime\nbool frame_locked\n"
                                 "geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\n"
                                 "string texture_resource\nsensor_msgs/CompressedImage texture\n"
                                 "visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\n"
                                 "string mesh_resource\nvisualization_msgs/MeshFile mesh_file\n"
                                 "bool mesh_use_embedded_materials",
    "visualization_msgs/MarkerArray": "visualization_msgs/Marker[] markers",
    "rosgraph_msgs/Clock": "builtin_interfaces/Time clock",
}


def short_name(msgtype: str) -> str:
    """``pkg/Name`` of ``pkg/msg/Name`` or ``pkg/Name``; a ConfigError for a type tablesim has no definition of."""
    parts = msgtype.split("/")
    name = f"{parts[0]}/{parts[-1]}" if len(parts) in (2, 3) and (len(parts) == 2 or parts[1] == "msg") else msgtype
    if name not in MSG:
        raise ConfigError(f"expected a ROS 2 message type among {sorted(MSG)}, found {msgtype!r}")
    return name


def field_types(name: str) -> list[str]:
    """The complex (``pkg/Name``) field types of one definition, in field order, arrays unwrapped."""
    out = []
    for line in MSG[short_name(name)].splitlines():
        kind = line.split()[0]
        if "=" in line or "/" not in kind:
            continue
        out.append(kind.split("[")[0])
    return out


def dependencies(msgtype: str) -> list[str]:
    """Every type ``msgtype`` uses, directly or through others, each once, depth first in field order."""
    seen: list[str] = []

    def visit(name: str) -> None:
        for dep in field_types(name):
            if dep not in seen:
                seen.append(dep)
                visit(dep)

    visit(short_name(msgtype))
    return seen


def schema_text(msgtype: str) -> str:
    """The ``ros2msg`` schema of ``msgtype`` (``sensor_msgs/msg/Image`` or ``sensor_msgs/Image``): its definition,
    then each dependency as ``MSG: pkg/Name`` after a separator line."""
    name = short_name(msgtype)
    parts = [MSG[name]] + [f"{SEPARATOR}\nMSG: {dep}\n{MSG[dep]}" for dep in dependencies(name)]
    return "\n".join(parts) + "\n"
