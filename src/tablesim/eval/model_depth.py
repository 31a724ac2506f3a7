"""Depth of one object model alone at a pose, rendered with MuJoCo: the model depth images that VSD compares.

:func:`tablesim.bop_metrics.vsd` takes the model's depth at the estimated and at the ground-truth pose (the BOP
toolkit renders them with its own renderer). :class:`ModelDepthRenderer` gives them: a one-body MuJoCo model
per class (its catalog mesh, nothing else in the world), the camera at the world origin in the OpenCV frame, and
the object body at ``T_cam_obj``; the segmentation pass's depth buffer is linearised to planar z in metres, 0
where the model is not. MuJoCo's camera is a centred pinhole with square pixels (``fovy`` only), so the
intrinsics must have fx == fy and the principal point at the image centre, as tablesim's cameras do.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics, mat_to_quat
from tablesim.render import Renderer

#: Near and far clipping planes in metres (the model's extent is pinned to 1 m so that these are exact).
NEAR, FAR = 0.01, 20.0
#: MuJoCo's camera looks along its -z with y up; OpenCV's along +z with y down: a half turn about x.
_CV_TO_MJ_QUAT = np.array([0.0, 1.0, 0.0, 0.0])


class ModelDepthRenderer:
    """Render ``cls`` (a catalog ``ObjectClass``) alone at ``T_cam_obj`` into an (H, W) float32 depth image (m)."""

    def __init__(self, intrinsics: CameraIntrinsics):
        intr = intrinsics
        centred = abs(intr.cx - (intr.width - 1) / 2) < 1e-6 and abs(intr.cy - (intr.height - 1) / 2) < 1e-6
        if abs(intr.fx - intr.fy) > 1e-6 * intr.fy or not centred:
            raise ConfigError(f"expected a camera with fx == fy and the principal point at the image centre for "
                              f"MuJoCo rendering, found fx={intr.fx}, fy={intr.fy}, cx={intr.cx}, cy={intr.cy}")
        self.intrinsics = intr
        self._renderer = Renderer(intr.width, intr.height)
        self._models: dict[str, tuple[mujoco.MjModel, mujoco.MjData]] = {}

    def _model(self, cls) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if cls.name not in self._models:
            intr = self.intrinsics
            spec = mujoco.MjSpec()
            spec.stat.extent = 1.0
            spec.visual.map.znear, spec.visual.map.zfar = NEAR, FAR
            spec.visual.global_.offwidth, spec.visual.global_.offheight = intr.width, intr.height
            spec.worldbody.add_camera(name="cam", pos=[0, 0, 0], quat=list(_CV_TO_MJ_QUAT),
                                      fovy=math.degrees(intr.fovy))
            spec.add_mesh(name="mesh", uservert=cls.vertices.ravel(), userface=cls.faces.ravel())
            body = spec.worldbody.add_body(name="obj", mocap=True)
            body.add_geom(name="obj", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="mesh")
            model = spec.compile()
            self._models[cls.name] = (model, mujoco.MjData(model))
        return self._models[cls.name]

    def depth(self, cls, T_cam_obj) -> np.ndarray:
        """Planar depth (m) of the model at ``T_cam_obj`` (4x4, OpenCV camera frame), 0 where it is not."""
        T = np.asarray(T_cam_obj, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ConfigError(f"expected T_cam_obj as a finite 4x4 matrix, found shape {T.shape}")
        model, data = self._model(cls)
        data.mocap_pos[0] = T[:3, 3]
        data.mocap_quat[0] = mat_to_quat(T[:3, :3])
        mujoco.mj_forward(model, data)
        g2i = np.ones(model.ngeom, np.int32)
        ids, depth = self._renderer.render_ids_depth(model, data, 0, g2i, NEAR, FAR)
        return np.where(ids > 0, depth, 0.0).astype(np.float32)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


#: Relative fx/fy difference below which a camera is rendered with square pixels (fy), e.g. YCB-V's 0.07 %.
SQUARE_PIXEL_TOL = 0.01


def _pads(c: float, size: int) -> tuple[int, int]:
    """(before, after) pixels that put principal point ``c`` of an image ``size`` wide at the canvas centre
    (within a quarter pixel)."""
    diff = int(round(2 * c - (size - 1)))  # after - before
    return (max(0, -diff), max(0, diff))


class CanvasModelDepth:
    """:class:`ModelDepthRenderer` for any pinhole camera with (nearly) square pixels: renders on a canvas padded
    so that the principal point is its centre, then crops the image back out (a tablesim camera: no padding, the
    same numbers). A ConfigError when fx and fy differ by more than ``SQUARE_PIXEL_TOL``."""

    def __init__(self, intrinsics: CameraIntrinsics):
        intr = intrinsics
        if abs(intr.fx - intr.fy) > SQUARE_PIXEL_TOL * intr.fy:
            raise ConfigError(f"expected a camera with (nearly) square pixels for MuJoCo rendering, found "
                              f"fx={intr.fx}, fy={intr.fy}")
        (left, right), (top, bottom) = _pads(intr.cx, intr.width), _pads(intr.cy, intr.height)
        W, H = intr.width + left + right, intr.height + top + bottom
        self.intrinsics = intr
        self._crop = (slice(top, top + intr.height), slice(left, left + intr.width))
        self._inner = ModelDepthRenderer(CameraIntrinsics.centred(W, H, intr.fy))

    def depth(self, cls, T_cam_obj) -> np.ndarray:
        """Planar depth (m) of the model at ``T_cam_obj`` in this camera's image, 0 where it is not."""
        return self._inner.depth(cls, T_cam_obj)[self._crop]

    def close(self) -> None:
        self._inner.close()


def vsd_renderer(intrinsics: CameraIntrinsics) -> CanvasModelDepth | None:
    """The VSD model depth renderer for a camera; None (VSD left out) where MuJoCo cannot render it (pixels far
    from square)."""
    try:
        return CanvasModelDepth(intrinsics)
    except ConfigError:
        return None
