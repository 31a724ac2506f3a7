"""Plain data handed from the renderer to every later stage: a rendered RGB-D ``Frame`` and its ground truth.

``Truth`` is the one ground-truth record of an object in an image that perception and evaluation read: a
``Frame`` gives it (``frame.truth``) and so does a dataset sample (``sample.gts``).

Pure numpy, no MuJoCo: readers of datasets and perception code import this without a GL context.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tablesim.errors import ConfigError
from tablesim.geometry import Camera

BBox = tuple[int, int, int, int]  # (x, y, w, h) in pixels


@dataclass(frozen=True, eq=False)
class ObjectState:
    """Ground truth of one object instance in one frame.

    ``T_world_obj`` / ``T_cam_obj`` map points of the class model (metres, model frame at the bounding-box
    centre) into the world / OpenCV camera frame. ``px_count_all`` is the amodal silhouette's pixel count,
    ``px_count_visib`` the visible one, ``visib_fract = px_count_visib / px_count_all`` (BOP's definition;
    0 when the object projects outside the image). Boxes are ``(x, y, w, h)``.
    """

    instance_id: int
    label: str
    category_id: int
    name: str
    T_world_obj: np.ndarray = field(repr=False)
    T_cam_obj: np.ndarray = field(repr=False)
    rgba: tuple[float, float, float, float] = field(repr=False)
    hue: float = field(repr=False)
    px_count_all: int = 0
    px_count_visib: int = 0
    visib_fract: float = 0.0
    bbox_obj: BBox = (0, 0, 0, 0)
    bbox_visib: BBox = (0, 0, 0, 0)


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of one object instance in one image, as segmenters and scoring read it.

    ``T_cam_obj`` 4x4 (m, OpenCV camera frame, model frame at the bounding-box centre); ``mask_visib`` (H, W) bool
    visible pixels; ``visib_fract`` in [0, 1] (BOP's); ``mask`` (H, W) bool amodal silhouette or None when not
    rendered; ``hue`` the object's colour hue in degrees or None when unknown.
    """

    instance_id: int
    label: str
    category_id: int
    T_cam_obj: np.ndarray = field(repr=False)
    mask_visib: np.ndarray = field(repr=False)
    visib_fract: float = 0.0
    mask: np.ndarray | None = field(default=None, repr=False)
    hue: float | None = None

    @property
    def gt_id(self) -> int:
        """The BOP ground-truth index: ``instance_id - 1``."""
        return self.instance_id - 1


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered RGB-D frame with exact ground truth.

    - ``rgb``: (H, W, 3) uint8, row 0 at the top.
    - ``depth``: (H, W) float32 planar z in metres; 0 = no measurement (outside [camera.near, camera.far]).
    - ``instances``: (H, W) int32 visible instance ids, 0 = background (robot, furniture, nothing).
    - ``amodal``: (n, H, W) bool full silhouettes, ``amodal[i - 1]`` for instance id i; None if not rendered.
    - ``objects``: one ``ObjectState`` per instance, ordered by instance id (1..n).
    - ``distractors``: how many unlabelled distractor bodies the scene holds (their pixels are background).
    """

    rgb: np.ndarray = field(repr=False)
    depth: np.ndarray = field(repr=False)
    instances: np.ndarray = field(repr=False)
    camera: Camera
    objects: tuple[ObjectState, ...]
    amodal: np.ndarray | None = field(default=None, repr=False)
    distractors: int = 0  # unlabelled extras in view or not (tablesim.randomize), never in ``objects``

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    @property
    def truth(self) -> tuple[Truth, ...]:
        """One ``Truth`` per object, in instance-id order (masks from ``instances`` and ``amodal``)."""
        return tuple(Truth(o.instance_id, o.label, o.category_id, o.T_cam_obj, self.instances == o.instance_id,
                           o.visib_fract, None if self.amodal is None else self.amodal[o.instance_id - 1], o.hue)
                     for o in self.objects)

    def object(self, instance_id: int) -> ObjectState:
        if not 1 <= instance_id <= len(self.objects):
            raise ConfigError(f"expected an instance id in 1..{len(self.objects)}, found {instance_id}")
        return self.objects[instance_id - 1]

    def visible_mask(self, instance_id: int) -> np.ndarray:
        """(H, W) bool visible pixels of an instance."""
        self.object(instance_id)
        return self.instances == instance_id

    def amodal_mask(self, instance_id: int) -> np.ndarray:
        """(H, W) bool full silhouette of an instance, occluders ignored."""
        self.object(instance_id)
        if self.amodal is None:
            raise ConfigError("this frame was rendered without amodal masks (render(..., amodal=True))")
        return self.amodal[instance_id - 1]
