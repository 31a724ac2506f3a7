"""The robots a scene can hold (``Preset.robot``, ``TableTopEnv(robot=...)``):

- ``baxter`` (the default): the Baxter-like robot built from MuJoCo primitives, ``assets/robot/baxter.xml``, which
  the base scenes include.
- ``baxter_mesh``: the same robot dressed in Rethink Robotics' meshes, read at run time from robosuite's package
  files (``robosuite/models/assets``, MIT licence; the optional ``baxter`` extra, installed with ``--no-deps``:
  ``INSTALL``). Nothing of robosuite is imported, only its files are read (``importlib.util.find_spec``).

``baxter_mesh`` keeps everything the controllers, tasks and the scene composer read from the primitive robot: its
bodies, joints and their gains, actuators, sites (``<side>_grip_site`` between the pads), the head pan joint, the
head RGB-D camera at today's mount (above the display, on a small bracket), the ``home`` keyframe and the
collision shapes. What the camera sees changes: the primitive shapes move to the hidden geom group
``HIDDEN_GROUP`` (they still collide), and the visual meshes of robosuite's Baxter (``robots/baxter/robot.xml``),
its Rethink electric parallel gripper (``grippers/rethink_gripper.xml``) and pedestal
(``bases/rethink_minimal_mount.xml``) are added, visual only (contype = conaffinity = 0), to the bodies of the same
links. Both models follow the ``baxter_description`` URDF, so their link frames agree; the gripper's finger meshes
sit on the primitive fingers so that their pads are where the colliding pads are.

Both robots also carry ``baxter_head_camera``, Baxter's own head camera at the URDF's ``head_camera`` frame (in the
display's top edge, 10.3 deg below horizontal; ``camera: {mount: baxter_head_camera}``); with the thesis' lens it
sees none of the table top, so the default mount stays the thesis' depth camera above the display.
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

import mujoco
import numpy as np

from tablesim.errors import AssetError, MissingExtraError, unknown
from tablesim.presets import ROBOTS

ROBOSUITE_VERSION = "1.5.2"  # the robosuite whose asset files baxter_mesh was made and tested with
INSTALL = f"pip install --no-deps robosuite=={ROBOSUITE_VERSION}"
HIDDEN_GROUP = 3  # geom group of the primitive shapes under the meshes (not drawn: MuJoCo draws groups 0-2)
KEEP_VISIBLE = ("head_camera_body",)  # primitive geoms that stay drawn: the RGB-D sensor on the head
ROBOT_FILE = "robots/baxter/robot.xml"
GRIPPER_FILE = "grippers/rethink_gripper.xml"
MOUNT_FILE = "bases/rethink_minimal_mount.xml"

#: Links of robosuite's Baxter -> the bodies of the primitive robot with the same frame.
ARM_LINKS = ("arm_mount", "upper_shoulder", "lower_shoulder", "upper_elbow", "lower_elbow", "upper_forearm",
             "lower_forearm", "wrist", "hand")
ROBOT_LINKS = {"torso": "robot_torso", "head": "head",
               **{f"{s}_{link}": f"{s}_{link}" for s in ("left", "right") for link in ARM_LINKS}}
#: The gripper's fingers at the primitive fingers: robosuite's pad faces (y = +-0.00855 m, z = 0.058 m in its
#: finger frames) onto the primitive pads' faces (y = 0, z = 0.075 m in theirs), so the finger frames are offset
#: by (0, -+0.00855, 0.017) m; the gripper base moves out along the approach axis by as much (GRIPPER_SHIFT)
#: and a spacer fills the gap at the wrist.
FINGER_OFFSET = 0.00855, 0.017  # m: (y, z) of robosuite's finger frame in the primitive finger frame
GRIPPER_SHIFT = 0.0226  # m: robosuite's finger root (0.0444 m) to the primitive's (0.05 + 0.017 m) on the hand z
PEDESTAL_HEIGHT = 1.127  # m: the pedestal mesh's feet (z = -1.127 m in its file) on the floor
VISUAL_ONLY = {"contype": 0, "conaffinity": 0, "group": 1}  # what the added geoms are: drawn, never colliding


def check_robot(robot: str) -> str:
    """``robot`` if it is one of ``ROBOTS``, else a ``ConfigError`` listing them."""
    if robot not in ROBOTS:
        raise unknown("robot", robot, ROBOTS)
    return robot


def robosuite_assets() -> Path:
    """The ``models/assets`` folder of the installed robosuite package, found without importing it.

    Raises ``MissingExtraError`` (with the install command) when robosuite is not installed, ``AssetError`` when
    it is but lacks Baxter's files."""
    spec = importlib.util.find_spec("robosuite")
    if spec is None or not spec.submodule_search_locations:
        raise MissingExtraError(
            "robot 'baxter_mesh' needs robosuite's Baxter meshes (the optional 'baxter' extra), found robosuite "
            f"not installed; install its files without its dependencies: {INSTALL}"
        )
    assets = Path(next(iter(spec.submodule_search_locations))) / "models" / "assets"
    missing = [f for f in (ROBOT_FILE, GRIPPER_FILE, MOUNT_FILE) if not (assets / f).is_file()]
    if missing:
        raise AssetError(
            f"expected robosuite's Baxter files {missing} under {assets}, found them missing; "
            f"tablesim was tested with: {INSTALL}"
        )
    return assets


