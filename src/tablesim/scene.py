"""Compose tabletop scenes with ``mujoco.MjSpec``: base world + sampled objects, hues, lights, arm poses.

A scene is drawn from a ``Preset`` (``tablesim.presets``, ``scenes/presets/*.yaml``) and a
``numpy.random.Generator``:

1. choose the objects (classes, count), their unique hues (``tablesim.placement.sample_hues``) and the light;
2. lay them out on the furniture's ``workspace`` sites (``tablesim.placement``): ``spread`` (no overlaps, stable
   resting poses, uniform yaw; the thesis) or ``clutter`` (a tight cluster along the camera's line of sight,
   some dropped tilted, so they touch, lean and occlude; the boundary-detection paper's harsh cases);
3. compose and compile the model, put the arms in random joint poses clear of furniture and objects;
4. let physics settle (bounded time) and redraw the whole sample when an object fell off its board, left
   the camera's view, ended on the robot or did not come to rest;
5. with ``appearance: random_texture``, paint each object's texture (``tablesim.appearance``): the last draws.

Frames: world z up; ``T_world_obj`` maps model points (metres, model frame at the bounding-box centre)
into the world. Each object is one body with a free joint and one mesh geom at the body origin, so the
body pose is the model pose (MuJoCo re-centres mesh vertices but moves the geom frame to compensate).
That geom is drawn and segmented; with ``collision: hull`` it also collides (through MuJoCo's convex hull of the
mesh). A class with ``collision: decomposed`` (``tablesim.objects.collision``) gets one more mesh geom per convex
part instead (``add_object_geoms``): they collide, in ``COLLISION_GROUP`` with alpha 0, so neither the colour nor
the segmentation renders see them, while the drawn geom does not collide. Inertia comes from the drawn mesh when
it is watertight (exact, uniform density), else from the parts (an open scan: simulated as the parts' solid).
The head camera is the preset's ``CameraConfig`` (``tablesim.camera``), mounted as the MJCF camera it names.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from tablesim import appearance, lens, paths, randomize
from tablesim.catalog import Catalog, ObjectClass, load_catalog
from tablesim.errors import AssetError, LayoutError
from tablesim.geometry import (
    R_GL_CV,
    Camera,
    make_pose,
    mat_to_quat,
    project,
    quat_to_mat,
    rgb_to_hsv255,
    rot_z,
    transform,
)
from tablesim.kinematics import ARM_JOINTS
from tablesim.placement import (
    Surface,
    layout_clutter,
    layout_spread,
    place_clear_of,
    sample_colours,
    sample_hues,
)
from tablesim.presets import SURFACE_SITES, Preset, load_preset
from tablesim.render import set_camera
from tablesim.robots import apply_robot
from tablesim.seeding import sample_rng, stream

ROBOT_ROOT = "robot"
GRIPPERS = ("left_gripper", "right_gripper")

#: Saturation (0..255) above which a background colour counts as having a hue at all (greys, whites and
#: blacks do not).
BACKGROUND_MIN_SATURATION = 40.0

#: Object contact: sliding, torsional and rolling friction (condim 6 so spheres and cylinders stop rolling).
OBJECT_FRICTION = (0.9, 0.005, 0.0005)
REST_LIN_VEL = 0.005  # m/s: an object slower than this (and REST_ANG_VEL) is at rest
REST_ANG_VEL = 0.05  # rad/s
SHADOW_CLIP = 3.0  # x extent: the key light's shadow map covers the floor in view too (no acne there)
ARM_CAMERA_CLEARANCE = 0.6  # m: no arm part in the camera's view closer than this
HEAD_PAN = "head_pan"  # the robot's head joint and its position actuator


def scene_path(scene: str) -> Path:
    path = paths.scenes_dir() / f"{scene}.xml"
    if not path.is_file():
        raise AssetError(f"expected the base scene file {path}, found none")
    return path


def base_spec(scene: str, robot: str = "baxter") -> mujoco.MjSpec:
    """A fresh ``MjSpec`` of the base scene ``scene`` with ``robot`` (``tablesim.robots``) in it."""
    spec = mujoco.MjSpec.from_file(str(scene_path(scene)))
    apply_robot(spec, robot)
    return spec


@functools.lru_cache(maxsize=8)
def base_model(scene: str, robot: str = "baxter") -> mujoco.MjModel:
    """The compiled base scene with ``robot`` and no objects (cached; treat it as read-only)."""
    if robot == "baxter":  # the scene file as it is
        return mujoco.MjModel.from_xml_path(str(scene_path(scene)))
    try:
        return base_spec(scene, robot).compile()
    except ValueError as exc:
        raise AssetError(f"could not compile scene {scene!r} with robot {robot!r}: {exc}") from exc


@functools.lru_cache(maxsize=8)
def _base_info(path: str, mount: str) -> tuple[tuple[Surface, ...], np.ndarray]:
    """Surfaces of a base scene and the position (world, m) of its camera named ``mount``."""
    try:
        model = mujoco.MjModel.from_xml_path(path)
    except ValueError as exc:
        raise AssetError(f"could not load scene file {path}: {exc}") from exc
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    surfaces = []
    for name in SURFACE_SITES[Path(path).stem]:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        if sid < 0:
            raise AssetError(f"scene file {path}: expected a site named {name!r}, found none")
        R = data.site_xmat[sid].reshape(3, 3)
        surfaces.append(
            Surface(name, data.site_xpos[sid].copy(), R[:2, :2].copy(), model.site_size[sid, :2].copy())
        )
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, mount)
    if cid < 0:
        raise AssetError(f"scene file {path}: expected a camera named {mount!r}, found none")
    return tuple(surfaces), data.cam_xpos[cid].copy()



def background_hues(model: mujoco.MjModel, exclude_geoms=()) -> np.ndarray:
    """Hues (degrees) of the saturated colours of geoms and materials not in ``exclude_geoms``."""
    keep = np.ones(model.ngeom, bool)
    keep[list(exclude_geoms)] = False
    colours = [model.geom_rgba[keep, :3]]
    if model.nmat:
        colours.append(model.mat_rgba[:, :3])
    return np.unique(np.round(saturated_hues(np.concatenate(colours)), 3))


def saturated_hues(rgb: np.ndarray) -> np.ndarray:
    """Hues (degrees) of the (n, 3) rgb colours in [0, 1] saturated enough to count as background
    (``BACKGROUND_MIN_SATURATION``)."""
    if len(rgb) == 0:
        return np.zeros(0)
    hsv = rgb_to_hsv255(np.asarray(rgb))
    return hsv[hsv[:, 1] >= BACKGROUND_MIN_SATURATION, 0]


# --------------------------------------------------------------------------------------------- scenes


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object instance of a composed scene (ids index the compiled ``MjModel``)."""

    instance_id: int
    cls: ObjectClass
    name: str
    rgba: tuple[float, float, float, float]
    hue: float
    surface: int
    body_id: int
    geom_id: int
    qpos_adr: int
    dof_adr: int
    appearance: str = "hue"  # how it looks: hue, texture (its own) or random_texture (tablesim.appearance)
    collision_geoms: tuple[int, ...] = ()  # the geoms that collide: (geom_id,) or the convex parts'


