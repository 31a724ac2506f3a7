"""MuJoCo offscreen renderer -> ``Frame`` (rgb, metric depth, instance ids, amodal masks, ground truth).

One ``Renderer`` owns one GL context and is reused across samples and models: MuJoCo's render context only
holds the model's assets (meshes, textures), so it is rebuilt only when those change (``compose`` adds all
meshes of a preset's classes, so one context serves a whole dataset).

Passes per frame:
- colour: one ``mjr_render`` with lights and shadows.
- ids + depth: one segmentation render; each pixel's geom maps to an instance id (0 = background), and the
  depth buffer read with it is linearised to planar z in metres, 0 outside the sensor range [near, far].
- amodal: objects are split into layers whose projected boxes do not overlap; each layer is one more
  segmentation render with every other geom hidden (model alpha 0), giving full silhouettes.
All images are flipped once so row 0 is the top row.

A camera with lens distortion (``CameraIntrinsics.dist``) is drawn as the ideal pinhole of a slightly larger canvas
(``scene.render_intrinsics``, ``tablesim.lens.ideal_camera``) and every pass is then remapped into the distorted
image (``tablesim.lens.LensMaps``): rgb bilinearly, ids, depth and amodal masks from the nearest canvas pixel, so
masks, visible fractions and boxes are those of the distorted image.
"""

from __future__ import annotations

import hashlib
import importlib
import time
import warnings

import mujoco
import numpy as np

from tablesim import lens
from tablesim._gl import GL_HELP, check_not_forked, note_gl_context, select_backend
from tablesim.errors import RenderError
from tablesim.frame import Frame, ObjectState
from tablesim.geometry import CameraIntrinsics, mask_bbox, project, transform
from tablesim.sensors import cut_to_range


def set_camera(cam, intr: CameraIntrinsics) -> None:
    """Make the MjSpec camera ``cam`` render the pinhole ``intr`` exactly (OpenCV convention: pixel centres at
    integers, the top-left pixel's centre at (0, 0)).

    A centred camera with square pixels gets its vertical field of view (``fovy``). Any other K uses MuJoCo's
    intrinsic camera: ``resolution`` (W, H), ``sensor_size`` (W, H) so that one length unit is one pixel,
    ``focal_pixel`` (fx, fy) and ``principal_pixel``, MuJoCo's offset of the principal point from the image
    centre, which counts from the centre towards the left and the top: ``((W-1)/2 - cx, (H-1)/2 - cy)``
    (measured: tests/test_render.py projects points through both and compares with ``geometry.project``).
    """
    if intr.is_centred:
        cam.fovy = float(np.degrees(intr.fovy))
        return
    W, H = intr.width, intr.height
    cam.resolution = [W, H]
    cam.sensor_size = [float(W), float(H)]
    cam.focal_pixel = [float(intr.fx), float(intr.fy)]
    cam.principal_pixel = [(W - 1) / 2 - float(intr.cx), (H - 1) / 2 - float(intr.cy)]


def _gl_context(width: int, height: int):


    check_not_forked()
    backend = select_backend()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # GLFW reports a missing display only as a warning
            module = importlib.import_module(f"mujoco.{backend}")
            ctx = module.GLContext(width, height)
            ctx.make_current()
    except Exception as exc:  # noqa: BLE001 - any GL start-up failure gets the same advice
        raise RenderError(GL_HELP.format(backend=backend, error=exc)) from exc
    note_gl_context()
    return ctx


#: Textures named with this prefix may change between the models one render context serves (the random object
#: textures of ``tablesim.appearance``): their pixels are left out of the asset key and uploaded again
#: (``mjr_uploadTexture``) when a new model is bound, instead of building a new context for every sample.
DYNAMIC_TEXTURE_PREFIX = "dynamic_"


def dynamic_textures(model: mujoco.MjModel) -> list[int]:
    """Ids of the model's textures named with :data:`DYNAMIC_TEXTURE_PREFIX`."""
    names = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TEXTURE, t) or "" for t in range(model.ntex))
    return [t for t, name in enumerate(names) if name.startswith(DYNAMIC_TEXTURE_PREFIX)]


