"""Pose estimators: ``estimator(detections, depth, camera) -> list[PoseEstimate]`` (one per detection, in order).

- ``MaskPose``: the thesis' baseline: the centroid of the back-projected masked depth, shifted by ``offset`` (m)
  away from the camera along the viewing ray through the centroid, to correct the bias of a visible-surface
  centroid towards the camera (the thesis used a z offset of 2-3 cm, Table 4.4). Position only. With
  ``bias="ray_class"`` the shift is instead derived per class from the model's geometry (the mean distance,
  along the view direction, from the centroid of the visible model surface to the model origin; see
  :func:`class_ray_offset`), and ``offset`` is added on top.
- ``MeshPose``: full 6D pose by rigid coherent point drift (fixed scale, outlier weight ``w``) of the class
  model's camera-facing points to the observed points, from many initial rotations (the class's stable resting
  poses on the table, whose normal is known from ``camera.T_world_cam``, times a set of yaws, plus generic
  rotations), pruned by a fit score, then a point-to-plane ICP polish; batched over all instances and initial
  rotations of a frame in one numpy or torch call (see :mod:`tablesim.perception.registration`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tablesim.catalog import load_catalog
from tablesim.errors import ConfigError
from tablesim.geometry import make_pose, rot_z
from tablesim.lens import backproject
from tablesim.perception import registration as reg
from tablesim.perception.pointcloud import (
    depth_noise_level,
    downsample_to,
    mask_points_without_outliers,
    remove_statistical_outliers,
    smooth_masked_depth,
)
from tablesim.perception.types import Detection, PoseEstimate

MIN_POINTS = 10


# ------------------------------------------------------------------------------------------------ mask pose


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = math.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)


def visible_points(points: np.ndarray, normals: np.ndarray, view: np.ndarray, cell: float) -> np.ndarray:
    """(n,) bool: model points seen by an orthographic camera looking along unit ``view`` (model frame):
    front-facing normals and, per ``cell``-sized pixel of the image plane, within ``cell`` of the nearest."""
    view = view / np.linalg.norm(view)
    a = np.cross(view, [1.0, 0.0, 0.0] if abs(view[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(view, a)
    front = normals @ view < 0
    depth = points @ view
    keys = np.floor(points @ a / cell).astype(np.int64) * 100003 + np.floor(points @ b / cell).astype(np.int64)
    zmin = {}
    for k, z in zip(keys[front], depth[front]):
        if z < zmin.get(k, np.inf):
            zmin[k] = z
    near = np.array([z <= zmin.get(k, -np.inf) + cell for k, z in zip(keys, depth)])
    return front & near


def class_ray_offset(cls, n_views: int = 200) -> float:
    """Mean distance (m), along the view direction, from the centroid of the visible model surface to the
    model origin, over ``n_views`` directions on the upper half of the sphere around the class's stable poses
    (a camera above a table), weighted by the stable-pose probabilities. Positive: the origin lies behind."""
    cached = _RAY_OFFSETS.get(cls.name)
    if cached is not None and cached[0] is cls:
        return cached[1]
    pts, nrm = np.asarray(cls.model_points), np.asarray(cls.model_normals)
    spacing = math.sqrt(cls.mesh.area / len(pts))
    dirs = _fibonacci_sphere(2 * n_views)
    dirs = dirs[dirs[:, 2] < -0.2]  # looking down on the table (rest frame z up), at least ~12 degrees
    total, weight = 0.0, 0.0
    for T, p in zip(cls.stable_poses, cls.stable_probs):
        R = T[:3, :3]
        for d in dirs:
            v = R.T @ d  # view direction in the model frame
            vis = visible_points(pts, nrm, v, 1.5 * spacing)
            if vis.sum() < 3:
                continue
            total += p * float(-(pts[vis].mean(axis=0) @ v))
            weight += p
    value = total / weight if weight > 0 else 0.0
    _RAY_OFFSETS[cls.name] = (cls, value)
    return value


_RAY_OFFSETS: dict[str, tuple[object, float]] = {}


class MaskPose:
    """Centroid of the masked depth points (+ ``offset`` m along the viewing ray); position only.

    ``bias="ray_class"`` adds a per-class shift along the ray (:func:`class_ray_offset`); ``catalog`` is the
    class catalog to look labels up in (default: tablesim's).
    """

    name = "mask_pose"

    def __init__(self, offset: float = 0.0, bias: str = "none", catalog=None):
        if bias not in ("none", "ray_class"):
            raise ConfigError(f"expected bias 'none' or 'ray_class', found {bias!r}")
        self.offset = float(offset)
        self.bias = bias
        self._catalog = catalog

    def _shift(self, label: str) -> float:
        if self.bias == "none":
            return self.offset
        if self._catalog is None:

            self._catalog = load_catalog()
        return self.offset + class_ray_offset(self._catalog.get(label))

    def __call__(self, detections: list[Detection], depth: np.ndarray, camera) -> list[PoseEstimate]:
        out = []
        for k, det in enumerate(detections):
            pts = backproject(depth, camera.intrinsics, det.mask)  # through the lens, if it has distortion
            if len(pts) < MIN_POINTS:
                out.append(PoseEstimate(det.label, det.category_id, np.eye(4), 0.0, k, False, "too_few_points"))
                continue
            c = pts.mean(axis=0)
            c = c + self._shift(det.label) * c / np.linalg.norm(c)
            out.append(PoseEstimate(det.label, det.category_id, make_pose(None, c), det.score, k, False))
        return out


# ------------------------------------------------------------------------------------------------ mesh pose


def _octahedral_rotations() -> np.ndarray:
    """The 24 rotations of the cube (signed permutation matrices with det +1)."""
    out = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        for signs in np.ndindex(2, 2, 2):
            R = np.zeros((3, 3))
            for i, (j, s) in enumerate(zip(perm, signs)):
                R[i, j] = -1.0 if s else 1.0
            if np.linalg.det(R) > 0:
                out.append(R)
    return np.array(out)


def _sym_distance(cls, Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (rad) between two rotations modulo the class's symmetries (continuous: the axis direction)."""
    S = np.asarray(cls.symmetries_discrete)[:, :3, :3]
    if len(cls.symmetries_continuous) >= 2:
        return 0.0
    if cls.symmetries_continuous:
        axis = np.asarray(cls.symmetries_continuous[0][0], dtype=np.float64)
        a = Ra @ axis
        b = (Rb @ S @ axis).reshape(-1, 3)
        return float(np.arccos(np.clip(b @ a, -1.0, 1.0)).min())
    M = np.einsum("ij,skj->sik", Ra, Rb @ S)  # Ra (Rb S)^T
    c = (np.trace(M, axis1=1, axis2=2) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)).min())