class Scene:
    """A compiled scene: ``model``, ``data``, its objects, camera and board surfaces.

    ``timings`` holds the seconds spent composing (incl. compile and arm sampling) and settling.
    """

    def __init__(self, model, data, objects, preset: Preset, surfaces):
        self.model, self.data = model, data
        self.objects: tuple[SceneObject, ...] = tuple(objects)
        self.preset = preset
        self.surfaces: tuple[Surface, ...] = tuple(surfaces)
        self.intrinsics = preset.intrinsics()  # the image as saved (with the lens's distortion, if any)
        self.render_intrinsics = lens.ideal_camera(self.intrinsics)  # the pinhole MuJoCo draws (tablesim.lens)
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, preset.camera.mount)
        root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_ROOT)
        if root < 0:
            raise AssetError(f"expected a robot root body named {ROBOT_ROOT!r} in the scene, found none")
        self.robot_geoms = np.flatnonzero(model.body_rootid[model.geom_bodyid] == root)
        self.object_geoms = np.array([o.geom_id for o in self.objects], dtype=int)
        names = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or ""
            for b in model.geom_bodyid[self.robot_geoms]
        ]
        self.arm_geoms = self.robot_geoms[[n.startswith(("left_", "right_")) for n in names]]
        self.timings: dict[str, float] = {}
        self.randomized: randomize.Randomized | None = None  # what the preset's randomize block drew
        self.view = randomize.CameraView()  # where the camera looks now (set_view)
        self.distractor_bodies: tuple[int, ...] = ()  # unlabelled extras (randomize.distractors), never annotated
        self.object_textures: tuple[randomize.Texture, ...] = ()  # per object, appearance: random_texture
        cam = self.camera_id
        self._mount = (quat_to_mat(model.cam_quat[cam].copy()), model.cam_pos[cam].copy())

    def camera(self) -> Camera:
        """The head camera at the current state: intrinsics, ``T_world_cam`` (OpenCV frame), sensor range."""
        R = self.data.cam_xmat[self.camera_id].reshape(3, 3) @ R_GL_CV
        c = self.preset.camera
        return Camera(self.intrinsics, make_pose(R, self.data.cam_xpos[self.camera_id]), c.near, c.far)

    def set_view(self, view: randomize.CameraView, forward: bool = True) -> None:
        """Look from ``view``: the camera's tilt, roll and shift on its mount (model arrays) and the head pan
        (``head_pan`` joint position and its actuator's target); ``forward`` updates the kinematics."""
        R, pos = randomize.view_pose(*self._mount, view)
        self.model.cam_quat[self.camera_id] = mat_to_quat(R)
        self.model.cam_pos[self.camera_id] = pos
        if view.focal != self.view.focal:
            self._set_focal(view.focal)
        self.view = view
        if view.pan or forward:
            _pan_head(self, self.data.qpos, force=forward)
        if forward:
            mujoco.mj_forward(self.model, self.data)

    def _set_focal(self, factor: float) -> None:
        """Scale the preset's focal lengths by ``factor`` (a pinhole camera: the preset refuses a focal draw with
        lens distortion): the image's intrinsics and the model's camera, as ``render.set_camera`` made it (the
        field of view of a centred camera, else MuJoCo's intrinsic focal lengths in pixels)."""
        base = self.preset.intrinsics()
        intr = replace(base, fx=base.fx * factor, fy=base.fy * factor)
        self.intrinsics = self.render_intrinsics = intr
        if base.is_centred:
            self.model.cam_fovy[self.camera_id] = float(np.degrees(intr.fovy))
        else:
            self.model.cam_intrinsic[self.camera_id, :2] = (intr.fx, intr.fy)

    def T_world_obj(self, obj: SceneObject) -> np.ndarray:
        return make_pose(self.data.xmat[obj.body_id].reshape(3, 3), self.data.xpos[obj.body_id])

    def object_speeds(self) -> np.ndarray:
        """(n, 2) linear (m/s) and angular (rad/s) speed of each object."""
        v = np.array([self.data.qvel[o.dof_adr : o.dof_adr + 6] for o in self.objects]).reshape(-1, 6)
        return np.column_stack([np.linalg.norm(v[:, :3], axis=1), np.linalg.norm(v[:, 3:], axis=1)])

    def at_rest(self) -> bool:
        s = self.object_speeds()
        return bool(np.all(s[:, 0] < REST_LIN_VEL) and np.all(s[:, 1] < REST_ANG_VEL))

    def settle(self, max_time: float, chunk: float = 0.1) -> bool:
        """Step physics until every object is at rest twice in a row or ``max_time`` s pass; True if at rest."""
        steps = max(1, round(chunk / self.model.opt.timestep))
        calm = 0
        while self.data.time < max_time and calm < 2:
            mujoco.mj_step(self.model, self.data, nstep=steps)
            calm = calm + 1 if self.at_rest() else 0
        return calm >= 2

    def robot_contacts(self, others: np.ndarray) -> int:
        """Number of active contacts between a robot geom and a geom in ``others``."""
        robot = np.isin(np.arange(self.model.ngeom), self.robot_geoms)
        other = np.isin(np.arange(self.model.ngeom), others)
        n = 0
        for con in self.data.contact[: self.data.ncon]:
            g1, g2 = con.geom
            n += int((robot[g1] and other[g2]) or (robot[g2] and other[g1]))
        return n

    def problems(self) -> list[str]:
        """Why this settled scene is not a valid sample (empty when it is)."""
        out = []
        cam = self.camera()
        K, T_cam_world = cam.K, cam.T_cam_world
        W, H = self.intrinsics.width, self.intrinsics.height
        for o in self.objects:
            T = self.T_world_obj(o)
            if T[2, 3] < self.surfaces[o.surface].centre[2]:
                out.append(f"{o.name} fell off its board")
                continue
            p = transform(T_cam_world, T[None, :3, 3])
            in_range = cam.near < p[0, 2] < cam.far
            u, v = project(K, p)[0] if in_range else (-1.0, -1.0)
            if in_range and self.intrinsics.dist:
                in_range = bool(lens.in_view(self.intrinsics, p)[0])
                u, v = lens.project(self.intrinsics, p)[0]
            if not (in_range and 0 <= u <= W - 1 and 0 <= v <= H - 1):
                out.append(f"{o.name} is out of the camera's view")
        if self.robot_contacts(np.arange(self.model.ngeom)):
            out.append("the robot touches an object, the furniture or itself")
        return out


