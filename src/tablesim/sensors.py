"""Depth sensor noise models and the depth sensor (RGB augmentation: :mod:`tablesim.augment`).

Depth noise (pure numpy / OpenCV, plain arrays in and out)
-----------------------------------------------------------
``DepthSensor(noise, near=..., far=..., **params).read(frame, rng)``: a frame's depth as the sensor reads it
(the noise model, then 0 outside [near, far]); the building blocks:

``apply_depth_noise(depth, K, model, rng, **params)`` with ``model`` one of :data:`DEPTH_NOISE_MODELS`:

- ``"none"``: an unchanged copy.
- ``"kinect"``: a structured-light (Kinect v1) sensor after Khoshelham & Elberink 2012 ("Accuracy and Resolution
  of Kinect Depth Data for Indoor Mapping Applications", Sensors 12) and Nguyen, Izadi & Lovell 2012 ("Modeling
  Kinect Sensor Noise for Improved 3D Reconstruction and Tracking", 3DIMPVT): axial noise growing with distance,
  lateral jitter at depth edges, projector shadows, missing depth at discontinuities and grazing angles, and
  1/8-pixel disparity quantization. Parameters and formulas: :class:`KinectNoise`.
- ``"kinect_holes"``: the same with stronger holes (:data:`KINECT_HOLES`: dark surfaces lose depth, a 2 px band
  at discontinuities).
- ``"thesis"``: the thesis' spatially varying noise and blur ("the range of the noise for the depth image is
  between 0 mm to 7 mm; therefore the maximal difference from one pixel to its neighbour, on a planar surface, is
  about 14 mm"; the strength "changes randomly across the image and over time"), see :class:`ThesisNoise`.
- ``"heavy"``: the thesis' second experiment, the same with noise up to 60 mm and a stronger blur.

Every model takes float32 planar z-depth in metres (0 = no measurement), never modifies its input, draws all
randomness from the passed ``numpy.random.Generator`` and returns float32 of the same shape that is finite
everywhere, 0 where a measurement is missing (inputs that are 0 stay 0; a noisy value <= 0 becomes 0).
:func:`depth_noise_sigma` says how much each model changes depth: the axial standard deviation at depth z.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from tablesim import lens
from tablesim.depth import check_depth
from tablesim.errors import ConfigError, unknown
from tablesim.geometry import CameraIntrinsics
from tablesim.seeding import check_rng

__all__ = [
    "DEPTH_NOISE_MODELS",
    "HEAVY_NOISE",
    "THESIS_NOISE",
    "DepthSensor",
    "KinectNoise",
    "ThesisNoise",
    "apply_depth_noise",
    "cut_to_range",
    "depth_discontinuities",
    "depth_noise_model",
    "depth_noise_sigma",
    "disparity_quantize",
    "heavy_noise",
    "kinect_noise",
    "no_noise",
    "thesis_noise",
    "viewing_angles",
]

DEPTH_NOISE_MODELS = ("none", "kinect", "kinect_holes", "thesis", "heavy")
#: ``kinect_holes``: the Kinect model with the holes a real structured-light sensor leaves made stronger: dark
#: surfaces lose depth, discontinuities lose a 2 px band.
KINECT_HOLES = {"dark_value": 45.0, "dark_drop": 0.9, "edge_width_px": 2, "edge_drop": 0.7}


# --------------------------------------------------------------------------------------------------------------
# input checks and shared geometry
# --------------------------------------------------------------------------------------------------------------


def _check_K(K) -> np.ndarray:
    K = np.asarray(getattr(K, "K", K), dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ConfigError(f"K must be a finite 3x3 pinhole matrix with fx, fy > 0; got {K.tolist()}")
    return K


def _pixel_rays(K, H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """float32 normalized ray coordinates ``(x/z, y/z)`` of the pixels of an (H, W) image: (1, W) and (H, 1) for
    a 3x3 ``K``; (H, W) each, undistorted through the lens, for a ``CameraIntrinsics`` with ``dist``."""
    dist = getattr(K, "dist", ())
    K = _check_K(K)
    if dist:
        rays = lens.lens_maps(CameraIntrinsics.from_K(K, W, H, dist)).rays
        return rays[..., 0].astype(np.float32), rays[..., 1].astype(np.float32)
    ru = ((np.arange(W, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0]))[None, :]
    rv = ((np.arange(H, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1]))[:, None]
    return ru, rv


def depth_discontinuities(depth: np.ndarray, jump: float, holes: bool = True) -> np.ndarray:
    """(H, W) bool: valid pixels whose 8-neighbourhood spans a depth jump.

    A pixel of depth z is on a discontinuity when a valid neighbour differs from it by more than ``jump * z``
    (``jump`` is relative: 0.04 means 4 cm at 1 m, 8 cm at 2 m) or, with ``holes``, when a neighbour inside the
    image has no measurement (0). The image border is not a discontinuity.
    """
    z = np.asarray(depth, np.float32)
    valid = z > 0
    k = np.ones((3, 3), np.uint8)
    border = cv2.BORDER_REPLICATE
    hi = cv2.dilate(z, k, borderType=border)  # invalid pixels are 0: never the maximum of a valid neighbourhood
    lo = cv2.erode(np.where(valid, z, np.float32(np.inf)), k, borderType=border)
    thr = np.float32(jump) * z
    out = ((hi - z) > thr) | ((z - lo) > thr)
    if holes:
        out |= cv2.erode(valid.astype(np.uint8), k, borderType=border) == 0
    return out & valid


def viewing_angles(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) float32 radians: angle between the surface normal and the viewing ray at each valid pixel.
    ``K``: a 3x3 pinhole matrix, or a ``CameraIntrinsics`` whose lens (``dist``), if it has one, gives each
    pixel's undistorted ray (``lens.lens_maps(...).rays``) for the back-projection.

    Normals come from the back-projected depth image: the cross product of the neighbour differences along u and
    v. Each difference is taken one-sided towards the neighbour on the same surface (the smaller depth change),
    so pixels at a depth step keep the normal of their own surface. 0 where depth is 0 or no valid neighbour
    exists in one direction.
    """
    z = np.asarray(depth, np.float32)
    H, W = z.shape
    valid = z > 0
    ru, rv = _pixel_rays(K, H, W)
    P = (ru * z, rv * z, z)  # camera-frame x, y, z of every pixel

    def diff(axis: int) -> tuple[np.ndarray, ...]:
        def shifted(a, step):
            out = np.zeros_like(a)
            if axis == 1:
                if step > 0:
                    out[:, :-1] = a[:, 1:]
                else:
                    out[:, 1:] = a[:, :-1]
            elif step > 0:
                out[:-1] = a[1:]
            else:
                out[1:] = a[:-1]
            return out

        ok_f, ok_b = shifted(valid, 1), shifted(valid, -1)
        zf, zb = shifted(z, 1), shifted(z, -1)
        use_f = ok_f & (~ok_b | (np.abs(zf - z) <= np.abs(z - zb)))
        use_b = ok_b & ~use_f
        comps = []
        for a in P:
            d = np.where(use_f, shifted(a, 1) - a, 0.0)
            d = np.where(use_b, a - shifted(a, -1), d)
            comps.append(d.astype(np.float32))
        return tuple(comps)

    ax, ay, az = diff(1)
    bx, by, bz = diff(0)
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    pn = np.sqrt(P[0] ** 2 + P[1] ** 2 + P[2] ** 2)
    den = nn * pn
    good = valid & (den > 0)
    c = np.abs(nx * P[0] + ny * P[1] + nz * P[2]) / np.where(good, den, 1.0)
    return np.where(good, np.arccos(np.clip(c, 0.0, 1.0)), 0.0).astype(np.float32)