def points_depth_image(clouds: list[np.ndarray], pixel: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """A virtual pinhole depth image (nearest z per pixel, 0 = empty) of camera-frame points and its K, with
    pixels about ``pixel`` m wide at the points' median depth."""
    P = np.concatenate(clouds)
    P = P[P[:, 2] > 1e-3]
    f = float(np.median(P[:, 2])) / pixel
    uv = P[:, :2] / P[:, 2:3] * f
    lo = uv.min(axis=0) - 5
    size = np.minimum(np.ceil(uv.max(axis=0) - lo + 5).astype(int), 4000)
    K = np.array([[f, 0.0, -lo[0]], [0.0, f, -lo[1]], [0.0, 0.0, 1.0]])
    ui = np.clip(np.rint(uv[:, 0] - lo[0]).astype(int), 0, size[0] - 1)
    vi = np.clip(np.rint(uv[:, 1] - lo[1]).astype(int), 0, size[1] - 1)
    flat = np.full(size[0] * size[1], np.inf)
    np.minimum.at(flat, vi * size[0] + ui, P[:, 2])
    flat[np.isinf(flat)] = 0.0
    return flat.reshape(size[1], size[0]), K


@dataclass
class _ClassModel:
    cls: object
    Yc: np.ndarray  # coarse model points (m, 3) and normals
    Nc: np.ndarray
    Yf: np.ndarray  # fine model points
    Nf: np.ndarray
    R_world: np.ndarray  # (h, 3, 3) initial rotations R_world_obj


def _class_model(cls, n_coarse: int, n_fine: int, yaws: int, generic: bool) -> _ClassModel:
    pts, nrm = np.asarray(cls.model_points), np.asarray(cls.model_normals)

    def sub(n):
        idx = np.linspace(0, len(pts) - 1, min(n, len(pts))).round().astype(int)
        return pts[idx], nrm[idx]

    Yc, Nc = sub(n_coarse)
    Yf, Nf = sub(n_fine)
    cands = [rot_z(2 * math.pi * j / yaws) @ T[:3, :3] for T in cls.stable_poses for j in range(yaws)]
    if generic:
        cands += list(_octahedral_rotations())
    keep: list[np.ndarray] = []
    min_sep = 0.6 * 2 * math.pi / yaws
    for R in cands:
        if all(_sym_distance(cls, R, K) > min_sep for K in keep):
            keep.append(R)
    return _ClassModel(cls, Yc, Nc, Yf, Nf, np.array(keep))


def _evenly(a: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` rows of ``a`` at even strides."""
    return a if len(a) <= n else a[np.linspace(0, len(a) - 1, n).round().astype(int)]


def _best_per_owner(cost: np.ndarray, owner: np.ndarray, n: int, keep: int) -> np.ndarray:
    """Indices of the ``keep`` lowest-cost hypotheses of each of the ``n`` owners (ties: the earlier first)."""
    sel = []
    for i in range(n):
        idx = np.flatnonzero(owner == i)
        sel += list(idx[np.argsort(cost[idx], kind="stable")[:keep]])
    return np.array(sel, dtype=np.int64)


@dataclass
class _Instance:
    k: int
    det: Detection
    model: _ClassModel
    coarse: np.ndarray
    fine: np.ndarray
    noise: float = 0.0  # estimated depth noise std (m) left in the points (after any smoothing)


class MeshPose:
    """6D pose by rigid CPD of the class model to the masked depth, then point-to-plane ICP.

    Parameters: ``catalog`` (default tablesim's), ``backend`` "numpy" or "torch" (``device`` for torch: default
    CUDA when present), ``dtype`` of the computation, ``w`` the CPD outlier weight, ``yaws`` per stable pose,
    ``generic`` adds the 24 cube rotations as initial rotations (for objects not resting in a stable pose),
    ``schedule`` the coarse CPD's successive halving: ``(iterations, hypotheses kept per instance)`` per stage,
    point budgets ``n_coarse``/``n_fine`` (observed) and ``m_coarse``/``m_fine`` (model), ``fine_cpd_iters`` and
    ``icp_iters`` of the fine stage, ``min_points`` below which the status is "too_few_points", and the
    statistical outlier removal's ``outlier_k`` neighbours and ``outlier_ratio`` (std multiples; over each
    point's pixel window for depth images, :func:`~tablesim.perception.pointcloud.mask_points_without_outliers`,
    with a KD-tree for point clouds). ``n_first``/``m_first``: the first halving round's point budgets (even
    subsets of the coarse observed and model points; 0: the coarse sets), for ranking all initial rotations;
    ``icp_half``: the first ICP iterations (of ``icp_iters``) run on every other fine observed point.

    Speed (issue 22 item 8, ``tools/bench_pose.py``): the registration keeps float32 out of subnormal numbers,
    lets only the visible model points into the CPD E-step and the nearest-point search, forms each (B, M, N)
    array once (the nearest-point scores too, as one augmented product), finds the visible points from ``n . y``
    and one small product per iteration, and rotates large numpy batches by a polar iteration instead of batched
    SVDs. Of the search, only the first round's points (48 observed, 128 model instead of 80 / 192), the fine
    CPD (3 iterations instead of 4) and the first 5 ICP iterations' points (half) were cut: these kept the ADD-S
    AUC of thesis scenes, clean and heavy noise, within 0.05 and the demo set's BOP AR (it rose); fewer coarse
    points in the later round, a shorter schedule or fewer ICP iterations cost the jug's AUC, BOP AR_MSSD /
    AR_MSPD or a synthetic case with 20 % outliers, depending on the cut.

    Noisy depth (``__call__`` only): when the estimated noise std inside a mask (:func:`depth_noise_level`) is
    above ``denoise_above`` (m; 0 switches this off), the masked depth is smoothed first by a local linear fit
    over a (2r+1)^2 window, ``r = ceil((sigma / denoise_target - 1) / 2)`` at most ``denoise_max_radius``, and the
    fit score reads the smoothed depth too. Clean and Kinect-like depth (sigma of a few mm) are left alone; the
    thesis' heavy noise (up to 60 mm) gets r = 1..3, which averages the noise down roughly (2r+1) times.
    """

    name = "mesh_pose"
    has_rotation = True

    def __init__(self, catalog=None, backend: str = "numpy", device: str | None = None, dtype: str = "float32",
                 w: float = 0.1, yaws: int = 6, generic: bool = True,
                 schedule: tuple[tuple[int, int], ...] = ((4, 8), (8, 2)), n_coarse: int = 80,
                 n_fine: int = 250, m_coarse: int = 192, m_fine: int = 600, fine_cpd_iters: int = 3,
                 icp_iters: int = 10, min_points: int = 30, outlier_k: int = 8, outlier_ratio: float = 2.0,
                 denoise_above: float = 0.004, denoise_target: float = 0.004, denoise_max_radius: int = 6,
                 n_first: int = 48, m_first: int = 128, icp_half: int = 5):
        if catalog is None:

            catalog = load_catalog()
        if not 0.0 <= w < 1.0:
            raise ConfigError(f"expected the outlier weight w in [0, 1), found {w!r}")
        self.catalog = catalog
        self.bk = reg.Backend(backend, device, dtype)
        self.w, self.yaws, self.generic = float(w), int(yaws), bool(generic)
        self.schedule = tuple((int(i), int(k)) for i, k in schedule)
        self.n_coarse, self.n_fine, self.m_coarse, self.m_fine = n_coarse, n_fine, m_coarse, m_fine
        self.fine_cpd_iters, self.icp_iters = fine_cpd_iters, icp_iters
        self.min_points, self.outlier_k, self.outlier_ratio = min_points, outlier_k, outlier_ratio
        self.denoise_above, self.denoise_target = float(denoise_above), float(denoise_target)
        self.denoise_max_radius = int(denoise_max_radius)
        self._models: dict[str, _ClassModel] = {}
        self.n_first, self.m_first = int(n_first), int(m_first)
        self.icp_half = int(icp_half)
        #: after each call, per input: the camera-frame initial rotation the returned pose's hypothesis started
        #: from (None where too few points), e.g. to start a reference registration from the same place
        self.last_initial_rotations: list[np.ndarray | None] = []

    def model(self, label: str) -> _ClassModel:
        """The cached per-class data (model point subsets, initial rotations); built on first use."""
        m = self._models.get(label)
        if m is None:
            m = _class_model(self.catalog.get(label), self.m_coarse, self.m_fine, self.yaws, self.generic)
            self._models[label] = m
        return m

    def warmup(self, labels=None) -> None:
        """Build the per-class data now (e.g. before timing), for ``labels`` or every class."""
        for label in labels if labels is not None else self.catalog.names:
            self.model(label)

    # -------------------------------------------------------------------------------------------- stages
    def prepare(self, det: Detection, depth: np.ndarray, K: np.ndarray, k: int,
                smoothed: np.ndarray | None = None, dist=()) -> _Instance | None:
        """Back-project, clean and downsample one detection's points; None when too few remain.

        When the depth inside the mask is noisy (:func:`depth_noise_level` above ``denoise_above``) it is first
        smoothed by a masked local linear fit whose window grows with the noise (aiming at ``denoise_target``,
        radius at most ``denoise_max_radius``); the smoothed pixels are also written into ``smoothed`` (a depth
        image the fit score then reads) when given."""
        sigma = depth_noise_level(depth, det.mask) if self.denoise_above > 0 else 0.0
        if sigma > self.denoise_above:
            r = int(min(self.denoise_max_radius, math.ceil((sigma / self.denoise_target - 1.0) / 2.0)))
            depth = smooth_masked_depth(depth, det.mask, r)
            if smoothed is not None:
                sel = np.asarray(det.mask, dtype=bool) & (depth > 0)
                smoothed[sel] = depth[sel]
            sigma = sigma / (2 * r + 1)
        pts = mask_points_without_outliers(depth, K, det.mask, self.outlier_k, self.outlier_ratio, dist=dist)
        inst = self._instance(det, pts, k, remove_outliers=False)
        if inst is not None:
            inst.noise = sigma
        return inst

    def _instance(self, det: Detection, pts: np.ndarray, k: int, remove_outliers: bool = True) -> _Instance | None:
        model = self.model(det.label)
        if len(pts) < self.min_points:
            return None
        if remove_outliers:
            pts, _ = remove_statistical_outliers(pts, self.outlier_k, self.outlier_ratio)
        if len(pts) < self.min_points:
            return None
        d = model.cls.diameter
        return _Instance(k, det, model, downsample_to(pts, self.n_coarse, d), downsample_to(pts, self.n_fine, d))

    def _pack(self, clouds: list[np.ndarray], models: list[tuple[np.ndarray, np.ndarray]], owner: np.ndarray):
        """The padded batch arrays of the hypotheses ``owner`` (indices into the per-instance ``clouds`` and
        ``models``): each instance's arrays are padded once, then repeated by indexing."""
        N = max(len(c) for c in clouds)
        M = max(len(y) for y, _ in models)
        X, xw = np.zeros((len(clouds), N, 3)), np.zeros((len(clouds), N))
        Y, Yn, yw = np.zeros((len(clouds), M, 3)), np.zeros((len(clouds), M, 3)), np.zeros((len(clouds), M))
        for b, (c, (y, n)) in enumerate(zip(clouds, models)):
            X[b, : len(c)], xw[b, : len(c)] = c, 1.0
            X[b, len(c):] = c[0]
            Y[b, : len(y)], Yn[b, : len(y)], yw[b, : len(y)] = y, n, 1.0
        return tuple(self.bk.asarray(a[owner]) for a in (X, xw, Y, Yn, yw))

    def __call__(self, detections: list[Detection], depth: np.ndarray, camera) -> list[PoseEstimate]:
        """One ``PoseEstimate`` per detection (status "too_few_points" when its mask has too little depth)."""
        K = camera.K
        depth = np.asarray(depth)
        insts, out = [], [None] * len(detections)
        self.last_initial_rotations = [None] * len(detections)
        smoothed = depth.copy()
        for k, det in enumerate(detections):
            inst = self.prepare(det, depth, K, k, smoothed, camera.intrinsics.dist)
            if inst is None:
                out[k] = PoseEstimate(det.label, det.category_id, np.eye(4), 0.0, k, True, "too_few_points")
            else:
                insts.append(inst)
        if insts:
            for inst, (T, score, status) in zip(insts, self._estimate(insts, smoothed, K, camera.T_world_cam,
                                                                        camera.intrinsics.dist)):
                det = inst.det
                out[inst.k] = PoseEstimate(det.label, det.category_id, T, score, inst.k, True, status)
        return out

    def estimate_points(self, labels: list[str], clouds: list[np.ndarray], T_world_cam: np.ndarray | None = None,
                        remove_outliers: bool = True) -> list[PoseEstimate]:
        """Poses from camera-frame point clouds (n_i, 3) directly (no depth image, so no measured background:
        the fit score's free-space term uses a z-buffer of the points themselves, :func:`points_depth_image`; no
        depth smoothing, as there is no pixel grid).
        ``T_world_cam`` gives the table's up direction (world z); without it the stable poses are taken as if
        the camera's -y axis pointed up. Statuses and ordering as ``__call__``."""
        T_world_cam = np.asarray(T_world_cam if T_world_cam is not None else make_pose(np.diag([1.0, -1.0, -1.0])))
        insts, out = [], [None] * len(labels)
        self.last_initial_rotations = [None] * len(labels)
        for k, (label, pts) in enumerate(zip(labels, clouds)):
            cls = self.catalog.get(label)
            det = Detection(label, cls.category_id, 1.0, np.zeros((1, 1), bool))
            inst = self._instance(det, np.asarray(pts, dtype=np.float64).reshape(-1, 3), k, remove_outliers)
            if inst is None:
                out[k] = PoseEstimate(label, cls.category_id, np.eye(4), 0.0, k, True, "too_few_points")
            else:
                insts.append(inst)
        if insts:
            depth, K = points_depth_image([inst.fine for inst in insts])
            for inst, (T, score, status) in zip(insts, self._estimate(insts, depth, K, T_world_cam)):
                out[inst.k] = PoseEstimate(inst.det.label, inst.det.category_id, T, score, inst.k, True, status)
        return out

    def _estimate(self, insts: list[_Instance], depth, K, T_world_cam: np.ndarray, dist=()):
        """Every instance's hypotheses in one batch, each problem centred on its observed centroid ``c``
        (X - c, t - c, camera centre at -c) for well-conditioned distances; the fit score's free-space test
        projects through the lens ``dist`` (OpenCV's coefficients, none: K alone)."""
        bk = self.bk
        R_cam_world = np.asarray(T_world_cam)[:3, :3].T
        Dimg = None if depth is None else bk.asarray(depth)
        owner, R0, t0 = [], [], []
        for i, inst in enumerate(insts):
            Rs = R_cam_world[None] @ inst.model.R_world
            c = inst.coarse.mean(axis=0)
            # translation: the centroid of the model points facing the camera onto the observed centroid
            front = (Rs.swapaxes(1, 2) @ c) @ inst.model.Nc.T < 0  # (R n) . c = n . (R^T c)
            mu = np.einsum("hm,mj->hj", front, inst.model.Yc) / np.maximum(front.sum(1), 1)[:, None]
            R0.append(Rs)
            t0.append(-np.einsum("hij,hj->hi", Rs, mu))  # centred: c is subtracted
            owner += [i] * len(Rs)
        owner = np.array(owner)
        R0 = np.concatenate(R0)
        hyp = np.arange(len(owner))  # which initial rotation each surviving hypothesis started from
        centre = np.array([inst.coarse.mean(axis=0) for inst in insts])
        R, t = bk.asarray(R0), bk.asarray(np.concatenate(t0))
        s2 = None
        # ---- coarse CPD with successive halving: all hypotheses a few iterations, then the best ones on
        for stage, (iters, keep) in enumerate(self.schedule):
            if stage == 0 and self.n_first:  # the first round on even subsets of the coarse points
                first = [_evenly(inst.coarse, self.n_first) - c for inst, c in zip(insts, centre)]
                X, xw, Y, Yn, yw = self._pack(first, [(_evenly(inst.model.Yc, self.m_first),
                                                       _evenly(inst.model.Nc, self.m_first)) for inst in insts], owner)
            else:
                X, xw, Y, Yn, yw = self._pack([inst.coarse - c for inst, c in zip(insts, centre)],
                                              [(inst.model.Yc, inst.model.Nc) for inst in insts], owner)
            eye = bk.asarray(-centre[owner])
            R, t, s2 = reg.cpd_rigid(bk, X, xw, Y, Yn, yw, R, t, self.w, iters, s2=s2, eye=eye)
            inl, viol = reg.fit_scores(bk, X, xw, Y, Yn, yw, R, t, Dimg, K, tau=0.006, eye=eye, dist=dist)
            sel = _best_per_owner(bk.numpy(1.0 - inl + viol), owner, len(insts), keep)
            owner, hyp = owner[sel], hyp[sel]
            sel_t = bk.asindex(sel)
            R, t, s2 = R[sel_t], t[sel_t], s2[sel_t]
        # ---- fine: CPD on more points, point-to-plane ICP, final score
        X, xw, Y, Yn, yw = self._pack([inst.fine - c for inst, c in zip(insts, centre)],
                                      [(inst.model.Yf, inst.model.Nf) for inst in insts], owner)
        eye = bk.asarray(-centre[owner])
        if self.fine_cpd_iters:
            R, t, s2 = reg.cpd_rigid(bk, X, xw, Y, Yn, yw, R, t, self.w, self.fine_cpd_iters, s2=s2, eye=eye)
        h = min(self.icp_half, self.icp_iters)
        if h:  # the first iterations on every other observed point
            R, t, _ = reg.icp_point_to_plane(bk, X[:, ::2], xw[:, ::2], Y, Yn, yw, R, t, h, eye=eye,
                                             total=self.icp_iters)
        R, t, step = reg.icp_point_to_plane(bk, X, xw, Y, Yn, yw, R, t, self.icp_iters - h, eye=eye, first=h,
                                            total=self.icp_iters)
        inl, viol = reg.fit_scores(bk, X, xw, Y, Yn, yw, R, t, Dimg, K, tau=0.004, eye=eye, dist=dist)
        inl, viol, step = bk.numpy(inl), bk.numpy(viol), bk.numpy(step)
        cost = 1.0 - inl + viol
        Rn, tn = bk.numpy(R), bk.numpy(t) + centre[owner]
        results = []
        for i in range(len(insts)):
            idx = np.flatnonzero(owner == i)
            b = idx[np.argmin(cost[idx])]
            T = make_pose(Rn[b], tn[b])
            self.last_initial_rotations[insts[i].k] = R0[hyp[b]]
            score = float(np.clip(inl[b] - viol[b], 0.0, 1.0))
            ok = inl[b] >= 0.3 and viol[b] <= 0.3 and step[b] < 5e-2
            results.append((T, score, "ok" if ok else "did_not_converge"))
        return results