def _choose_classes(preset: Preset, catalog: Catalog, rng: np.random.Generator) -> list[ObjectClass]:
    pool = [catalog.get(name) for name in preset.classes]
    n_max = preset.num_objects if preset.repeats else min(preset.num_objects, len(pool))
    n = n_max if preset.exact else int(rng.integers(1, n_max + 1))
    idx = rng.choice(len(pool), size=n, replace=preset.repeats)
    return [pool[i] for i in idx]


def _light_params(rng: np.random.Generator) -> dict:
    """Key light direction (elevation 50–85 deg, any azimuth; lower ones alias in the shadow map) and intensities."""
    az, el = rng.uniform(-math.pi, math.pi), rng.uniform(math.radians(50), math.radians(85))
    direction = -np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return {"dir": direction, "key": rng.uniform(0.45, 0.85), "fill": rng.uniform(0.1, 0.35)}


def render_faces(cls: ObjectClass) -> np.ndarray:
    """(m, 3) faces MuJoCo draws for a class (of its ``visual_mesh``): its own, and for an open (non-watertight)
    mesh also each face turned over, so its inside is drawn (MuJoCo culls back faces) and a view into an open cup
    sees the cup."""
    faces = cls.visual_mesh[1]
    return faces if cls.visual_watertight else np.vstack([faces, faces[:, ::-1]])