def disparity_quantize(depth: np.ndarray, fx: float, baseline: float = 0.075, subpixel: int = 8) -> np.ndarray:
    """Round depth to the depths of a disparity grid: ``z_q = fx*b / (round(fx*b/z * s) / s)``.

    The Kinect v1 reports disparity d = fx*b/z in steps of 1/s pixel (s = 8, b = 0.075 m; Khoshelham & Elberink
    2012), so depth comes in steps of about z^2 / (s * fx * b). 0 stays 0; a depth too far for the grid (disparity
    rounding to 0) becomes 0.
    """
    depth = np.asarray(depth, np.float32)
    fb = float(fx) * float(baseline)
    out = np.zeros(depth.shape, np.float32)
    valid = depth > 0
    d = np.rint(fb / depth[valid].astype(np.float64) * subpixel) / subpixel
    with np.errstate(divide="ignore"):
        zq = np.where(d > 0, fb / np.where(d > 0, d, 1.0), 0.0)
    out[valid] = zq
    return out


def _smooth_field(shape: tuple[int, int], cells: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W) float32 smooth random field in [0, 1] (min-max normalized; exactly 0 and 1 somewhere).

    White noise on a coarse grid with about ``cells`` values across the longer image side, upsampled bicubically.
    """
    H, W = shape
    n = max(float(cells), 1.0)
    gh = max(2, int(math.ceil(n * H / max(H, W))) + 1)
    gw = max(2, int(math.ceil(n * W / max(H, W))) + 1)
    grid = rng.random((gh, gw)).astype(np.float32)
    f = cv2.resize(grid, (W, H), interpolation=cv2.INTER_CUBIC)
    lo, hi = float(f.min()), float(f.max())
    return ((f - lo) / (hi - lo)).astype(np.float32) if hi > lo else np.zeros(shape, np.float32)


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    if radius <= 0 or not mask.any():
        return mask.copy()
    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), k).astype(bool)


def _finish(out: np.ndarray, valid_in: np.ndarray) -> np.ndarray:
    out = np.where(np.isfinite(out) & (out > 0) & valid_in, out, 0.0).astype(np.float32)
    return out


# --------------------------------------------------------------------------------------------------------------
# parameter sets
# --------------------------------------------------------------------------------------------------------------


def _build(cls, params: dict):
    names = [f.name for f in dataclasses.fields(cls)]
    bad = sorted(set(params) - set(names))
    if bad:
        raise ConfigError(f"unknown {cls.__name__} parameter(s) {', '.join(bad)}; expected some of: {', '.join(names)}")
    return cls(**params)


def _require(ok: bool, what: str, value) -> None:
    if not ok:
        raise ConfigError(f"{what}; got {value!r}")


@dataclass(frozen=True)
class KinectNoise:
    """Parameters of the structured-light (Kinect v1) depth model; every field is also a keyword of
    :func:`kinect_noise`. Steps, in order, all decided on the clean input depth:

    1. **Lateral jitter** (Nguyen et al. 2012: lateral noise about 0.8 px, mostly at edges): valid pixels within
       ``jitter_band_px`` of a discontinuity take the clean depth at ``(u + du, v + dv)``,
       ``du, dv = round(N(0, lateral_sigma_px))``, nearest neighbour (no mixed depths are invented; a pixel that
       samples a hole becomes a hole).
    2. **Axial noise** (Nguyen et al. 2012, eq. for sigma_z, metres, theta = angle between surface normal and
       viewing ray)::

           sigma_z(z, theta) = sigma_a + sigma_b * (z - sigma_z0)^2 + angle_coeff / sqrt(z) * theta^2 / (pi/2 - theta)^2

       with sigma_a = 0.0012, sigma_b = 0.0019, sigma_z0 = 0.4 and angle_coeff = 0.0001 (theta clamped to
       ``max_angle_deg`` for the noise term). Nguyen's sigma_z is the measured total scatter of a real sensor, so
       when quantization is on, the Gaussian added before it has ``sigma_g = sqrt(max(sigma_z^2 - q(z)^2/12, 0))``,
       q(z) = z^2 / (subpixel * fx * baseline) the local depth step, and the total std over a surface that spans
       several steps stays sigma_z (while sigma_z >= q/sqrt(12): up to about 7 m at fx = 430 px). On a surface at
       one single depth (a synthetic fronto-parallel wall) a small sigma_g cannot dither the grid and the std falls
       below sigma_z (measured 4.4 instead of 6.1 mm at 2 m, fx = 430 px), with the banding a real sensor shows.
    3. **Disparity quantization** (Khoshelham & Elberink 2012): ``z_q = fx*b / (round(fx*b/z * s)/s)``,
       s = ``subpixel`` = 8, b = ``baseline`` = 0.075 m, fx = ``disparity_fx`` or K's fx (for an image rendered
       below the sensor's native resolution pass the native focal length, e.g. ``disparity_fx=580`` for a
       Kinect v1, or the steps come out too coarse).
    4. **Missing depth**:
       - *projector shadow*: the projector sits ``baseline`` to the side (``projector_side`` +1 = +x, image right,
         as on the Kinect v1); a pixel whose straight line to the projector is blocked by a nearer surface in its
         row gets no pattern and no depth (the band left of objects). ``shadow=False`` turns it off.
       - *discontinuities*: pixels within ``edge_width_px`` of a depth jump (a neighbour more than
         ``edge_jump * z`` away, or a hole; :func:`depth_discontinuities`) are dropped with probability
         ``edge_drop``.
       - *grazing angles*: drop probability ``clip((theta - grazing_start_deg) / (grazing_full_deg -
         grazing_start_deg), 0, 1)``: none below 75 deg, certain from 87 deg (:func:`viewing_angles`).
       - *dark surfaces* (weak infrared return): with ``dark_value`` > 0 and the frame's rgb given, a pixel
         whose luminance (0.299 R + 0.587 G + 0.114 B, of 255) is below ``dark_value`` is dropped with
         probability ``dark_drop * (1 - luminance / dark_value)`` (the darker, the likelier). Off by default.
       - ``random_drop``: independent dropout of any pixel; ``depth_range``: depths outside it become 0.

    Set ``axial=False``, ``quantize=False``, ``lateral_sigma_px=0``, ``shadow=False``, ``edge_drop=0``,
    ``grazing_start_deg=90`` to switch single effects off.
    """

    axial: bool = True
    sigma_a: float = 0.0012
    sigma_b: float = 0.0019
    sigma_z0: float = 0.4
    angle_coeff: float = 0.0001
    max_angle_deg: float = 80.0
    lateral_sigma_px: float = 0.8
    jitter_band_px: int = 1
    quantize: bool = True
    baseline: float = 0.075
    subpixel: int = 8
    disparity_fx: float | None = None
    shadow: bool = True
    projector_side: int = 1
    edge_jump: float = 0.04
    edge_width_px: int = 1
    edge_drop: float = 0.5
    grazing_start_deg: float = 75.0
    grazing_full_deg: float = 87.0
    random_drop: float = 0.0
    dark_value: float = 0.0
    dark_drop: float = 0.9
    depth_range: tuple[float, float] = (0.4, 7.0)

    def __post_init__(self):
        for name in ("sigma_a", "sigma_b", "angle_coeff", "lateral_sigma_px", "edge_jump"):
            _require(getattr(self, name) >= 0, f"KinectNoise.{name} must be >= 0", getattr(self, name))
        _require(0 <= self.dark_value <= 255, "KinectNoise.dark_value must be a luminance in [0, 255]", self.dark_value)
        for name in ("edge_drop", "random_drop", "dark_drop"):
            v = getattr(self, name)
            _require(0 <= v <= 1, f"KinectNoise.{name} must be a probability in [0, 1]", v)
        _require(self.baseline > 0, "KinectNoise.baseline must be > 0 metres", self.baseline)
        _require(int(self.subpixel) >= 1, "KinectNoise.subpixel must be an int >= 1", self.subpixel)
        _require(
            self.disparity_fx is None or self.disparity_fx > 0,
            "KinectNoise.disparity_fx must be > 0",
            self.disparity_fx,
        )
        _require(self.projector_side in (1, -1), "KinectNoise.projector_side must be +1 or -1", self.projector_side)
        _require(
            self.jitter_band_px >= 0 and self.edge_width_px >= 1,
            "KinectNoise.jitter_band_px must be >= 0 and edge_width_px >= 1",
            (self.jitter_band_px, self.edge_width_px),
        )
        _require(
            self.grazing_start_deg >= 90 or 0 <= self.grazing_start_deg < self.grazing_full_deg,
            "KinectNoise needs 0 <= grazing_start_deg < grazing_full_deg (grazing_start_deg >= 90: no grazing loss)",
            (self.grazing_start_deg, self.grazing_full_deg),
        )
        _require(0 <= self.max_angle_deg < 90, "KinectNoise.max_angle_deg must be in [0, 90)", self.max_angle_deg)
        lo, hi = self.depth_range
        _require(0 <= lo < hi, "KinectNoise.depth_range must be (near, far) with 0 <= near < far", self.depth_range)

    def sigma(self, z, theta=0.0) -> np.ndarray:
        """Nguyen's axial std sigma_z(z, theta) in metres (theta in radians, clamped to ``max_angle_deg``)."""
        z = np.asarray(z, np.float64)
        th = np.minimum(np.asarray(theta, np.float64), math.radians(self.max_angle_deg))
        with np.errstate(divide="ignore", invalid="ignore"):
            ang = np.where(z > 0, self.angle_coeff / np.sqrt(np.where(z > 0, z, 1.0)), 0.0)
        return self.sigma_a + self.sigma_b * (z - self.sigma_z0) ** 2 + ang * th**2 / (np.pi / 2 - th) ** 2

    def quantization_step(self, z, fx: float) -> np.ndarray:
        """Local depth step of the disparity grid at z: z^2 / (subpixel * fx * baseline) metres."""
        fx = self.disparity_fx or fx
        return np.asarray(z, np.float64) ** 2 / (self.subpixel * fx * self.baseline)

    def apply(self, depth, K, rng: np.random.Generator, rgb=None) -> np.ndarray:
        """The reading of clean ``depth`` (H, W, m) through ``K``; ``rgb`` (H, W, 3) uint8, for the dark-surface
        loss only (ignored when ``dark_value`` is 0)."""
        depth = check_depth(depth)
        camera, K = K, _check_K(K)
        rng = check_rng(rng)
        H, W = depth.shape
        valid = depth > 0
        fx = float(self.disparity_fx or K[0, 0])
        edges = depth_discontinuities(depth, self.edge_jump, holes=True)

        # 1. lateral jitter near edges (nearest-neighbour resampling of the clean depth)
        z = depth.astype(np.float64)
        if self.lateral_sigma_px > 0 and self.jitter_band_px > 0 and edges.any():
            band = _dilate(edges, self.jitter_band_px) & valid
            vs, us = np.nonzero(band)
            off = np.rint(rng.normal(0.0, self.lateral_sigma_px, (2, vs.size))).astype(np.int64)
            z = z.copy()
            z[vs, us] = depth[np.clip(vs + off[0], 0, H - 1), np.clip(us + off[1], 0, W - 1)]
        theta = viewing_angles(depth, camera)  # through the lens of a CameraIntrinsics with one

        # 2. axial noise; 3. quantization
        if self.axial:
            sig = self.sigma(z, theta)
            if self.quantize:
                q = self.quantization_step(z, fx)
                sig = np.sqrt(np.maximum(sig**2 - q**2 / 12.0, 0.0))
            z = z + rng.standard_normal((H, W)) * sig
        z = np.where(valid & (z > 0), z, 0.0)
        if self.quantize:
            z = disparity_quantize(z.astype(np.float32), fx, self.baseline, int(self.subpixel)).astype(np.float64)

        # 4. missing depth
        drop = np.zeros((H, W), bool)
        if self.shadow:
            drop |= _projector_shadow(depth, fx * self.baseline, self.projector_side)
        if self.edge_drop > 0 and edges.any():
            near_edge = _dilate(edges, self.edge_width_px - 1) & valid
            drop |= near_edge & (rng.random((H, W)) < self.edge_drop)
        if self.grazing_start_deg < 90:
            t0, t1 = math.radians(self.grazing_start_deg), math.radians(self.grazing_full_deg)
            p = np.clip((theta - t0) / (t1 - t0), 0.0, 1.0)
            drop |= rng.random((H, W)) < p
        if self.random_drop > 0:
            drop |= rng.random((H, W)) < self.random_drop
        if self.dark_value > 0:
            drop |= _dark_drop(rgb, (H, W), self.dark_value, self.dark_drop, rng)
        lo, hi = self.depth_range
        drop |= (z < lo) | (z > hi)
        return _finish(np.where(drop, 0.0, z), valid)