def _texture_bytes(model: mujoco.MjModel):
    """The texture pixels of the asset key: all of ``tex_data`` but the dynamic textures' (their sizes stay)."""
    dynamic = dynamic_textures(model)
    if not dynamic:
        yield model.tex_data
        return
    start = 0
    for t in sorted(dynamic, key=lambda t: model.tex_adr[t]):
        adr = int(model.tex_adr[t])
        yield model.tex_data[start:adr]
        start = adr + int(model.tex_height[t] * model.tex_width[t] * model.tex_nchannel[t])
    yield model.tex_data[start:]
    yield np.array([model.tex_width, model.tex_height, model.tex_nchannel, model.tex_adr])


def _asset_key(model: mujoco.MjModel) -> str:
    """Digest of everything a render context uploads: meshes, textures (but the dynamic ones' pixels), materials,
    buffer sizes."""
    h = hashlib.sha1()
    for arr in (model.mesh_vert, model.mesh_face, model.mesh_vertadr, *_texture_bytes(model), model.mat_rgba):
        h.update(np.ascontiguousarray(arr).tobytes())
    g = model.vis.global_
    h.update(
        np.array(
            [
                model.nhfield,
                model.nskin,
                model.nflex,
                g.offwidth,
                g.offheight,
                model.vis.quality.shadowsize,
                model.ntex,
            ]
        ).tobytes()
    )
    return h.hexdigest()