#: Geom group of the convex collision parts: MuJoCo's renderer draws groups 0-2 only (``MjvOption.geomgroup``).
COLLISION_GROUP = 3
OBJECT_DENSITY = 400.0  # kg/m^3


def add_class_meshes(spec: mujoco.MjSpec, cls: ObjectClass, texcoords: dict | None = None) -> None:
    """The mesh assets of a class: ``mesh_{name}`` (drawn; with the ``add_mesh`` keywords ``texcoords`` of its
    texture coordinates, ``_texcoords``) and ``mesh_{name}_part{k:02d}`` per convex part."""
    spec.add_mesh(
        name=f"mesh_{cls.name}",
        uservert=cls.visual_mesh[0].ravel(),
        userface=render_faces(cls).ravel(),
        inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT  # hollow shapes: the default overweighs them
        if cls.visual_watertight else mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,  # an open scan: a shell of mass
        **(texcoords or {}),
    )
    for k, (vertices, faces) in enumerate(cls.collision_parts):
        spec.add_mesh(name=f"mesh_{cls.name}_part{k:02d}", uservert=vertices.ravel(), userface=faces.ravel())


def add_object_geoms(body, name: str, cls: ObjectClass, rgba, material: str | None = None) -> None:
    """The geoms of one object on its ``body``: the drawn mesh geom ``name`` first (colour ``rgba``, and its
    ``material`` if any: ``_look``), then, for a decomposed class, one collision geom ``{name}_part{k:02d}`` per
    part (see the module docstring)."""
    look = {"rgba": list(rgba), **({"material": material} if material else {})}
    decomposed = cls.collision == "decomposed"
    mass_in_parts = decomposed and not cls.visual_watertight
    drawn = dict(contype=0, conaffinity=0) if decomposed else {}
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"mesh_{cls.name}", **look,
                  condim=6, friction=list(OBJECT_FRICTION), density=0.0 if mass_in_parts else OBJECT_DENSITY,
                  group=2, **drawn)
    for k in range(len(cls.collision_parts) if decomposed else 0):
        body.add_geom(name=f"{name}_part{k:02d}", type=mujoco.mjtGeom.mjGEOM_MESH,
                      meshname=f"mesh_{cls.name}_part{k:02d}", rgba=[0.0, 0.0, 0.0, 0.0], condim=6,
                      friction=list(OBJECT_FRICTION), density=OBJECT_DENSITY if mass_in_parts else 0.0,
                      group=COLLISION_GROUP)


