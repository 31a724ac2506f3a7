"""The picture of one catalog class (``tablesim objects show``): the mesh from four sides, then its stable poses.

Row 1: the model from azimuths 0, 90, 180 and 270 degrees (20 degrees above), its model-frame axes drawn as
short red (x), green (y) and blue (z) bars at the model origin. Next rows: each stable pose ``T_rest_obj`` on
a grey floor, labelled with its probability. A class with ``collision: decomposed`` gets a last row: its convex
collision parts from the four sides, one hue each. Rendered with MuJoCo offscreen (the renderer tablesim uses).
"""

from __future__ import annotations

import colorsys

import cv2
import mujoco
import numpy as np

from tablesim.catalog import ObjectClass
from tablesim.geometry import mat_to_quat
from tablesim.scene import render_faces

TILE = 256
VIEWS = (0.0, 90.0, 180.0, 270.0)  # azimuths, degrees
ELEVATION = -20.0
POSES_PER_ROW = 4
AXIS_COLOURS = ((0.9, 0.1, 0.1, 1.0), (0.1, 0.8, 0.1, 1.0), (0.1, 0.3, 0.95, 1.0))


def _model(cls: ObjectClass, T_rest_obj: np.ndarray | None, parts: bool = False) -> mujoco.MjModel:
    """The class alone: at the origin with its axes drawn (``T_rest_obj`` None), or resting in a stable pose on a
    floor; its convex collision parts instead of its mesh with ``parts``."""
    d = float(cls.diameter)
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = spec.visual.global_.offheight = TILE
    spec.stat.extent = d
    spec.add_mesh(name="model", uservert=cls.visual_mesh[0].ravel(), userface=render_faces(cls).ravel())
    spec.worldbody.add_light(pos=[0, 0, 10 * d], dir=[0.3, 0.4, -1.0], diffuse=[0.6] * 3,
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    T = np.eye(4) if T_rest_obj is None else T_rest_obj
    body = spec.worldbody.add_body(name="object", pos=T[:3, 3], quat=mat_to_quat(T[:3, :3]))
    if not parts:
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="model",
                      rgba=[*colorsys.hsv_to_rgb(0.08, 0.55, 0.85), 1])
    for k, (vertices, faces) in enumerate(cls.collision_parts if parts else ()):
        spec.add_mesh(name=f"part{k}", uservert=vertices.ravel(), userface=faces.ravel())
        hue = (k * 0.618034) % 1.0  # golden-ratio steps: neighbouring parts differ
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"part{k}",
                      rgba=[*colorsys.hsv_to_rgb(hue, 0.6, 0.9), 1])
    if T_rest_obj is None:
        for axis, colour in enumerate(AXIS_COLOURS):
            end = np.zeros(3)
            end[axis] = 0.35 * d
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *end], size=[0.012 * d, 0, 0],
                          rgba=list(colour))
    else:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, -0.005 * d],
                                size=[0.9 * d, 0.9 * d, 0.005 * d], rgba=[0.6, 0.6, 0.6, 1.0])
    return spec.compile()


def _render(cls: ObjectClass, T_rest_obj: np.ndarray | None, views, parts: bool = False) -> list[np.ndarray]:
    """One (TILE, TILE, 3) image per (azimuth, elevation) in ``views``, looking at the object's origin."""
    model = _model(cls, T_rest_obj, parts)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = mujoco.MjvCamera()
    camera.distance, camera.lookat[:] = 2.0 * float(cls.diameter), data.body("object").xpos
    out = []
    with mujoco.Renderer(model, height=TILE, width=TILE) as renderer:
        for azimuth, elevation in views:
            camera.azimuth, camera.elevation = azimuth, elevation
            renderer.update_scene(data, camera)
            out.append(renderer.render())
    return out


def _label(image: np.ndarray, text: str) -> np.ndarray:
    image = np.ascontiguousarray(image)
    cv2.putText(image, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (235, 235, 235), 1, cv2.LINE_AA)
    return image


def render_class(cls: ObjectClass) -> np.ndarray:
    """(H, W, 3) uint8 RGB: four views of ``cls`` then its stable poses (``POSES_PER_ROW`` per row)."""
    size = np.asarray(cls.extents) * 1000
    views = _render(cls, None, [(a, ELEVATION) for a in VIEWS])
    tiles = [_label(views[0], f"{cls.name} {size[0]:.0f}x{size[1]:.0f}x{size[2]:.0f} mm")]
    tiles += [_label(v, f"azimuth {a:.0f}") for v, a in zip(views[1:], VIEWS[1:])]
    poses = [_label(_render(cls, T, [(45.0, -15.0)])[0], f"stable pose {i}: p = {p:.2f}")
             for i, (T, p) in enumerate(zip(cls.stable_poses, cls.stable_probs))]
    rows = [np.hstack(tiles)]
    blank = np.zeros_like(tiles[0])  # black, as the views' background
    for start in range(0, len(poses), POSES_PER_ROW):
        row = poses[start:start + POSES_PER_ROW]
        rows.append(np.hstack(row + [blank] * (POSES_PER_ROW - len(row))))
    if cls.collision == "decomposed":
        views = _render(cls, None, [(a, ELEVATION) for a in VIEWS], parts=True)
        rows.append(np.hstack([_label(views[0], f"collision: {len(cls.collision_parts)} convex parts"), *views[1:]]))
    return np.vstack(rows)