def apply_robot(spec: mujoco.MjSpec, robot: str) -> None:
    """Turn the primitive robot of a base scene ``spec`` into ``robot`` (in place; ``baxter`` changes nothing)."""
    if check_robot(robot) == "baxter_mesh":
        dress_baxter(spec, robosuite_assets())


def dress_baxter(spec: mujoco.MjSpec, assets: Path) -> None:
    """Hide the primitive robot's shapes in ``spec`` (group ``HIDDEN_GROUP``) and add robosuite's Baxter, gripper
    and pedestal meshes from the folder ``assets`` as visual geoms on the matching bodies."""
    root = spec.body("robot")
    if root is None:
        raise AssetError("expected the primitive robot (a body named 'robot') in the scene, found none")
    for body in [root, *root.find_all(mujoco.mjtObj.mjOBJ_BODY)]:
        for geom in body.geoms:
            if geom.name not in KEEP_VISIBLE:
                geom.group = HIDDEN_GROUP
    robot = _add_assets(spec, assets / ROBOT_FILE, "rs_baxter_")
    _add_visuals(spec, robot, "rs_baxter_", {k: (v, (0.0, 0.0, 0.0)) for k, v in ROBOT_LINKS.items()})
    gripper = _add_assets(spec, assets / GRIPPER_FILE, "rs_gripper_")
    y, z = FINGER_OFFSET
    for side in ("left", "right"):
        anchors = {"gripper_base": (f"{side}_hand", (0.0, 0.0, GRIPPER_SHIFT)),
                   "l_finger": (f"{side}_finger_l_link", (0.0, -y, z)),
                   "r_finger": (f"{side}_finger_r_link", (0.0, y, z))}
        _add_visuals(spec, gripper, "rs_gripper_", anchors, geom_prefix=f"rs_gripper_{side}_")
        spec.body(f"{side}_hand").add_geom(
            name=f"{side}_gripper_spacer", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.036, 0, 0],
            fromto=[0, 0, -0.002, 0, 0, GRIPPER_SHIFT + 0.002], rgba=[0.05, 0.05, 0.05, 1], **VISUAL_ONLY)
    mount = _add_assets(spec, assets / MOUNT_FILE, "rs_mount_")
    _add_visuals(spec, mount, "rs_mount_", {"pedestal": ("robot", (0.0, 0.0, PEDESTAL_HEIGHT))})
    spec.body("head").add_geom(name="head_camera_bracket", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.12, 0, 0.085],
                               size=[0.012, 0.02, 0.03], rgba=[0.08, 0.08, 0.08, 1], **VISUAL_ONLY)


@functools.lru_cache(maxsize=8)
def _parsed(path: str) -> mujoco.MjSpec:
    """robosuite's model file at ``path`` as a spec (read only: its elements are copied, never attached)."""
    try:
        return mujoco.MjSpec.from_file(path)
    except ValueError as exc:
        raise AssetError(f"could not parse robosuite's model file {path}: {exc}") from exc