def compose(preset: Preset, placements, colours, lights: dict | None, catalog: Catalog,
            randomized: randomize.Randomized | None = None, extras=()) -> mujoco.MjModel:
    """Compile the base scene plus one free body and mesh geom per placement (named ``obj_01`` ...).

    The meshes of all the preset's classes are added (sorted by name), used or not, so every model of a
    preset has the same assets and one render context serves them all."""
    spec = base_spec(preset.scene, preset.robot)
    intr = lens.ideal_camera(preset.intrinsics())  # a distorted camera is drawn as a pinhole, then remapped
    cam = spec.camera(preset.camera.mount)
    if cam is None:
        raise AssetError(f"scene {preset.scene!r}: expected a camera named {preset.camera.mount!r}, found none")
    set_camera(cam, intr)
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, intr.width)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, intr.height)
    spec.visual.quality.shadowsize = preset.shadow_size()
    if lights is not None:
        _apply_lights(spec, lights)
    if randomized is not None:
        randomize.apply(spec, randomized)
    looks = {}  # class name -> material of its own texture (appearance: texture)
    for cls in (catalog.get(name) for name in sorted(set(preset.classes))):
        add_class_meshes(spec, cls, _texcoords(cls, preset.appearance))
        if appearance.look_of(cls, preset.appearance) == "texture":
            looks[cls.name] = appearance.add_class_texture(spec, cls)
    finish = _object_finish(preset)
    for i in range(1, preset.num_objects + 1 if finish else 1):  # always all of them: one asset set per preset
        spec.add_material(name=randomize.object_material(i), rgba=[1.0, 1.0, 1.0, 1.0])
    for i, (p, rgba) in enumerate(zip(placements, colours), start=1):
        body = spec.worldbody.add_body(
            name=f"obj_{i:02d}", pos=p.T_world_obj[:3, 3], quat=mat_to_quat(p.T_world_obj[:3, :3])
        )
        body.add_freejoint(name=f"obj_{i:02d}_free")
        add_object_geoms(body, f"obj_{i:02d}_{p.cls.name}", p.cls,
                         **_look(spec, preset.appearance, i, looks.get(p.cls.name), rgba, finish))
    for k, (d, T) in enumerate(extras, start=1):
        _add_distractor(spec, k, d, T)
    try:
        return spec.compile()
    except ValueError as exc:
        raise AssetError(
            f"could not compile scene {preset.scene!r} with {len(placements)} objects: {exc}"
        ) from exc


def _object_finish(preset: Preset) -> bool:
    """Whether the preset's objects get a drawn material finish (``randomize.materials.object_specular`` /
    ``object_shininess``)."""
    r = preset.randomize
    return r is not None and r.materials is not None and r.materials.object_finish


def _texcoords(cls: ObjectClass, mode: str) -> dict:
    """``add_mesh`` keywords of a class's texture coordinates under the appearance ``mode`` (none in hue mode);
    an open mesh's turned-over faces (``render_faces``) take their face's UVs in their corner order."""
    uv = appearance.mesh_uv(cls, mode)
    if uv is None:
        return {}
    if not cls.visual_watertight:  # as render_faces turns them over
        uv = np.concatenate([uv, uv[:, ::-1]])
    return {"usertexcoord": uv.ravel(), "userfacetexcoord": np.arange(uv.shape[0] * 3)}


def _look(spec: mujoco.MjSpec, mode: str, instance: int, own: str | None, rgba, finish: bool = False) -> dict:
    """``add_object_geoms`` keywords (``rgba``, ``material``) of object ``instance``'s look: its class's material
    (``own``, texture mode) or a random texture slot of its own (random_texture), in white; else its hue colour
    ``rgba``, with its drawn material finish (``finish``: specular/shininess, ``_object_finish``) whose rgba the
    geom's overrides."""
    if mode == "random_texture":
        own = appearance.add_instance_slot(spec, instance)
    if own is not None:
        return {"rgba": appearance.WHITE, "material": own}
    return {"rgba": rgba, "material": randomize.object_material(instance) if finish else None}


