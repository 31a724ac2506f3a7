"""The BOP 19 pose metrics (VSD, MSSD, MSPD) and average recall (AR), as pure numpy functions.

Matched to the BOP toolkit (``bop_toolkit_lib/pose_error.py``, ``misc.get_symmetry_transformations``,
``visibility.py``, ``pose_matching.py``, ``score.py`` and ``scripts/eval_bop19_pose.py``) and to the BOP
Challenge 2019 definitions (Hodan et al., "BOP Challenge 2020 on 6D Object Localization", ECCVW 2020, Sec. 2.2).

Units. Every length is in whatever unit the caller uses, consistently: model points, translations, symmetry
offsets, depth images, ``delta`` and ``diameter`` in one unit. tablesim works in **metres** (the BOP toolkit in
millimetres): MSSD comes back in metres, VSD's ``delta`` is :data:`VSD_DELTA` = 0.015 m (the toolkit's 15 mm),
MSPD is in pixels either way. The BOP 19 thresholds are unit-free because errors are normalized before
thresholding, as ``eval_calc_scores.py`` does: MSSD divided by the object diameter, MSPD multiplied by
``640 / image width`` (:func:`normalize_mssd`, :func:`normalize_mspd`); VSD is already a fraction.

- :func:`symmetry_transformations` -- the toolkit's ``get_symmetry_transformations``: identity plus the discrete
  symmetries, each composed with every sample of every continuous symmetry (the continuous axes are sampled
  one by one, as the toolkit does: two axes give the union of two circles of rotations, not SO(3)).
- :func:`mssd` / :func:`mspd` -- maximum symmetry-aware surface / projection distance: the max over the model
  points, the min over the symmetry transformations applied to the ground-truth pose.
- :func:`vsd` -- visible surface discrepancy from the rendered model depth at the estimate and at the ground
  truth and the test depth, with the toolkit's BOP 19 visibility masks and the ``step`` cost; one error per tau.
- :func:`match_estimates` / :func:`bop_recall` / :func:`average_recall` / :func:`bop19_average_recall` -- the
  toolkit's greedy matching per image and object, recall over the thresholds of correctness, and AR.

Departure from the toolkit, as everywhere in tablesim: a recall over no targets is ``nan`` (the toolkit's
``calc_recall`` says 0.0).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from tablesim import lens
from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics, dist_coefficients
from tablesim.metrics import float_array

__all__ = [
    "MAX_SYM_DISC_STEP",
    "MSPD_THRESHOLDS",
    "MSSD_THRESHOLDS",
    "VSD_DELTA",
    "VSD_TAUS",
    "VSD_THRESHOLDS",
    "average_recall",
    "bop19_average_recall",
    "bop_recall",
    "distance_image",
    "match_estimates",
    "mspd",
    "mssd",
    "normalize_mspd",
    "normalize_mssd",
    "symmetry_transformations",
    "vsd",
    "vsd_visibility",
]

#: ``eval_bop19_pose.py``'s ``max_sym_disc_step``.
MAX_SYM_DISC_STEP = 0.01
#: VSD misalignment tolerances (fractions of the diameter), ``np.arange(0.05, 0.51, 0.05)`` as in the toolkit.
VSD_TAUS = tuple(float(x) for x in np.arange(0.05, 0.51, 0.05))
#: VSD thresholds of correctness (VSD is a fraction), the toolkit's ``correct_th`` for ``vsd``.
VSD_THRESHOLDS = VSD_TAUS
#: MSSD thresholds of correctness, as fractions of the object diameter (the error is divided by it).
MSSD_THRESHOLDS = VSD_TAUS
#: MSPD thresholds of correctness in pixels of a 640-pixel-wide image (the error is scaled by 640 / width).
MSPD_THRESHOLDS = tuple(float(x) for x in np.arange(5, 51, 5))
#: VSD visibility tolerance in metres: the toolkit's 15 mm for every BOP dataset but ITODD (5 mm).
VSD_DELTA = 0.015


# ----------------------------------------------------------------------------------------------------------------
# input checks


def _finite(value, what: str, shapes: Sequence[tuple]) -> np.ndarray:
    a = float_array(value, what)
    if shapes and a.shape not in shapes:
        raise ConfigError(f"expected {what} of shape {' or '.join(map(str, shapes))}, found shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"expected finite values in {what}, found NaN or infinite value(s)")
    return a


def _pose(R, t, what: str) -> tuple[np.ndarray, np.ndarray]:
    R = _finite(R, f"R_{what}", [(3, 3)])
    t = _finite(t, f"t_{what}", [(3,), (3, 1), (1, 3)]).reshape(3)
    return R, t


def _points(pts) -> np.ndarray:
    p = float_array(pts, "pts")
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise ConfigError(f"expected pts as (N, 3) model points with N >= 1, found shape {p.shape}")
    return _finite(p, "pts", [])


def _positive(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"expected {what} as a positive number, found {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"expected {what} as a positive number, found {value!r}")
    return v


# ----------------------------------------------------------------------------------------------------------------
# symmetries


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _continuous_pairs(continuous) -> list[tuple[np.ndarray, np.ndarray]]:
    pairs = []
    for k, sym in enumerate(continuous or ()):
        if isinstance(sym, Mapping):
            if "axis" not in sym or "offset" not in sym:
                raise ConfigError(f"expected continuous symmetry {k} with 'axis' and 'offset', found {sorted(sym)}")
            axis, offset = sym["axis"], sym["offset"]
        else:
            try:
                axis, offset = sym
            except (TypeError, ValueError):
                raise ConfigError(f"expected continuous symmetry {k} as (axis, offset), found {sym!r}") from None
        axis = _finite(axis, f"the axis of continuous symmetry {k}", [(3,)])
        offset = _finite(offset, f"the offset of continuous symmetry {k}", [(3,), (3, 1)]).reshape(3)
        if not np.linalg.norm(axis) > 0:
            raise ConfigError(f"expected a non-zero axis for continuous symmetry {k}, found {axis.tolist()}")
        pairs.append((axis, offset))
    return pairs


def symmetry_transformations(
    symmetries_discrete=(), symmetries_continuous=(), max_sym_disc_step: float = MAX_SYM_DISC_STEP
) -> tuple[np.ndarray, np.ndarray]:
    """The symmetry transformations ``(R (S, 3, 3), t (S, 3))`` of a model, as ``get_symmetry_transformations``.

    ``symmetries_discrete``: BOP ``models_info`` style, each a 4x4 matrix (nested or flattened to 16 numbers,
    row-major); tablesim's catalog ``(k, 4, 4)`` array works as is. The identity is always put first (a duplicate
    identity in the input is harmless: the metrics take a min). ``symmetries_continuous``: ``{"axis", "offset"}``
    mappings (BOP) or ``(axis, offset)`` pairs (the catalog); each axis is sampled at
    ``n = ceil(pi / max_sym_disc_step)`` angles ``2 pi i / n`` about the line through ``offset``
    (``R = rot(axis, angle)``, ``t = offset - R offset``). Every discrete symmetry ``D`` is composed with every
    continuous sample ``C`` as ``C o D``; with no continuous symmetry the discrete ones are returned alone.
    Translations come back in the unit of the input (tablesim: metres).
    """
    step = _positive(max_sym_disc_step, "max_sym_disc_step")
    disc = float_array(symmetries_discrete if symmetries_discrete is not None else [], "symmetries_discrete")
    if disc.size == 0:
        disc = np.zeros((0, 4, 4))
    elif disc.shape[-2:] == (4, 4) and disc.ndim in (2, 3):
        disc = disc.reshape(-1, 4, 4)
    elif disc.ndim in (1, 2) and disc.shape[-1] == 16:
        disc = disc.reshape(-1, 4, 4)
    else:
        raise ConfigError(f"expected symmetries_discrete as 4x4 matrices (or 16 numbers each), found {disc.shape}")
    disc = _finite(disc, "symmetries_discrete", [])
    R_d = np.concatenate([np.eye(3)[None], disc[:, :3, :3]])
    t_d = np.concatenate([np.zeros((1, 3)), disc[:, :3, 3]])

    cont_R, cont_t = [], []
    n = int(math.ceil(math.pi / step))
    for axis, offset in _continuous_pairs(symmetries_continuous):
        for i in range(n):
            R = _axis_rotation(axis, i * 2.0 * math.pi / n)
            cont_R.append(R)
            cont_t.append(offset - R @ offset)
    if not cont_R:
        return R_d, t_d
    R_c, t_c = np.asarray(cont_R), np.asarray(cont_t)
    # every discrete one (outer loop, as the toolkit) composed with every continuous one: C o D
    R = np.einsum("cij,djk->dcik", R_c, R_d).reshape(-1, 3, 3)
    t = (np.einsum("cij,dj->dci", R_c, t_d) + t_c[None]).reshape(-1, 3)
    return R, t


def _syms(syms) -> tuple[np.ndarray, np.ndarray]:
    """``syms`` as (R (S,3,3), t (S,3)): the output of :func:`symmetry_transformations`, or the toolkit's list of
    ``{"R", "t"}`` dicts; ``None`` means the identity alone."""
    if syms is None:
        return np.eye(3)[None], np.zeros((1, 3))
    if isinstance(syms, tuple) and len(syms) == 2 and not isinstance(syms[0], Mapping):
        R, t = float_array(syms[0], "syms R"), float_array(syms[1], "syms t")
    else:
        syms = list(syms)
        if not all(isinstance(s, Mapping) and "R" in s and "t" in s for s in syms):
            raise ConfigError("expected syms as (R, t) from symmetry_transformations or a list of {'R', 't'} dicts")
        R = float_array([s["R"] for s in syms], "syms R")
        t = float_array([np.reshape(s["t"], 3) for s in syms], "syms t")
    if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (R.shape[0], 3) or R.shape[0] == 0:
        raise ConfigError(f"expected syms as R (S, 3, 3) and t (S, 3) with S >= 1, found {R.shape} and {t.shape}")
    return _finite(R, "syms R", []), _finite(t, "syms t", [])


def _gt_sym_points(R_g, t_g, pts, R_s, t_s) -> np.ndarray:
    """(S, N, 3): the model points under the ground-truth pose composed with each symmetry."""
    R_gs = np.einsum("ij,sjk->sik", R_g, R_s)
    t_gs = np.einsum("ij,sj->si", R_g, t_s) + t_g
    return np.einsum("sij,nj->sni", R_gs, pts) + t_gs[:, None, :]


#: Symmetries per block in mssd/mspd, so that the (S, N, 3) temporaries stay near 50 MB.
_BLOCK_ELEMS = 2_000_000


def _sym_blocks(n_syms: int, n_pts: int):
    step = max(1, _BLOCK_ELEMS // max(1, 3 * n_pts))
    for start in range(0, n_syms, step):
        yield slice(start, min(n_syms, start + step))


def mssd(R_e, t_e, R_g, t_g, pts, syms=None) -> float:
    """Maximum Symmetry-Aware Surface Distance (BOP 19; toolkit ``pose_error.mssd``).

    ``min over symmetries S of max over model points x of |(R_e x + t_e) - (R_g (S x) + t_g)|``, in the unit of
    ``pts`` and ``t`` (tablesim: metres). ``syms`` from :func:`symmetry_transformations` (or the toolkit's
    ``[{"R", "t"}, ...]``); ``None`` for an object without symmetries.
    """
    R_e, t_e = _pose(R_e, t_e, "e")
    R_g, t_g = _pose(R_g, t_g, "g")
    p = _points(pts)
    R_s, t_s = _syms(syms)
    est = p @ R_e.T + t_e
    best = math.inf
    for b in _sym_blocks(len(R_s), len(p)):
        gt = _gt_sym_points(R_g, t_g, p, R_s[b], t_s[b])
        best = min(best, float(np.linalg.norm(gt - est[None], axis=2).max(axis=1).min()))
    return best


def _project(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    h = P @ K.T
    return h[..., :2] / h[..., 2:3]


def mspd(R_e, t_e, R_g, t_g, K, pts, syms=None) -> float:
    """Maximum Symmetry-Aware Projection Distance in pixels (BOP 19; toolkit ``pose_error.mspd``).

    ``min over symmetries S of max over x of |proj(R_e x + t_e) - proj(R_g (S x) + t_g)|`` with
    ``proj(X) = (K X)[:2] / (K X)[2]`` (OpenCV K, pixel centres at integers; the offset cancels in the
    difference). The points must lie in front of the camera, as the toolkit assumes.
    """
    R_e, t_e = _pose(R_e, t_e, "e")
    R_g, t_g = _pose(R_g, t_g, "g")
    K = _finite(K, "K", [(3, 3)])
    p = _points(pts)
    R_s, t_s = _syms(syms)
    est = _project(p @ R_e.T + t_e, K)
    best = math.inf
    for b in _sym_blocks(len(R_s), len(p)):
        gt = _project(_gt_sym_points(R_g, t_g, p, R_s[b], t_s[b]), K)
        best = min(best, float(np.linalg.norm(gt - est[None], axis=2).max(axis=1).min()))
    return best


def normalize_mssd(error, diameter) -> np.ndarray | float:
    """MSSD as a fraction of the object diameter (what :data:`MSSD_THRESHOLDS` thresholds)."""
    d = _positive(diameter, "diameter")
    out = np.asarray(error, dtype=np.float64) / d
    return float(out) if out.ndim == 0 else out


def normalize_mspd(error, image_width) -> np.ndarray | float:
    """MSPD in pixels of a 640-pixel-wide image (what :data:`MSPD_THRESHOLDS` thresholds): ``e * 640 / width``."""
    w = _positive(image_width, "image_width")
    out = (640.0 / w) * np.asarray(error, dtype=np.float64)
    return float(out) if out.ndim == 0 else out


# ----------------------------------------------------------------------------------------------------------------
# VSD


def _depth(value, what: str) -> np.ndarray:
    d = float_array(value, what)
    if d.ndim != 2 or d.size == 0:
        raise ConfigError(f"expected {what} as an (H, W) depth image, found shape {d.shape}")
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ConfigError(f"expected {what} finite and >= 0 (0 = no depth), found NaN, infinite or negative values")
    return d


def distance_image(depth, K, dist=()) -> np.ndarray:
    """Depth (Z along the optical axis, 0 = none) to distance from the camera centre, as the toolkit's
    ``depth_im_to_dist_im_fast``: pixel ``(u, v)`` (centres at integers) looks along ``((u-cx)/fx, (v-cy)/fy, 1)``;
    with lens coefficients ``dist`` (OpenCV's ``k1, k2, p1, p2, k3``) along its undistorted ray instead
    (``lens.lens_maps(...).rays``). (H, W) in the unit of ``depth``."""
    d = _depth(depth, "depth")
    K = _finite(K, "K", [(3, 3)])
    h, w = d.shape
    if dist_coefficients(dist):
        rays = lens.lens_maps(CameraIntrinsics.from_K(K, w, h, dist)).rays
        return d * np.sqrt(rays[..., 0] ** 2 + rays[..., 1] ** 2 + 1.0)
    xs = (np.arange(w) - K[0, 2]) / K[0, 0]
    ys = (np.arange(h) - K[1, 2]) / K[1, 1]
    return d * np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2 + 1.0)


def _visible(d_test: np.ndarray, d_model: np.ndarray, delta: float) -> np.ndarray:
    """BOP 19 visibility (``visib_mode="bop19"``): the model has depth there, and the test depth is missing or
    not more than ``delta`` in front of the model. The difference is taken in float32, as the toolkit does."""
    diff = d_model.astype(np.float32) - d_test.astype(np.float32)
    return ((diff <= delta) | (d_test == 0)) & (d_model > 0)


def vsd_visibility(dist_est, dist_gt, dist_test, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """The visibility masks ``(visib_est, visib_gt)`` of VSD, from distance images (:func:`distance_image`).

    ``visib_gt`` = BOP 19 visibility of the ground-truth model; ``visib_est`` = that of the estimated model, or'ed
    with ``visib_gt & (dist_est > 0)`` (Hodan et al., ECCVW 2016, Eq. 14: where the ground truth is visible, an
    estimate behind the scene surface counts as visible, so that it is penalised rather than ignored)."""
    visib_gt = _visible(dist_test, dist_gt, delta)
    visib_est = _visible(dist_test, dist_est, delta) | (visib_gt & (dist_est > 0))
    return visib_est, visib_gt


def vsd(
    depth_est,
    depth_gt,
    depth_test,
    K,
    delta: float = VSD_DELTA,
    taus: Iterable[float] = VSD_TAUS,
    normalized_by_diameter: bool = True,
    diameter: float | None = None,
    dist=(),
) -> list[float]:
    """Visible Surface Discrepancy, one error in [0, 1] per tau (BOP 19; toolkit ``pose_error.vsd``, ``step`` cost).

    ``depth_est`` / ``depth_gt``: the object model's depth rendered alone at the estimated / ground-truth pose
    (0 where the model is not); ``depth_test``: the test image's depth (0 = missing). All in one unit with
    ``delta`` and ``diameter`` (tablesim: metres, ``delta`` = :data:`VSD_DELTA`). The depths become distance
    images, the masks are :func:`vsd_visibility`'s, and for each tau

        e = (#{p in visib_est & visib_gt : |dist_gt - dist_est| / diameter >= tau} + #(union - intersection))
            / #(visib_est | visib_gt)

    (the distance not divided by the diameter when ``normalized_by_diameter`` is False, then tau is a length).
    An empty union gives 1 for every tau, as in the toolkit. ``dist``: the camera's lens coefficients (the
    distance images along the undistorted rays, :func:`distance_image`; the model depths must be rendered
    through the lens too, ``eval.model_depth``).
    """
    d_e, d_g, d_t = _depth(depth_est, "depth_est"), _depth(depth_gt, "depth_gt"), _depth(depth_test, "depth_test")
    if not d_e.shape == d_g.shape == d_t.shape:
        raise ConfigError(f"expected depth images of one shape, found {d_e.shape}, {d_g.shape} and {d_t.shape}")
    delta = float(delta)
    if not (math.isfinite(delta) and delta >= 0):
        raise ConfigError(f"expected delta as a number >= 0, found {delta!r}")
    taus = [_positive(tau, "tau") for tau in taus]
    scale = _positive(diameter, "diameter") if normalized_by_diameter else 1.0
    dist_e, dist_g, dist_t = (distance_image(d, K, dist) for d in (d_e, d_g, d_t))
    visib_est, visib_gt = vsd_visibility(dist_e, dist_g, dist_t, delta)
    inter = visib_est & visib_gt
    union_count = int(np.count_nonzero(visib_est | visib_gt))
    if union_count == 0:
        return [1.0] * len(taus)
    comp_count = union_count - int(np.count_nonzero(inter))
    dists = np.abs(dist_g[inter] - dist_e[inter]) / scale
    return [(int(np.count_nonzero(dists >= tau)) + comp_count) / union_count for tau in taus]


# ----------------------------------------------------------------------------------------------------------------
# matching, recall, AR


def _group(scores, errors) -> tuple[np.ndarray, np.ndarray]:
    s = float_array(scores, "scores").reshape(-1)
    e = float_array(errors, "errors")
    if e.ndim == 1 and e.size == s.size == 0:
        e = e.reshape(0, 0)
    if e.ndim < 2 or e.shape[0] != s.size:
        raise ConfigError(f"expected errors as (E, G[, T]) with E = {s.size} estimates, found shape {e.shape}")
    if np.any(np.isnan(s)) or np.any(np.isnan(e)) or np.any(e < 0):
        raise ConfigError("expected scores without NaN and errors >= 0 (inf allowed), found NaN or negative values")
    return s, e


def match_estimates(scores, errors, threshold: float, n_top: int = -1) -> np.ndarray:
    """The toolkit's greedy matching (``pose_matching.match_poses``) for one image and one object class.

    ``scores`` (E,) and ``errors`` (E, G): error of estimate ``e`` w.r.t. ground-truth instance ``g``, already
    normalized (:func:`normalize_mssd`, :func:`normalize_mspd`; VSD as is). The columns are the targets: leave
    out instances that are not (the toolkit's ``gt_valid_mask``). Only the ``n_top`` best-scored estimates take
    part (``-1``: as many as there are targets, BOP 19's ``inst_count``; ``0``: all); in order of decreasing score
    (ties keep the input order, as Python's stable sort) each one takes, among the still unmatched instances, the
    one with the smallest error strictly below ``threshold``. Returns, per instance, the matched estimate's index
    into ``scores``, or -1.
    """
    s, e = _group(scores, errors)
    if e.ndim != 2:
        raise ConfigError(f"expected errors as (E, G) for one threshold, found shape {e.shape}")
    n_gt = e.shape[1]
    order = sorted(range(s.size), key=lambda i: -s[i])
    n = n_gt if n_top == -1 else (len(order) if n_top == 0 else int(n_top))
    matched = np.full(n_gt, -1, dtype=np.int64)
    for i in order[:n]:
        best, best_err = -1, threshold
        for g in range(n_gt):
            if matched[g] == -1 and e[i, g] < best_err:
                best, best_err = g, e[i, g]
        if best >= 0:
            matched[best] = i
    return matched


def bop_recall(groups, threshold: float, n_top: int = -1) -> float:
    """Recall at one threshold of correctness: matched targets / targets, over ``groups``.

    ``groups``: one ``(scores (E,), errors (E, G))`` per image and object class, as :func:`match_estimates`
    takes them (a class with targets but no estimates: ``([], np.zeros((0, G)))``). The toolkit counts every
    valid ground-truth instance as a target (``calc_localization_scores``). ``nan`` when there are no targets.
    """
    hits = targets = 0
    for scores, errors in groups:
        m = match_estimates(scores, errors, threshold, n_top)
        hits += int(np.count_nonzero(m >= 0))
        targets += m.size
    return hits / targets if targets else math.nan


def average_recall(groups, thresholds: Iterable[float], n_top: int = -1) -> float:
    """BOP 19 AR of one error function: the mean of :func:`bop_recall` over the thresholds of correctness (and,
    for VSD, over the taus too: ``errors`` (E, G, T) with one slice per tau, and the mean runs over all
    T x len(thresholds) recalls, as ``eval_bop19_pose.py``). Thresholds: :data:`VSD_THRESHOLDS`,
    :data:`MSSD_THRESHOLDS` (normalized MSSD), :data:`MSPD_THRESHOLDS` (normalized MSPD)."""
    groups = [_group(s, e) for s, e in groups]
    thresholds = [float(th) for th in thresholds]
    if not thresholds:
        raise ConfigError("expected at least one threshold")
    n_taus = {e.shape[2] if e.ndim == 3 else None for _, e in groups}
    if len(n_taus) > 1:
        raise ConfigError(f"expected every group with the same tau axis, found {sorted(map(str, n_taus))}")
    n_tau = n_taus.pop() if n_taus else None
    if n_tau is None:
        recalls = [bop_recall(groups, th, n_top) for th in thresholds]
    else:
        recalls = [bop_recall([(s, e[:, :, k]) for s, e in groups], th, n_top)
                   for k in range(n_tau) for th in thresholds]
    return float(np.mean(recalls)) if not any(math.isnan(r) for r in recalls) else math.nan


def bop19_average_recall(ar_vsd: float, ar_mssd: float, ar_mspd: float) -> float:
    """BOP 19's overall AR: the mean of AR_VSD, AR_MSSD and AR_MSPD."""
    return (float(ar_vsd) + float(ar_mssd) + float(ar_mspd)) / 3.0
