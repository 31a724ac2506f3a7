"""Depth of one object model alone at a pose, rendered with MuJoCo: the model depth images that VSD compares.

:func:`tablesim.bop_metrics.vsd` takes the model's depth at the estimated and at the ground-truth pose (the BOP
toolkit renders them with its own renderer). :class:`ModelDepthRenderer` gives them: a one-body MuJoCo model
per class (its catalog mesh, nothing else in the world), the camera at the world origin in the OpenCV frame, and
the object body at ``T_cam_obj``; the segmentation pass's depth buffer is linearised to planar z in metres, 0
where the model is not. Any pinhole K renders exactly (``tablesim.render.set_camera``: MuJoCo's intrinsic camera
for fx != fy or an off-centre principal point, as BOP datasets' per-image K have them). A camera with lens
distortion is drawn as ``render.py`` draws it: the ideal pinhole canvas (``lens.ideal_camera``), then ids and
depth remapped from the nearest canvas pixel (``lens.LensMaps.nearest``), so the model's depth lies where the
distorted test image shows it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tablesim import lens
from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics, mat_to_quat
from tablesim.render import Renderer, set_camera

#: Near and far clipping planes in metres (the model's extent is pinned to 1 m so that these are exact).
NEAR, FAR = 0.01, 20.0
#: MuJoCo's camera looks along its -z with y up; OpenCV's along +z with y down: a half turn about x.
_CV_TO_MJ_QUAT = np.array([0.0, 1.0, 0.0, 0.0])


class ModelDepthRenderer:
    """Render ``cls`` (a catalog ``ObjectClass``) alone at ``T_cam_obj`` into an (H, W) float32 depth image (m)."""

    def __init__(self, intrinsics: CameraIntrinsics):
        self.intrinsics = intrinsics
        self.drawn = drawn = lens.ideal_camera(intrinsics)  # the canvas MuJoCo draws (the image for a pinhole)
        self._renderer = Renderer(drawn.width, drawn.height)
        self._models: dict[str, tuple[mujoco.MjModel, mujoco.MjData]] = {}

    def _model(self, cls) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if cls.name not in self._models:
            intr = self.drawn
            spec = mujoco.MjSpec()
            spec.stat.extent = 1.0
            spec.visual.map.znear, spec.visual.map.zfar = NEAR, FAR
            spec.visual.global_.offwidth, spec.visual.global_.offheight = intr.width, intr.height
            set_camera(spec.worldbody.add_camera(name="cam", pos=[0, 0, 0], quat=list(_CV_TO_MJ_QUAT)), intr)
            spec.add_mesh(name="mesh", uservert=cls.vertices.ravel(), userface=cls.faces.ravel())
            body = spec.worldbody.add_body(name="obj", mocap=True)
            body.add_geom(name="obj", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="mesh")
            model = spec.compile()
            self._models[cls.name] = (model, mujoco.MjData(model))
        return self._models[cls.name]

    def depth(self, cls, T_cam_obj) -> np.ndarray:
        """(H, W) float32 planar depth (m) of the model at ``T_cam_obj`` (4x4, OpenCV camera frame), 0 where it is
        not, through the camera's lens when it has one."""
        T = np.asarray(T_cam_obj, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ConfigError(f"expected T_cam_obj as a finite 4x4 matrix, found shape {T.shape}")
        model, data = self._model(cls)
        data.mocap_pos[0] = T[:3, 3]
        data.mocap_quat[0] = mat_to_quat(T[:3, :3])
        mujoco.mj_forward(model, data)
        g2i = np.ones(model.ngeom, np.int32)
        ids, depth = self._renderer.render_ids_depth(model, data, 0, g2i, NEAR, FAR)
        if self.intrinsics.dist:
            maps = lens.lens_maps(self.intrinsics)
            ids, depth = maps.nearest(ids), maps.nearest(depth)
        return np.where(ids > 0, depth, 0.0).astype(np.float32)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class VsdRenderers:
    """One :class:`ModelDepthRenderer` per distinct camera, made on first use (a BOP dataset's K varies per
    image); ``close()`` closes them all."""

    def __init__(self):
        self._by_camera: dict[CameraIntrinsics, ModelDepthRenderer] = {}

    def get(self, intrinsics: CameraIntrinsics) -> ModelDepthRenderer:
        if intrinsics not in self._by_camera:
            self._by_camera[intrinsics] = ModelDepthRenderer(intrinsics)
        return self._by_camera[intrinsics]

    def close(self) -> None:
        for r in self._by_camera.values():
            r.close()
        self._by_camera.clear()