class Renderer:
    """Offscreen renderer of a ``Scene``'s head camera at ``width`` x ``height`` pixels."""

    def __init__(self, width: int, height: int, max_geom: int = 4000):
        self.width, self.height = int(width), int(height)
        self._max_geom = max_geom
        self._gl = _gl_context(self.width, self.height)
        self._ctx = None
        self._key = None
        self._warm = False  # the new context still owes its throw-away colour draw (_warm_up)
        self._model = None  # last model bound (its asset key is self._key)
        self._scene = None
        self._opt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._size = (0, 0)
        self._use_size(self.width, self.height)
        self.timings: dict[str, float] = {}

    def _use_size(self, width: int, height: int) -> None:
        """Draw and read ``width`` x ``height`` px from now on (the image, or a distorted camera's ideal canvas)."""
        if (width, height) != self._size:
            self._size = (width, height)
            self._viewport = mujoco.MjrRect(0, 0, width, height)
            self._rgb = np.empty((height, width, 3), np.uint8)
            self._depth = np.empty((height, width), np.float32)

    # ------------------------------------------------------------------ low level
    def _bind(self, model: mujoco.MjModel) -> None:
        g = model.vis.global_
        W, H = self._size
        if g.offwidth < W or g.offheight < H:
            raise RenderError(
                f"expected the model's offscreen buffer to hold {W}x{H}, "
                f"found {g.offwidth}x{g.offheight} (set <visual><global offwidth offheight>)"
            )
        check_not_forked()  # a context inherited through fork hangs
        self._gl.make_current()  # another renderer (ours or MuJoCo's) may have made its context current
        if model is self._model:
            return
        self._model = model
        key = _asset_key(model)
        if key != self._key:
            if self._ctx is not None:
                self._ctx.free()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
            self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
            self._scene = mujoco.MjvScene(model, maxgeom=self._max_geom)
            self._key = key
            self._warm = bool(np.any(model.tex_type == mujoco.mjtTexture.mjTEXTURE_2D))
        else:
            self._refresh(model)

    def _refresh(self, model) -> None:
        """A new model whose assets the context holds but for the dynamic textures: upload those, and take the
        model's material texture repeats (the context keeps a copy of them)."""
        for t in dynamic_textures(model):
            mujoco.mjr_uploadTexture(model, self._ctx, t)
        if model.nmat:
            self._ctx.mat_texrepeat[: 2 * model.nmat] = model.mat_texrepeat.ravel()

    def _warm_up(self, model, data, camera_id: int) -> None:
        """The first colour draw of a new context with 2D textures (randomized materials) differs from every
        later one by up to a few levels (measured with llvmpipe; skybox-only scenes do not), so a context with
        them draws once for nothing: every saved image is then a later draw, whatever was drawn before it."""
        if self._warm:
            self._draw(model, data, camera_id, segment=False)
            self._warm = False

    def _draw(self, model, data, camera_id: int, segment: bool) -> None:
        self._cam.fixedcamid = camera_id
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment
        mujoco.mjv_updateScene(
            model, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._viewport, self._scene, self._ctx)

    def _read_segmentation(self, geom_to_instance: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
        """(H, W) int32 instance ids of the last segmentation draw (flipped to row 0 = top); also reads the
        raw depth buffer into ``depth`` when given."""
        mujoco.mjr_readPixels(self._rgb, depth, self._viewport, self._ctx)
        seg = self._rgb.astype(np.int32)
        segid = seg[..., 0] + (seg[..., 1] << 8) + (seg[..., 2] << 16)  # scene geom index + 1, 0 = none
        lut = np.zeros(self._scene.ngeom + 1, np.int32)
        for i in range(self._scene.ngeom):
            g = self._scene.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and 0 <= g.objid < len(geom_to_instance):
                lut[g.segid + 1] = geom_to_instance[g.objid]
        return np.flipud(lut[np.clip(segid, 0, len(lut) - 1)])

    # ------------------------------------------------------------------ passes
    def render_rgb(self, model, data, camera_id: int) -> np.ndarray:
        """Colour (H, W, 3) uint8 with lights and shadows."""
        self._bind(model)
        self._warm_up(model, data, camera_id)
        self._draw(model, data, camera_id, segment=False)
        mujoco.mjr_readPixels(self._rgb, None, self._viewport, self._ctx)
        return np.flipud(self._rgb).copy()

    def render_ids_depth(self, model, data, camera_id, geom_to_instance, near: float, far: float):
        """Visible instance ids (H, W) int32 (0 = background) and depth (H, W) float32 planar z in metres,
        0 outside [near, far] (``sensors.cut_to_range``), from one segmentation draw (flat shading, so depth is
        exact per pixel)."""
        self._bind(model)
        self._draw(model, data, camera_id, segment=True)
        ids = self._read_segmentation(geom_to_instance, self._depth)
        depth = np.flipud(self._linear_depth(model, self._depth))
        return ids, np.ascontiguousarray(cut_to_range(depth, near, far))

    @staticmethod
    def _linear_depth(model, buf: np.ndarray) -> np.ndarray:
        """Reversed-Z depth buffer values (1 at the near plane, 0 at the far one) -> planar z in metres.

        MuJoCo's projection with near n and far f gives buf = n (f - z) / (z (f - n)), so
        z = f n / (n + buf (f - n)).
        """
        extent = model.stat.extent
        n, f = float(model.vis.map.znear * extent), float(model.vis.map.zfar * extent)
        return (f * n / (n + buf.astype(np.float64) * (f - n))).astype(np.float32)

    def render_ids(self, model, data, camera_id: int, geom_to_instance: np.ndarray) -> np.ndarray:
        """(H, W) int32 visible instance ids (0 = background)."""
        self._bind(model)
        self._draw(model, data, camera_id, segment=True)
        return self._read_segmentation(geom_to_instance)

    def render_amodal(self, model, data, camera_id, geom_to_instance, layers) -> np.ndarray:
        """(n, H, W) bool full silhouettes; ``layers`` lists instance ids drawn together (non-overlapping)."""
        n = int(geom_to_instance.max(initial=0))
        out = np.zeros((n, self._size[1], self._size[0]), bool)
        alpha = model.geom_rgba[:, 3].copy()
        try:
            for layer in layers:
                shown = np.isin(geom_to_instance, layer)
                model.geom_rgba[:, 3] = np.where(shown, alpha, 0.0)
                ids = self.render_ids(model, data, camera_id, geom_to_instance)
                for i in layer:
                    out[i - 1] = ids == i
        finally:
            model.geom_rgba[:, 3] = alpha
        return out

    # ------------------------------------------------------------------ frames
    def render(self, scene, amodal: bool = True) -> Frame:
        """Render ``scene`` (a ``tablesim.scene.Scene``) from its head camera into a ``Frame``."""
        intr = scene.intrinsics
        if (intr.width, intr.height) != (self.width, self.height):
            raise RenderError(
                f"expected a scene camera of {self.width}x{self.height} for this renderer, "
                f"found {intr.width}x{intr.height}"
            )
        model, data = scene.model, scene.data
        mujoco.mj_forward(model, data)
        cam = scene.camera()
        drawn = getattr(scene, "render_intrinsics", intr)  # the ideal canvas of a distorted camera, else intr
        self._use_size(drawn.width, drawn.height)
        g2i = np.zeros(model.ngeom, np.int32)
        g2i[scene.object_geoms] = np.arange(1, len(scene.objects) + 1)
        t0 = time.perf_counter()
        rgb = self.render_rgb(model, data, scene.camera_id)
        t1 = time.perf_counter()
        ids, depth = self.render_ids_depth(model, data, scene.camera_id, g2i, cam.near, cam.far)
        t2 = time.perf_counter()
        poses = [scene.T_world_obj(o) for o in scene.objects]
        T_cam = [cam.T_cam_world @ T for T in poses]
        full = None
        if amodal:
            layers = amodal_layers([o.cls.model_points for o in scene.objects], T_cam, drawn.K, drawn.shape)
            full = self.render_amodal(model, data, scene.camera_id, g2i, layers)
        t3 = time.perf_counter()
        if intr.dist:
            maps = lens.lens_maps(intr)
            rgb, ids, depth = maps.linear(rgb), maps.nearest(ids), maps.nearest(depth)
            full = None if full is None else maps.nearest(full)
        self.timings = {"rgb": t1 - t0, "ids+depth": t2 - t1, "amodal": t3 - t2,
                        **({"lens": time.perf_counter() - t3} if intr.dist else {})}
        objects = tuple(_object_state(o, Tw, Tc, ids, full) for o, Tw, Tc in zip(scene.objects, poses, T_cam))
        return Frame(rgb, depth, ids, cam, objects, full, len(getattr(scene, "distractor_bodies", ())))

    def close(self) -> None:
        if self._ctx is not None:
            self._ctx.free()
            self._ctx = None
            self._model = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def amodal_layers(model_points, T_cam_obj, K, shape, pad: int = 3) -> list[list[int]]:
    """Greedy grouping of instance ids (1..n) into layers whose projected boxes (padded) do not overlap.

    ``model_points``: per object (m, 3) model points; ``T_cam_obj``: per object 4x4; ``shape``: (H, W).
    An object behind the camera gets a full-image box.
    """
    H, W = shape
    boxes = []
    for pts, T in zip(model_points, T_cam_obj):
        p = transform(T, pts)
        if np.any(p[:, 2] <= 1e-6):
            boxes.append((0, 0, W, H))
            continue
        uv = project(K, p)
        lo, hi = uv.min(0) - pad, uv.max(0) + pad
        boxes.append((lo[0], lo[1], hi[0], hi[1]))
    layers: list[list[int]] = []
    layer_boxes: list[list[tuple]] = []
    for i, b in enumerate(boxes, start=1):
        for layer, lb in zip(layers, layer_boxes):
            if all(b[2] < c[0] or c[2] < b[0] or b[3] < c[1] or c[3] < b[1] for c in lb):
                layer.append(i)
                lb.append(b)
                break
        else:
            layers.append([i])
            layer_boxes.append([b])
    return layers


def _object_state(o, T_world_obj, T_cam_obj, ids, amodal) -> ObjectState:
    visible = ids == o.instance_id
    n_vis = int(visible.sum())
    full = amodal[o.instance_id - 1] if amodal is not None else visible
    n_all = int(full.sum())
    return ObjectState(
        instance_id=o.instance_id,
        label=o.cls.name,
        category_id=o.cls.category_id,
        name=o.name,
        T_world_obj=T_world_obj,
        T_cam_obj=T_cam_obj,
        rgba=o.rgba,
        hue=o.hue,
        px_count_all=n_all,
        px_count_visib=n_vis,
        visib_fract=n_vis / n_all if n_all else 0.0,
        bbox_obj=mask_bbox(full),
        bbox_visib=mask_bbox(visible),
    )