#: MuJoCo geom types of the distractor shapes (``tablesim.randomize.DISTRACTOR_SHAPES``).
_DISTRACTOR_GEOMS = {"box": mujoco.mjtGeom.mjGEOM_BOX, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
                     "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
                     "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID}


def _add_distractor(spec: mujoco.MjSpec, k: int, d: randomize.Distractor, T_world: np.ndarray) -> None:
    """One unlabelled free body ``distractor_{k:02d}`` with one primitive geom at ``T_world``."""
    body = spec.worldbody.add_body(name=f"distractor_{k:02d}", pos=T_world[:3, 3], quat=mat_to_quat(T_world[:3, :3]))
    body.add_freejoint(name=f"distractor_{k:02d}_free")
    body.add_geom(name=f"distractor_{k:02d}_{d.shape}", type=_DISTRACTOR_GEOMS[d.shape], size=list(d.size),
                  rgba=[*d.rgb, 1.0], condim=6, friction=list(OBJECT_FRICTION), density=400.0, group=2)


def _distractor_poses(distractors, surfaces, placements, rng) -> list:
    """(distractor, T_world (4, 4)) for each drawn distractor that finds room on a board (``place_clear_of``),
    resting on its lowest point with a random yaw."""
    spots = place_clear_of([d.radius for d in distractors], surfaces, rng, placements, gap=0.01)
    out = []
    for d, spot in zip(distractors, spots):
        if spot is None:
            continue
        k, xy = spot
        half_height = d.size[2] if d.shape in ("box", "ellipsoid") else (d.size[0] if d.shape == "sphere" else
                                                                         d.size[1] + (d.shape == "capsule") * d.size[0])
        T = make_pose(rot_z(rng.uniform(-math.pi, math.pi)), [*xy, surfaces[k].centre[2] + half_height + 0.002])
        out.append((d, T))
    return out


def _apply_lights(spec: mujoco.MjSpec, lights: dict) -> None:
    key, fill = spec.light("key_light"), spec.light("fill_light")
    if key is not None:
        # aim the (directional) key light's shadow map at the scene centre, or shadows alias off-centre
        key.pos = np.asarray(spec.stat.center) - 3.0 * lights["dir"]
        spec.visual.map.shadowclip = max(spec.visual.map.shadowclip, SHADOW_CLIP)
        key.dir = lights["dir"]
        key.diffuse = [lights["key"]] * 3
    if fill is not None:
        fill.diffuse = [lights["fill"]] * 3


def arm_ranges(model) -> list[tuple[int, int, float, float]]:
    """(qpos address, actuator id, low, high) for every arm joint and gripper finger actuator."""
    out = []
    for name in ARM_JOINTS:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        if j < 0 or a < 0:
            raise AssetError(f"expected arm joint and actuator {name!r} in the robot model, found none")
        lo, hi = model.jnt_range[j]
        out.append((int(model.jnt_qposadr[j]), a, float(lo), float(hi)))
    return out


def pose_arms(scene: Scene, rng: np.random.Generator | None, tries: int = 200) -> None:
    """Put the arms in random joint poses (within 90 % of each range) clear of furniture and objects, and
    hold them there with the position actuators. With ``rng=None`` the ``home`` keyframe is used. With
    probability ``preset.arm_in_view`` one arm instead reaches over the board (``reach_over_board``), so arms
    also appear in front of the objects, as background a segmenter must learn to ignore."""
    m, d = scene.model, scene.data
    reach = rng is not None and rng.uniform() < scene.preset.arm_in_view
    scratch = mujoco.MjData(m) if reach else None
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(m, d, key)
    base_qpos = d.qpos.copy()
    _place_objects_qpos(scene, base_qpos)
    _pan_head(scene, base_qpos)
    ranges = arm_ranges(m)
    everything = np.arange(m.ngeom)  # arms must not touch furniture, objects, the torso or each other
    for attempt in range(tries if rng is not None else 1):
        d.qpos[:] = base_qpos
        for adr, _act, lo, hi in ranges:
            if rng is not None:
                mid, half = (lo + hi) / 2, 0.45 * (hi - lo)
                d.qpos[adr] = rng.uniform(mid - half, mid + half)
        if reach and attempt < tries // 2 and not reach_over_board(scene, rng, scratch):
            continue  # an unreachable point: try another; after half the tries, plain random poses only
        for adr, act, _, _ in ranges:
            d.ctrl[act] = d.qpos[adr]
        mujoco.mj_forward(m, d)
        if scene.robot_contacts(everything) == 0 and not arms_block_camera(scene):
            return
    raise LayoutError(f"could not find arm poses clear of the scene in {tries} tries")


def _pan_head(scene: Scene, qpos: np.ndarray, force: bool = False) -> None:
    """Turn the head to the view's pan (``scene.view.pan``, rad) in ``qpos`` and hold it there (a pan of 0
    leaves the head as it is unless ``force``)."""
    pan = scene.view.pan
    if pan == 0.0 and not force:
        return
    j = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_JOINT, HEAD_PAN)
    a = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_ACTUATOR, HEAD_PAN)
    if j < 0 or a < 0:
        raise AssetError(f"a camera pan needs the robot's {HEAD_PAN!r} joint and actuator, found none")
    qpos[scene.model.jnt_qposadr[j]] = pan
    scene.data.ctrl[a] = pan