def _dark_drop(rgb, shape: tuple[int, int], dark_value: float, dark_drop: float, rng) -> np.ndarray:
    """(H, W) bool: pixels lost on dark surfaces (:class:`KinectNoise`, "dark surfaces")."""
    if rgb is None:
        raise ConfigError("KinectNoise.dark_value > 0 needs the frame's rgb (DepthSensor.read passes it)")
    rgb = np.asarray(rgb)
    if rgb.shape != (*shape, 3):
        raise ConfigError(f"expected rgb of shape {(*shape, 3)} beside the depth, found {rgb.shape}")
    lum = rgb[..., 0] * 0.299 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114
    p = dark_drop * np.clip(1.0 - lum / dark_value, 0.0, 1.0)
    return rng.random(shape) < p


def _projector_shadow(depth: np.ndarray, fb: float, side: int) -> np.ndarray:
    """(H, W) bool: valid pixels the projector (offset ``side * b`` along x, ``fb = fx*b``) cannot see.

    The projector sees the point of pixel (u, z) at column ``u - fb/z`` (projector at +x). The line from that
    point to the projector projects onto the same row, to the right; it is blocked when a pixel further right maps
    to a projector column at or left of it: ``shadow = (u - fb/z) >= min over u' > u of (u' - fb/z')``.
    """
    d = depth if side > 0 else depth[:, ::-1]
    H, W = d.shape
    valid = d > 0
    u = np.arange(W, dtype=np.float64)[None, :]
    with np.errstate(divide="ignore"):
        xp = np.where(valid, u - fb / np.where(valid, d, 1.0), np.inf)
    m = np.minimum.accumulate(xp[:, ::-1], axis=1)[:, ::-1]
    right = np.full((H, W), np.inf)
    right[:, :-1] = m[:, 1:]
    shadow = valid & (xp >= right)
    return shadow if side > 0 else shadow[:, ::-1]


