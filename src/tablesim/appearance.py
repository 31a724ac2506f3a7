"""How objects look: a preset's ``appearance: hue | texture | random_texture`` turned into MuJoCo textures.

- ``hue`` (the default, the thesis): one unique hue per object (``tablesim.placement.sample_hues``), S and V in
  [120, 180] of 255, no texture. The ``color`` segmenter and ``tablesim check``'s hue test assume it.
- ``texture``: each object in its own texture (``ObjectClass.texture`` and ``face_uv``, kept by
  ``tablesim objects add``): one MuJoCo 2D texture and material per class, the class mesh with the stored UVs.
  A class without a texture (every built-in one) falls back to its hue, recorded per object (``"hue"``).
- ``random_texture``: each object gets a procedural texture of its own per sample (checker, gradient or noise in
  two random colours, ``tablesim.randomize.draw_object_texture``), drawn from the sample's scene stream after
  every other draw (layout, hues, lights, randomization, arm poses, the redraws of invalid layouts:
  ``tablesim.scene.sample_scene`` paints them last), so the scene of a seed is the same in every mode and only
  the look differs. The UVs are a box projection of the model (``box_uv``: each face in the two
  coordinates, metres, across its normal's largest axis), scaled by the material's ``texrepeat``; each instance
  has its own texture and material slot (``dynamic_obj_NN``, ``objmat_NN``), written into the compiled model
  (``paint_random_textures``); the renderer uploads a dynamic texture's pixels anew for each model, so one render
  context serves a whole random_texture dataset.

The hues are drawn in every mode (the streams stay those of hue mode) and recorded; in the other modes they are
not what the image shows, and the records say which appearance each object has. Appearance changes no geometry:
the meshes keep their vertices and faces (UVs are per face corner), so masks and depth are those of hue mode.

MuJoCo's texture coordinates count v from the first row of the texture data (row 0 of the image, its top), so
the stored OBJ-convention UVs (v up) enter as ``1 - v``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tablesim.catalog import ObjectClass
from tablesim.presets import APPEARANCES
from tablesim.randomize import draw_object_texture, texture_pixels
from tablesim.render import DYNAMIC_TEXTURE_PREFIX

OBJECT_TEXTURE_PX = 64  # side of a random object texture
WHITE = (1.0, 1.0, 1.0, 1.0)  # the rgba of a textured geom: the texture's colours as they are

__all__ = ["APPEARANCES", "OBJECT_TEXTURE_PX", "box_uv", "look_of", "mesh_uv", "paint_random_textures"]


def look_of(cls: ObjectClass, appearance: str) -> str:
    """The appearance an object of ``cls`` gets under a preset's ``appearance``: ``texture`` falls back to ``hue``
    for a class without a texture of its own, or whose drawn mesh was simplified at import (``cls.visual``: the
    simplification keeps no texture coordinates)."""
    if appearance == "texture" and (cls.texture is None or cls.visual is not None):
        return "hue"
    return appearance


def box_uv(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3, 2) UVs (metres) by box projection: each face's corners in the two model coordinates across the
    largest axis of its normal (``vertices`` (n, 3) m, ``faces`` (m, 3))."""
    tri = np.asarray(vertices, np.float64)[np.asarray(faces)]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    axis = np.argmax(np.abs(normal), axis=1)
    other = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # (m, 2) the two axes kept
    return np.take_along_axis(tri, np.repeat(other[:, None, :], 3, axis=1), axis=2)


def mesh_uv(cls: ObjectClass, appearance: str) -> np.ndarray | None:
    """(m, 3, 2) MuJoCo texture coordinates of the corners of the faces drawn (``cls.visual_mesh``) under
    ``appearance``, or None (no UVs)."""
    look = look_of(cls, appearance)
    if look == "texture":
        uv = np.array(cls.face_uv, np.float64)
        uv[..., 1] = 1.0 - uv[..., 1]
        return uv
    if look == "random_texture":
        return box_uv(*cls.visual_mesh)
    return None


def add_class_texture(spec: mujoco.MjSpec, cls: ObjectClass) -> str:
    """Add ``cls``'s own texture and a material showing it; returns the material's name."""
    image = cls.texture_image
    name = f"tex_{cls.name}"
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=image.shape[1],
                           height=image.shape[0], nchannel=3)
    tex.data = np.ascontiguousarray(image).tobytes()
    return _material(spec, f"mat_{cls.name}", name)


def add_instance_slot(spec: mujoco.MjSpec, instance: int) -> str:
    """Add the random texture slot of object ``instance`` (a flat texture, painted after compiling) and its
    material; returns the material's name."""
    name = slot_name(instance)
    spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                     width=OBJECT_TEXTURE_PX, height=OBJECT_TEXTURE_PX, rgb1=[0.5, 0.5, 0.5], rgb2=[0.5, 0.5, 0.5])
    return _material(spec, f"objmat_{instance:02d}", name)


def slot_name(instance: int) -> str:
    """The random texture slot of object ``instance``: a dynamic texture (``tablesim.render``), whose pixels a
    render context uploads anew for each model instead of building a new context."""
    return f"{DYNAMIC_TEXTURE_PREFIX}obj_{instance:02d}"


def _material(spec: mujoco.MjSpec, name: str, texture: str) -> str:
    mat = spec.add_material(name=name, rgba=list(WHITE))
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
    return name


def paint_random_textures(model: mujoco.MjModel, instances, rng: np.random.Generator) -> list:
    """Draw one procedural texture per object instance (1-based ids, in order) from ``rng`` and write it into the
    compiled model's slot (``tex_data``, the material's ``texrepeat``); returns the drawn ``Texture`` records."""
    drawn = []
    for i in instances:
        tex = draw_object_texture(rng)
        pixels = texture_pixels(tex, OBJECT_TEXTURE_PX, rng)
        t = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, slot_name(i))
        m = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, f"objmat_{i:02d}")
        adr, size = int(model.tex_adr[t]), pixels.size
        model.tex_data[adr:adr + size] = pixels.ravel()
        model.mat_texrepeat[m] = [tex.repeat, tex.repeat]
        drawn.append(tex)
    return drawn