def reach_over_board(scene: Scene, rng: np.random.Generator, scratch, tolerance: float = 0.02) -> bool:
    """Move one arm (in ``scene.data.qpos``) so its grip site hangs 12–35 cm above a random point of a board,
    pointing down with a random yaw, by damped least squares IK from its current joints; False if the IK
    misses by more than ``tolerance`` m (unreachable point)."""
    from tablesim.kinematics import DOWN, arm_index, dls_ik, forward

    arm = arm_index(scene.model, "left" if rng.uniform() < 0.5 else "right")
    s = scene.surfaces[int(rng.integers(len(scene.surfaces)))]
    target = np.array([*s.to_world(rng.uniform(-0.8 * s.half, 0.8 * s.half)), s.centre[2] + rng.uniform(0.12, 0.35)])
    R = rot_z(rng.uniform(-math.pi, math.pi)) @ DOWN
    scratch.qpos[:] = scene.data.qpos
    q = dls_ik(scene.model, scratch, arm, scene.data.qpos[arm.qpos].copy(), target, R, iters=80)
    if np.linalg.norm(forward(scene.model, scratch, arm, q)[0] - target) > tolerance:
        return False
    scene.data.qpos[arm.qpos] = q
    return True


def arms_block_camera(scene: Scene, clearance: float = ARM_CAMERA_CLEARANCE, border: float = 0.1) -> bool:
    """True when the centre of an arm geom closer than ``clearance`` metres to the camera projects inside
    the image less a ``border`` fraction on each side: an arm right in front of the head hides much of the
    table. Shoulders at the image's edge and arms farther away stay, as background the thesis wants."""
    cam = scene.camera()
    p = transform(cam.T_cam_world, scene.data.geom_xpos[scene.arm_geoms])
    near = (p[:, 2] > 0.02) & (p[:, 2] < clearance)
    if not near.any():
        return False
    uv = project(cam.K, p[near]) if not cam.intrinsics.dist else lens.project(cam.intrinsics, p[near])
    W, H = scene.intrinsics.width, scene.intrinsics.height
    inside = (lens.in_view(cam.intrinsics, p[near]) if cam.intrinsics.dist else True) & (
        (uv[:, 0] > border * W)
        & (uv[:, 0] < (1 - border) * W)
        & (uv[:, 1] > border * H)
        & (uv[:, 1] < (1 - border) * H)
    )
    return bool(inside.any())


def _place_objects_qpos(scene: Scene, qpos: np.ndarray) -> None:
    """Write the objects' (and distractors') spawn poses (body poses of the compiled model) into ``qpos``."""
    m = scene.model
    bodies = [o.body_id for o in scene.objects] + list(scene.distractor_bodies)
    for b in bodies:
        adr = m.jnt_qposadr[m.body_jntadr[b]]
        qpos[adr : adr + 3] = m.body_pos[b]
        qpos[adr + 3 : adr + 7] = m.body_quat[b]


def _scene_objects(model, placements, colours, hues, mode: str = "hue") -> list[SceneObject]:
    objs = []
    for i, (p, rgba, hue) in enumerate(zip(placements, colours, hues), start=1):
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj_{i:02d}")
        j = model.body_jntadr[b]
        objs.append(
            SceneObject(
                i,
                p.cls,
                f"obj_{i:02d}_{p.cls.name}",
                tuple(float(x) for x in rgba),
                float(hue),
                p.surface,
                b,
                int(model.body_geomadr[b]),
                int(model.jnt_qposadr[j]),
                int(model.jnt_dofadr[j]),
                appearance.look_of(p.cls, mode),
                _collision_geoms(model, b),
            )
        )
    return objs


def _collision_geoms(model, body: int) -> tuple[int, ...]:
    """The ids of the geoms of ``body`` that collide."""
    geoms = range(model.body_geomadr[body], model.body_geomadr[body] + model.body_geomnum[body])
    return tuple(int(g) for g in geoms if model.geom_contype[g] or model.geom_conaffinity[g])


def draw_scene(preset: Preset, rng: np.random.Generator, catalog: Catalog | None = None) -> Scene:
    """One attempt: choose, lay out, compose, pose the arms. Not settled yet."""
    catalog = catalog or load_catalog(preset.catalog)
    surfaces, cam_pos = _base_info(str(scene_path(preset.scene)), preset.camera.mount)
    classes = _choose_classes(preset, catalog, rng)
    if preset.layout == "spread":
        placements = layout_spread(classes, surfaces, rng, preset.min_gap, preset.upright)
    else:
        placements = layout_clutter(
            classes, surfaces, rng, cam_pos, preset.cluster_radius, preset.tilted_fraction, preset.upright
        )
    lights = _light_params(rng) if preset.random_lights else None
    bg = _background_hues_of(preset.scene, preset.robot)
    randomized = None
    if preset.randomize is not None:  # drawn only when asked: presets without it keep their streams and bytes
        randomized = randomize.draw(preset.randomize, rng, np.mean([s.centre for s in surfaces], axis=0))
        bg = np.concatenate([bg, saturated_hues(randomized.colours())])
    hues = sample_hues(len(placements), bg, rng)
    colours = sample_colours(hues, rng)
    extras = _distractor_poses(randomized.distractors, surfaces, placements, rng) if randomized else []
    model = compose(preset, placements, colours, lights, catalog, randomized, extras)
    data = mujoco.MjData(model)
    scene = Scene(model, data, _scene_objects(model, placements, colours, hues, preset.appearance), preset, surfaces)
    scene.randomized = randomized
    scene.distractor_bodies = tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"distractor_{k:02d}")
                                    for k in range(1, len(extras) + 1))
    if randomized is not None:
        scene.set_view(randomized.view, forward=False)
    pose_arms(scene, rng if preset.random_arms else None)
    if _object_finish(preset):  # the last draw of all, so presets without it keep every earlier draw
        finish = randomize.draw_object_finish(preset.randomize.materials, rng, len(placements))
        randomize.apply_object_finish(model, finish)
        scene.randomized = replace(randomized, object_finish=finish)
    return scene