@dataclass(frozen=True)
class ThesisNoise:
    """Parameters of the thesis' spatially varying depth noise and blur (Section 4.4); the fields are keywords
    of :func:`thesis_noise` and :func:`heavy_noise`.

    - A smooth random strength field a(x) in [0, ``max_amplitude``] (white noise on a coarse grid of about
      ``field_cells`` values across the image, bicubically upsampled, min-max normalized so that every image spans
      the whole range 0 .. max) scales per-pixel noise: ``n = a(x) * U(-1, 1)`` for ``distribution="uniform"``
      (the default: |n| <= 7 mm, so neighbours on a plane differ by at most 14 mm, the thesis' own statement;
      local std a(x)/sqrt(3)), or ``n = a(x) * N(0, 1)`` for ``"gaussian"`` (local std a(x)).
    - A blur of the noisy depth: an edge-aware Gaussian (sigma ``blur_sigma_px``, truncated at 2.5 sigma), blended
      with the unblurred value by a second smooth field in [0, ``max_blur``]. It only averages pixels of the same
      smooth surface: it is skipped within the kernel radius of a discontinuity (a jump over ``edge_jump * z`` in
      the clean depth) or a hole, so it never fills holes or creates depths between an object and the background.
      Blurring only averages noisy values, so it never increases |noise|.
    - Both fields are redrawn on every call: the strength changes across the image and over time.
    """

    max_amplitude: float = 0.007
    distribution: str = "uniform"
    field_cells: float = 4.0
    blur_sigma_px: float = 1.0
    max_blur: float = 1.0
    edge_jump: float = 0.04

    def __post_init__(self):
        _require(self.max_amplitude >= 0, "ThesisNoise.max_amplitude must be >= 0 metres", self.max_amplitude)
        if self.distribution not in ("uniform", "gaussian"):
            raise unknown("thesis noise distribution", self.distribution, ("uniform", "gaussian"))
        _require(self.field_cells >= 1, "ThesisNoise.field_cells must be >= 1", self.field_cells)
        _require(self.blur_sigma_px >= 0, "ThesisNoise.blur_sigma_px must be >= 0", self.blur_sigma_px)
        _require(0 <= self.max_blur <= 1, "ThesisNoise.max_blur must be in [0, 1]", self.max_blur)
        _require(self.edge_jump > 0, "ThesisNoise.edge_jump must be > 0", self.edge_jump)

    @property
    def max_sigma(self) -> float:
        """Largest local std of the noise term before blurring (metres)."""
        return self.max_amplitude / math.sqrt(3.0) if self.distribution == "uniform" else self.max_amplitude

    def apply(self, depth, K, rng: np.random.Generator) -> np.ndarray:
        depth = check_depth(depth)
        _check_K(K)
        rng = check_rng(rng)
        H, W = depth.shape
        valid = depth > 0
        amp = self.max_amplitude * _smooth_field((H, W), self.field_cells, rng).astype(np.float64)
        if self.distribution == "uniform":
            e = rng.uniform(-1.0, 1.0, (H, W))
        else:
            e = rng.standard_normal((H, W))
        noisy = np.where(valid, depth + amp * e, 0.0)
        blend = self.max_blur * _smooth_field((H, W), self.field_cells, rng).astype(np.float64)
        r = int(math.ceil(2.5 * self.blur_sigma_px))
        if r > 0 and self.max_blur > 0:
            m = valid.astype(np.float64)
            k = 2 * r + 1
            num = cv2.GaussianBlur(noisy * m, (k, k), self.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
            den = cv2.GaussianBlur(m, (k, k), self.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
            ok = valid & ~_dilate(depth_discontinuities(depth, self.edge_jump, holes=True), r) & (den > 0)
            blurred = np.where(ok, num / np.where(den > 0, den, 1.0), noisy)
            noisy = np.where(ok, blend * blurred + (1.0 - blend) * noisy, noisy)
        return _finish(noisy, valid)


THESIS_NOISE = ThesisNoise()
HEAVY_NOISE = ThesisNoise(max_amplitude=0.060, blur_sigma_px=2.0)


# --------------------------------------------------------------------------------------------------------------
# public depth API
# --------------------------------------------------------------------------------------------------------------


def depth_noise_model(model: str, **params):
    """The parameter object of a depth noise model (``None`` for ``"none"``), with ``params`` overriding defaults."""
    if model == "none":
        if params:
            raise ConfigError(f"depth noise model 'none' takes no parameters; got {', '.join(sorted(params))}")
        return None
    if model == "kinect":
        return _build(KinectNoise, params)
    if model == "kinect_holes":
        return _build(KinectNoise, {**KINECT_HOLES, **params})
    if model == "thesis":
        return _build(ThesisNoise, params)
    if model == "heavy":
        return _build(ThesisNoise, {**dataclasses.asdict(HEAVY_NOISE), **params})
    raise unknown("depth noise model", model, DEPTH_NOISE_MODELS)


def no_noise(depth, K=None, rng=None) -> np.ndarray:
    """An unchanged float32 copy of the depth image (model ``"none"``)."""
    return np.array(check_depth(depth), dtype=np.float32, copy=True)


def kinect_noise(depth, K, rng: np.random.Generator, **params) -> np.ndarray:
    """Structured-light (Kinect v1) noise; keywords and formulas: :class:`KinectNoise`."""
    return _build(KinectNoise, params).apply(depth, K, rng)


def thesis_noise(depth, K, rng: np.random.Generator, **params) -> np.ndarray:
    """The thesis' spatially varying noise (0 .. 7 mm) and blur; keywords: :class:`ThesisNoise`."""
    return _build(ThesisNoise, params).apply(depth, K, rng)


def heavy_noise(depth, K, rng: np.random.Generator, **params) -> np.ndarray:
    """The thesis' heavy setting: noise 0 .. 60 mm, blur sigma 2 px; keywords: :class:`ThesisNoise`."""
    return depth_noise_model("heavy", **params).apply(depth, K, rng)


def apply_depth_noise(depth, K, model: str, rng: np.random.Generator, **params) -> np.ndarray:
    """Apply depth noise ``model`` (one of :data:`DEPTH_NOISE_MODELS`) to a float32 depth image in metres.

    Returns a new float32 array of the same shape, 0 where a measurement is missing, never NaN; ``depth`` is not
    modified. ``params`` override the model's defaults (see :class:`KinectNoise`, :class:`ThesisNoise`).
    """
    return _apply_noise(depth_noise_model(model, **params), depth, K, rng)


def _apply_noise(noise, depth, K, rng: np.random.Generator, rgb=None) -> np.ndarray:
    """``noise`` (a parameter object of :func:`depth_noise_model`, None for "none") applied to ``depth``; ``rgb``
    for the models that read it (the Kinect model's dark surfaces)."""
    if noise is None:
        _check_K(K)
        return no_noise(depth)
    if isinstance(noise, KinectNoise):
        return noise.apply(depth, K, rng, rgb)
    return noise.apply(depth, K, rng)


def cut_to_range(depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """Set (H, W) float32 ``depth`` (m) to 0 = no measurement outside [near, far], in place; returns it.

    The one range cut: the renderer's clean depth and every :class:`DepthSensor` reading go through it.
    """
    depth[(depth < near) | (depth > far)] = 0.0
    return depth


class DepthSensor:
    """A depth camera: the noise model ``noise`` (one of :data:`DEPTH_NOISE_MODELS`, ``params`` overriding its
    defaults, see :class:`KinectNoise`, :class:`ThesisNoise`) and the range [``near``, ``far``] metres outside
    which it measures nothing (0).

    ``read(frame, rng)`` returns a new frame (``dataclasses.replace``) whose depth is the sensor's reading of the
    frame's clean depth: noise first (all randomness from ``rng``; "none" draws nothing), then the range cut.
    The frame passed in is unchanged, so its clean depth stays available.
    """

    def __init__(self, noise: str = "none", *, near: float, far: float, **params):
        near, far = float(near), float(far)
        if not (math.isfinite(near) and math.isfinite(far) and 0 <= near < far):
            raise ConfigError(f"expected a sensor range 0 <= near < far metres, found near={near}, far={far}")
        self.noise, self.near, self.far = noise, near, far
        self.model = depth_noise_model(noise, **params)

    def __repr__(self) -> str:
        return f"DepthSensor({self.noise!r}, near={self.near}, far={self.far})"

    def measure(self, depth, K, rng: np.random.Generator, rgb=None) -> np.ndarray:
        """(H, W) float32 reading (m, 0 = none) of a clean depth image seen through ``K`` (3x3, or intrinsics)
        (``rgb``: the colour image, for models that lose depth on dark surfaces)."""
        return cut_to_range(_apply_noise(self.model, depth, K, rng, rgb), self.near, self.far)

    def read(self, frame, rng: np.random.Generator):
        """A copy of ``frame`` (any dataclass with ``depth`` and ``camera.K``, ``rgb`` if it has one) with the
        sensor's depth reading; incidence angles through the lens of ``camera.intrinsics`` when it has one."""
        camera = getattr(frame.camera, "intrinsics", None) or frame.camera.K
        return dataclasses.replace(frame, depth=self.measure(frame.depth, camera, rng,
                                                             getattr(frame, "rgb", None)))


def depth_noise_sigma(model: str, z, theta=0.0, fx: float | None = None, **params) -> np.ndarray:
    """Expected axial standard deviation (metres) that ``model`` adds at depth ``z`` (array-like, metres).

    - ``"none"``: 0.
    - ``"kinect"``: Nguyen's sigma_z(z, theta) (see :class:`KinectNoise`), which the model reproduces including
      quantization; with ``fx`` given and quantization on, ``max(sigma_z, q(z)/sqrt(12))`` where the disparity
      step q(z) is too coarse to be compensated. ``theta`` (radians) is the angle of normal to viewing ray.
    - ``"thesis"`` / ``"heavy"``: the largest local std of the spatially varying noise before blurring,
      independent of z: max_amplitude/sqrt(3) for the default uniform noise (4.0 mm / 34.6 mm), max_amplitude for
      ``distribution="gaussian"``. Every pixel's change is bounded by max_amplitude (7 mm / 60 mm).
    """
    z = np.asarray(z, np.float64)
    noise = depth_noise_model(model, **params)
    if noise is None:
        return np.zeros_like(z)
    if isinstance(noise, KinectNoise):
        s = noise.sigma(z, theta) if noise.axial else np.zeros_like(z)
        if noise.quantize and (fx is not None or noise.disparity_fx is not None):
            s = np.maximum(s, noise.quantization_step(z, fx or noise.disparity_fx) / math.sqrt(12.0))
        return s
    return np.full_like(z, noise.max_sigma)