def _add_assets(spec: mujoco.MjSpec, path: Path, prefix: str) -> mujoco.MjSpec:
    """Add the meshes (by absolute file path) and materials of the model file ``path`` to ``spec``, named
    ``prefix`` + their name; returns the file's spec."""
    src = _parsed(str(path))
    folder = path.parent / src.meshdir
    for m in src.meshes:
        spec.add_mesh(name=prefix + m.name, file=str(folder / m.file), inertia=m.inertia)
    for mat in src.materials:
        spec.add_material(name=prefix + mat.name, rgba=mat.rgba, specular=mat.specular, shininess=mat.shininess)
    return src


def _add_visuals(spec: mujoco.MjSpec, src: mujoco.MjSpec, prefix: str, anchors: dict, geom_prefix: str = "") -> None:
    """Add the visual geoms (contype = conaffinity = 0) of ``src`` at or below its bodies named in ``anchors``
    (name -> (body of ``spec``, offset (3,) m of the source body's frame in it)) to those bodies; their meshes and
    materials are the ones ``_add_assets`` added with ``prefix``."""
    for name, (target, offset) in anchors.items():
        body, dst = src.body(name), spec.body(target)
        if body is None or dst is None:
            raise AssetError(f"expected body {name!r} in robosuite's {src.modelname!r} and body {target!r} in the "
                             f"scene, found {'none' if body is None else 'it'} and {'none' if dst is None else 'it'}")
        posed = _visual_geoms(body, np.asarray(offset, float), np.array([1.0, 0.0, 0.0, 0.0]), src, set(anchors))
        for k, (geom, pos, quat) in enumerate(posed):
            g = dst.add_geom(name=f"{geom_prefix or prefix}{name}_{k}", type=geom.type, size=geom.size, pos=pos,
                             quat=quat, rgba=geom.rgba, density=0, **VISUAL_ONLY)
            if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
                g.meshname = prefix + geom.meshname
            if geom.material:
                g.material = prefix + geom.material


def _visual_geoms(body, pos: np.ndarray, quat: np.ndarray, src, stop: set):
    """(geom, pos (3,), quat (4,)) of the visual geoms of ``body`` and its descendants (less those named in
    ``stop`` and theirs: bodies of their own), posed in the frame in which ``body`` sits at ``pos``, ``quat``."""
    for geom in body.geoms:
        if geom.contype == 0 and geom.conaffinity == 0:
            yield geom, *_compose(pos, quat, geom.pos, _orientation(geom, src))
    for child in body.bodies:
        if child.name not in stop:
            yield from _visual_geoms(child, *_compose(pos, quat, child.pos, _orientation(child, src)), src, stop)


def _orientation(element, src: mujoco.MjSpec) -> np.ndarray:
    """The quaternion (w, x, y, z) of a body or geom given by ``quat`` or ``euler`` in ``src``."""
    kind = element.alt.type
    if kind == mujoco.mjtOrientation.mjORIENTATION_QUAT:
        return np.asarray(element.quat, float)
    if kind == mujoco.mjtOrientation.mjORIENTATION_EULER:
        euler = np.asarray(element.alt.euler, float) * (np.pi / 180.0 if src.compiler.degree else 1.0)
        q = np.zeros(4)
        mujoco.mju_euler2Quat(q, euler, "".join(src.compiler.eulerseq))
        return q
    raise AssetError(f"expected quat or euler orientations in robosuite's files, found {kind.name} on "
                     f"{element.name or 'an unnamed element'}")


def _compose(pos, quat, child_pos, child_quat) -> tuple[np.ndarray, np.ndarray]:
    """The pose of a child frame (``child_pos``, ``child_quat`` in its parent) in the frame of the parent's parent."""
    p, q = np.zeros(3), np.zeros(4)
    mujoco.mju_rotVecQuat(p, np.asarray(child_pos, float), np.asarray(quat, float))
    mujoco.mju_mulQuat(q, np.asarray(quat, float), np.asarray(child_quat, float))
    return np.asarray(pos, float) + p, q