@functools.lru_cache(maxsize=8)
def _background_hues_of(scene: str, robot: str = "baxter") -> np.ndarray:
    return background_hues(base_model(scene, robot))


def sample_scene(preset: Preset | str, rng: np.random.Generator, catalog: Catalog | None = None) -> Scene:
    """A settled, valid scene drawn from ``preset`` with ``rng``; redraws until valid (``preset.max_redraws``)."""
    preset = load_preset(preset) if isinstance(preset, str) else preset
    reasons: list[str] = []
    t_compose = t_settle = 0.0
    for _ in range(preset.max_redraws):
        t0 = time.perf_counter()
        try:
            scene = draw_scene(preset, rng, catalog)
        except LayoutError as exc:  # this draw's layout or arm poses found no room: draw again
            reasons = [str(exc)]
            t_compose += time.perf_counter() - t0
            continue
        t1 = time.perf_counter()
        rested = scene.settle(preset.settle_time)
        t_compose, t_settle = t_compose + t1 - t0, t_settle + time.perf_counter() - t1
        reasons = scene.problems() + ([] if rested else ["objects did not come to rest"])
        if not reasons:
            scene.timings = {"compose": t_compose, "settle": t_settle}
            if preset.appearance == "random_texture":  # the stream's last draws, after the valid draw: every
                # earlier one (and so the scene) is that of hue mode, redraws included
                ids = [o.instance_id for o in scene.objects]
                scene.object_textures = tuple(appearance.paint_random_textures(scene.model, ids, rng))
            return scene
    raise LayoutError(
        f"could not draw a valid {preset.name!r} scene in {preset.max_redraws} draws; last: {'; '.join(reasons)}"
    )


#: Camera draws per view before a view whose objects leave the image (or arms block it) is an error.
VIEW_TRIES = 50


def sample_view(preset: Preset, seed: int, index: int, cache: dict | None = None) -> Scene:
    """Sample ``index`` of a run seeded with ``seed``. One view per layout (``preset.views`` = 1): the scene
    of ``sample_rng(seed, index)``. With N views, samples ``N g .. N g + N - 1`` show the settled layout of
    ``sample_rng(seed, g)``: view 0 from the layout's own camera draw, view ``v`` > 0 from a camera drawn in the
    ``randomize.camera`` ranges with ``stream(seed, index, purpose="camera_view")`` (redrawn until every object
    is in the image and no arm blocks it). ``cache`` (a dict kept by the caller) holds the last settled layout,
    so N views cost one settle; the bytes are the same with or without it."""
    if preset.views == 1:
        return sample_scene(preset, sample_rng(seed, index))
    group, v = divmod(index, preset.views)
    cache = {} if cache is None else cache
    key = (seed, group, preset)
    if cache.get("key") != key:
        scene = sample_scene(preset, sample_rng(seed, group))
        d = scene.data
        cache.update(key=key, scene=scene, state=(d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(), d.time))
    scene, (qpos, qvel, act, ctrl, t) = cache["scene"], cache["state"]
    d = scene.data
    d.qpos[:], d.qvel[:], d.act[:], d.ctrl[:], d.time = qpos, qvel, act, ctrl, t
    if v == 0:
        scene.set_view(scene.randomized.view)
        return scene
    rng = stream(seed, index, purpose="camera_view")
    for _ in range(VIEW_TRIES):
        scene.set_view(randomize.draw_view(preset.randomize.camera, rng))
        if not scene.problems() and not arms_block_camera(scene):
            return scene
    raise LayoutError(f"could not draw view {v} of layout {group} with every object in the image in {VIEW_TRIES} "
                      "camera draws; narrow the randomize.camera ranges")
