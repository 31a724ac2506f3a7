"""Pose, segmentation and detection metrics, each matched to the definition it cites.

Pose errors (metres; ``R`` a 3x3 rotation, ``t`` a translation of shape (3,) or (3, 1), ``pts`` the (N, 3) model
points in the model frame, metres):

- :func:`add` -- ADD, the mean distance between corresponding model points (Hinterstoisser et al., ACCV 2012;
  bop_toolkit ``pose_error.add``; YCB-Video toolbox ``add``).
- :func:`adds` -- ADD-S, for each ground-truth-posed model point the distance to the nearest estimated-posed
  model point, averaged (bop_toolkit ``pose_error.adi``; YCB-Video toolbox ``adi``; PoseCNN; thesis Eq. 4.1).
- :func:`adds_position_only` / :func:`adds_rotation_only` -- the thesis' separate position ("t") and orientation
  ("R") scores (Sec. 4.3.1, Table 4.3): ADD-S with the unconsidered part of the estimate replaced by the ground
  truth, i.e. ``adds(R_gt, t_est, ...)`` and ``adds(R_est, t_gt, ...)``.
- :func:`rotation_error_deg` / :func:`translation_error` -- bop_toolkit ``pose_error.re`` / ``pose_error.te``.
- :func:`adds_batch`, :func:`add_batch`, :func:`pose_errors_batch` -- the same over many estimates of one class,
  sharing one KD-tree of the model points; :func:`pose_errors` -- all of them for one estimate, as a row.

Scores over many errors (percent, 0..100):

- :func:`adds_auc` -- area under the accuracy-threshold curve up to ``max_threshold`` (0.1 m), exactly as the
  YCB-Video toolbox's ``plot_accuracy_keyframe.m`` / ``VOCap`` computes it (used by PoseCNN, DenseFusion and
  the thesis).
- :func:`fraction_below` -- share of errors strictly below a threshold (DenseFusion's "< 2 cm"; the toolbox
  counts ``d < 0.02``).
- :func:`accuracy_curve` -- the accuracy-threshold curve for plots (thesis Fig. 4.4).

Segmentation and detection:

- :func:`iou` -- mask intersection over union (paper Eq. 2).
- :func:`match_detections` / :func:`detection_rates` -- the thesis' detection rate and error rate (Sec. 4.3.2).
- :func:`coco_results` / :func:`coco_ap` -- COCO results with compressed RLE (:func:`tablesim.codecs.encode_mask`) and
  pycocotools' COCOeval AP.

Conventions for edge cases, the same everywhere: a ratio over an empty set (the AUC of no errors, the detection
rate of no ground-truth objects, the AP of a class without ground truth) is ``nan``, never a made-up 0 or 100.
An error of ``+inf`` is allowed and means "failed" (the YCB-Video toolbox stores a missed object as ``inf``);
NaN, negative errors and malformed arrays raise :class:`tablesim.errors.ConfigError`.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval
from scipy.spatial import cKDTree

from tablesim.codecs import as_bool, as_mask, describe, encode_mask
from tablesim.errors import ConfigError

__all__ = [
    "Matching",
    "accuracy_curve",
    "add",
    "add_batch",
    "adds",
    "adds_auc",
    "adds_batch",
    "adds_position_only",
    "adds_rotation_only",
    "coco_ap",
    "coco_results",
    "detection_rates",
    "fraction_below",
    "iou",
    "match_detections",
    "model_tree",
    "pose_errors",
    "pose_errors_batch",
    "rotation_error_deg",
    "translation_error",
]

#: Largest ``max |R^T R - I|`` accepted for a rotation matrix (float32 pipelines stay far below it).
ROTATION_TOLERANCE = 1e-4
#: Query points per KD-tree call in the batched functions (bounds the temporary memory to ~50 MB).
_CHUNK_POINTS = 2_000_000


# ----------------------------------------------------------------------------------------------------------------
# input checks


def float_array(value, what: str) -> np.ndarray:
    """``value`` as a float64 array, or ConfigError naming ``what`` and what was found."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"expected {what} as numbers, found {type(value).__name__} ({exc})") from None
    return a


def _check_finite(a: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        raise ConfigError(f"expected finite values in {what}, found {bad} NaN or infinite value(s)")


def _check_rotations(R: np.ndarray, what: str) -> None:
    """``R`` (..., 3, 3) finite: orthonormal within ROTATION_TOLERANCE and det +1."""
    _check_finite(R, what)
    gram = np.einsum("...ki,...kj->...ij", R, R)
    dev = np.abs(gram - np.eye(3)).max(axis=(-2, -1)) if R.size else np.zeros(0)
    det = np.linalg.det(R) if R.size else np.zeros(0)
    bad = np.flatnonzero((np.atleast_1d(dev) > ROTATION_TOLERANCE) | (np.atleast_1d(det) <= 0))
    if bad.size:
        k = int(bad[0])
        found_dev, found_det = float(np.atleast_1d(dev)[k]), float(np.atleast_1d(det)[k])
        where = f" (entry {k})" if R.ndim == 3 else ""
        raise ConfigError(
            f"expected {what} to be a rotation matrix (R^T R = I within {ROTATION_TOLERANCE:g}, det +1), "
            f"found max |R^T R - I| = {found_dev:.3g} and det = {found_det:.6g}{where}"
        )


def _rotation(R, what: str) -> np.ndarray:
    a = float_array(R, what)
    if a.shape != (3, 3):
        raise ConfigError(f"expected {what} as a 3x3 rotation matrix, found {describe(a)}")
    _check_rotations(a, what)
    return a


def _translation(t, what: str) -> np.ndarray:
    a = float_array(t, what)
    if a.shape not in ((3,), (3, 1), (1, 3)):
        raise ConfigError(f"expected {what} as a translation of shape (3,) or (3, 1), found {describe(a)}")
    _check_finite(a, what)
    return a.reshape(3)


def _points(pts) -> np.ndarray:
    a = float_array(pts, "pts")
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
        raise ConfigError(f"expected pts as (N, 3) model points in metres with N >= 1, found {describe(a)}")
    _check_finite(a, "pts")
    return a


def _rotations(R, what: str) -> np.ndarray:
    a = float_array(R, what)
    if a.shape == (3, 3):
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (3, 3):
        raise ConfigError(f"expected {what} as (3, 3) or (M, 3, 3) rotation matrices, found {describe(a)}")
    _check_rotations(a, what)
    return a


def _translations(t, what: str) -> np.ndarray:
    a = float_array(t, what)
    if a.shape in ((3,), (3, 1)):
        a = a.reshape(1, 3)
    if a.ndim == 3 and a.shape[1:] == (3, 1):
        a = a[..., 0]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ConfigError(f"expected {what} as (3,) or (M, 3) translations, found {describe(a)}")
    _check_finite(a, what)
    return a


def _broadcast(arrays: dict[str, np.ndarray]) -> tuple[int, list[np.ndarray]]:
    """Broadcast leading dimensions of 1 or M to one M; mismatched lengths raise ConfigError."""
    lengths = {name: a.shape[0] for name, a in arrays.items()}
    sizes = {n for n in lengths.values() if n != 1}
    if len(sizes) > 1:
        raise ConfigError(f"expected R_est, t_est, R_gt, t_gt to hold 1 or the same number M of poses, found {lengths}")
    m = sizes.pop() if sizes else 1
    out = [np.broadcast_to(a, (m, *a.shape[1:])) for a in arrays.values()]
    return m, out


def _errors(errors, what: str = "errors") -> np.ndarray:
    a = float_array(errors, what)
    if a.ndim == 0:
        a = a.reshape(1)
    if a.ndim != 1:
        raise ConfigError(f"expected {what} as a 1-D sequence of distances, found {describe(a)}")
    if np.isnan(a).any():
        raise ConfigError(
            f"expected {what} without NaN (use +inf for a failed or missed estimate), "
            f"found {int(np.isnan(a).sum())} NaN value(s)"
        )
    if (a < 0).any():
        raise ConfigError(f"expected {what} >= 0 (distances), found minimum {float(a.min())!r}")
    return a


def _positive(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"expected {what} as a positive number, found {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ConfigError(f"expected {what} as a finite number > 0, found {value!r}")
    return v


# ----------------------------------------------------------------------------------------------------------------
# pose errors


def _transform(pts: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return pts @ R.T + t


def add(R_est, t_est, R_gt, t_gt, pts) -> float:
    """ADD in metres: mean distance between each model point posed by the estimate and by the ground truth.

    Definition: Hinterstoisser et al., ACCV 2012, "average distance of model points"; computed as bop_toolkit
    ``pose_error.add`` and the YCB-Video toolbox ``add``: ``mean_i ||(R_est p_i + t_est) - (R_gt p_i + t_gt)||``.
    """
    R_e, t_e = _rotation(R_est, "R_est"), _translation(t_est, "t_est")
    R_g, t_g = _rotation(R_gt, "R_gt"), _translation(t_gt, "t_gt")
    p = _points(pts)
    return float(np.linalg.norm(_transform(p, R_e, t_e) - _transform(p, R_g, t_g), axis=1).mean())


def adds(R_est, t_est, R_gt, t_gt, pts) -> float:
    """ADD-S in metres: for each ground-truth-posed model point, the distance to the nearest estimated-posed
    model point, averaged over the ground-truth points.

    Definition: bop_toolkit ``pose_error.adi`` (a cKDTree of the estimated-posed points queried with the
    ground-truth-posed points), identical to the YCB-Video toolbox ``adi`` used by PoseCNN and DenseFusion, and
    to the thesis' Eq. 4.1 ``1/m sum_{x1 in M} min_{x2 in M} ||(R x1 + t) - (R_est x2 + t_est)||``. (The thesis'
    prose states the direction the other way round -- "every point in the predicted model to the closest point
    in the target model"; its formula and the toolboxes agree with the one implemented here.)
    """
    R_e, t_e = _rotation(R_est, "R_est"), _translation(t_est, "t_est")
    R_g, t_g = _rotation(R_gt, "R_gt"), _translation(t_gt, "t_gt")
    p = _points(pts)
    dists, _ = cKDTree(_transform(p, R_e, t_e)).query(_transform(p, R_g, t_g), k=1)
    return float(dists.mean())


def adds_position_only(R_est, t_est, R_gt, t_gt, pts) -> float:
    """The thesis' position-only ADD-S ("t" columns of Table 4.3): the estimate's translation with the
    ground-truth rotation, ``adds(R_gt, t_est, R_gt, t_gt, pts)``.

    Thesis Sec. 4.3.1: "For the separate evaluation of the position or the orientation, the unconsidered part
    (orientation (R) or position (t)) is ignored, when calculating the ADD-S." ``R_est`` is not used and may be
    ``None`` (a mask pose has no orientation); when given it is still checked.
    """
    if R_est is not None:
        _rotation(R_est, "R_est")
    return adds(R_gt, t_est, R_gt, t_gt, pts)


def adds_rotation_only(R_est, t_est, R_gt, t_gt, pts) -> float:
    """The thesis' rotation-only ADD-S ("R" columns of Table 4.3): the estimate's rotation with the
    ground-truth translation, ``adds(R_est, t_gt, R_gt, t_gt, pts)`` (see :func:`adds_position_only`).

    ``t_est`` is not used and may be ``None``; when given it is still checked. For a sphere this is not exactly
    0 for a rotated estimate: it is bounded by the spacing of the sampled model points (the thesis notes its
    sphere scoring 97 % instead of 100 % for this reason).
    """
    if t_est is not None:
        _translation(t_est, "t_est")
    return adds(R_est, t_gt, R_gt, t_gt, pts)


def _rotation_angles(R_e: np.ndarray, R_g: np.ndarray) -> np.ndarray:
    """Angles (radians) of ``R_e R_g^T`` for stacks (..., 3, 3), accurate over the whole range [0, pi].

    ``atan2(|v|, tr - 1)`` with ``v`` the axis vector of the relative rotation equals bop's
    ``acos((tr - 1) / 2)`` but keeps full precision near 0 and pi, and is exactly 0 for identical matrices.
    """
    D = (R_e[..., :, None, :] * R_g[..., None, :, :]).sum(axis=-1)  # R_e @ R_g^T, elementwise (deterministic)
    v = np.stack([D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]], axis=-1)
    return np.arctan2(np.linalg.norm(v, axis=-1), np.trace(D, axis1=-2, axis2=-1) - 1.0)


def rotation_error_deg(R_est, R_gt) -> float:
    """Rotation error in degrees: the angle of ``R_est R_gt^T``.

    Definition: bop_toolkit ``pose_error.re`` / YCB-Video toolbox ``re``,
    ``acos((trace(R_est R_gt^-1) - 1) / 2)`` in degrees; computed here as the mathematically identical
    ``atan2(|axis vector|, trace - 1)`` (precise near 0 and 180 degrees, exactly 0 for identical rotations).
    """
    R_e, R_g = _rotation(R_est, "R_est"), _rotation(R_gt, "R_gt")
    return float(np.degrees(_rotation_angles(R_e, R_g)))


def translation_error(t_est, t_gt) -> float:
    """Translation error in metres, ``||t_gt - t_est||`` (bop_toolkit ``pose_error.te``)."""
    return float(np.linalg.norm(_translation(t_gt, "t_gt") - _translation(t_est, "t_est")))


def model_tree(pts) -> cKDTree:
    """A cKDTree of the model points, to share between :func:`adds_batch` calls for one class."""
    return cKDTree(_points(pts))


def _batch_inputs(R_est, t_est, R_gt, t_gt, pts):
    m, (R_e, t_e, R_g, t_g) = _broadcast(
        {
            "R_est": _rotations(R_est, "R_est"),
            "t_est": _translations(t_est, "t_est"),
            "R_gt": _rotations(R_gt, "R_gt"),
            "t_gt": _translations(t_gt, "t_gt"),
        }
    )
    return m, R_e, t_e, R_g, t_g, _points(pts)


def _adds_model_frame(R_e, t_e, R_g, t_g, p: np.ndarray, tree: cKDTree, workers: int = 1) -> np.ndarray:
    """ADD-S of M poses: ground-truth-posed points mapped into the estimate's model frame, queried in one tree.

    ``|(R_g p + t_g) - (R_e q + t_e)| = |R_e^T R_g p + R_e^T (t_g - t_e) - q|`` (rotations preserve length), so
    one tree of the model points answers every estimate; the result equals bop's ``adi`` up to rounding. Where
    ``R_e`` and ``R_g`` are bitwise equal the relative rotation is set to the exact identity, so that identical
    poses give exactly 0 (and a perfect AUC exactly 100), as the scalar :func:`adds` does.
    """
    m, n = R_e.shape[0], p.shape[0]
    R_rel = np.einsum("mki,mkj->mij", R_e, R_g)
    R_rel[np.all(R_e == R_g, axis=(1, 2))] = np.eye(3)
    shift = np.einsum("mki,mk->mi", R_e, t_g - t_e)
    out = np.empty(m)
    step = max(1, _CHUNK_POINTS // n)
    for s in range(0, m, step):
        sl = slice(s, min(m, s + step))
        q = np.einsum("nj,mij->mni", p, R_rel[sl]) + shift[sl, None, :]
        d, _ = tree.query(q.reshape(-1, 3), k=1, workers=workers)
        out[sl] = d.reshape(-1, n).mean(axis=1)
    return out


def _workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or (workers < 1 and workers != -1):
        raise ConfigError(f"expected workers as an integer >= 1 or -1 (all cores), found {workers!r}")
    return int(workers)


def _tree_for(p: np.ndarray, tree: cKDTree | None) -> cKDTree:
    if tree is None:
        return cKDTree(p)
    if not isinstance(tree, cKDTree) or tree.data.shape != p.shape:
        found = tree.data.shape if isinstance(tree, cKDTree) else type(tree).__name__
        raise ConfigError(f"expected tree = model_tree(pts) over {p.shape[0]} points, found {found}")
    return tree


def adds_batch(R_est, t_est, R_gt, t_gt, pts, tree: cKDTree | None = None, workers: int = 1) -> np.ndarray:
    """ADD-S (metres) of M estimates of one class: ``(M,)``, equal to ``[adds(...) for each]`` up to rounding.

    ``R_est``/``R_gt`` are (3, 3) or (M, 3, 3), ``t_est``/``t_gt`` (3,) or (M, 3); a single pose is shared by all
    M. ``tree`` (optional) is :func:`model_tree` of ``pts``, reused across calls; ``workers`` is passed to
    ``cKDTree.query`` (-1: all cores). Position- and rotation-only variants:
    ``adds_batch(R_gt, t_est, R_gt, t_gt, pts)`` and ``adds_batch(R_est, t_gt, R_gt, t_gt, pts)``.

    Cost: the nearest-neighbour queries dominate, about 1 ms per estimate for 2048 model points on one core.
    """
    _, R_e, t_e, R_g, t_g, p = _batch_inputs(R_est, t_est, R_gt, t_gt, pts)
    return _adds_model_frame(R_e, t_e, R_g, t_g, p, _tree_for(p, tree), _workers(workers))


def add_batch(R_est, t_est, R_gt, t_gt, pts) -> np.ndarray:
    """ADD (metres) of M estimates of one class, ``(M,)``; shapes as in :func:`adds_batch`."""
    m, R_e, t_e, R_g, t_g, p = _batch_inputs(R_est, t_est, R_gt, t_gt, pts)
    out = np.empty(m)
    step = max(1, _CHUNK_POINTS // p.shape[0])
    for s in range(0, m, step):
        sl = slice(s, min(m, s + step))
        est = np.einsum("nj,mij->mni", p, R_e[sl]) + t_e[sl, None, :]
        gt = np.einsum("nj,mij->mni", p, R_g[sl]) + t_g[sl, None, :]
        out[sl] = np.linalg.norm(est - gt, axis=2).mean(axis=1)
    return out


def pose_errors_batch(
    R_est, t_est, R_gt, t_gt, pts, tree: cKDTree | None = None, workers: int = 1
) -> dict[str, np.ndarray]:
    """Every pose error of M estimates of one class at once (shapes as in :func:`adds_batch`).

    Returns ``{"add", "adds", "adds_position_only", "adds_rotation_only", "translation_error"}`` in metres and
    ``"rotation_error_deg"`` in degrees, each an (M,) float64 array equal to the scalar functions'.
    """
    _, R_e, t_e, R_g, t_g, p = _batch_inputs(R_est, t_est, R_gt, t_gt, pts)
    tree, w = _tree_for(p, tree), _workers(workers)
    return {
        "add": add_batch(R_e, t_e, R_g, t_g, p),
        "adds": _adds_model_frame(R_e, t_e, R_g, t_g, p, tree, w),
        "adds_position_only": _adds_model_frame(R_g, t_e, R_g, t_g, p, tree, w),
        "adds_rotation_only": _adds_model_frame(R_e, t_g, R_g, t_g, p, tree, w),
        "translation_error": np.linalg.norm(t_g - t_e, axis=1),
        "rotation_error_deg": np.degrees(_rotation_angles(R_e, R_g)),
    }


# ----------------------------------------------------------------------------------------------------------------
# scores over many errors


def pose_errors(T_est: np.ndarray, T_gt: np.ndarray, pts, has_rotation: bool = True) -> dict:
    """The errors of one estimate ``T_est`` (4, 4) against ``T_gt`` (4, 4), both camera-from-model in metres.

    Returns ``{"t_err_m", "adds_t_m"}`` (translation error, position-only ADD-S) and, when the estimate has a
    rotation, ``"adds_m", "add_m", "r_err_deg", "adds_r_m"`` too: the per-object row of an evaluation.
    """
    T_est, T_gt = np.asarray(T_est, dtype=np.float64), np.asarray(T_gt, dtype=np.float64)
    R_e, t_e, R_g, t_g = T_est[:3, :3], T_est[:3, 3], T_gt[:3, :3], T_gt[:3, 3]
    e = pose_errors_batch(R_e[None], t_e[None], R_g[None], t_g[None], pts)
    row = {"t_err_m": float(e["translation_error"][0]), "adds_t_m": float(e["adds_position_only"][0])}
    if has_rotation:
        row.update(adds_m=float(e["adds"][0]), add_m=float(e["add"][0]), r_err_deg=float(e["rotation_error_deg"][0]),
                   adds_r_m=float(e["adds_rotation_only"][0]))
    return row


def adds_auc(errors, max_threshold: float = 0.1) -> float:
    """Area under the accuracy-threshold curve of ``errors`` (metres) up to ``max_threshold``, in percent.

    Exactly the YCB-Video toolbox (yuxng/YCB_Video_toolbox ``plot_accuracy_keyframe.m``, also shipped by
    DenseFusion): errors above ``max_threshold`` become ``inf``; sort; accuracy ``(1..n)/n``; keep the finite
    entries; ``VOCap``: ``mrec = [0, d, max]``, ``mpre = [0, acc, acc[-1]]``, running maximum of ``mpre`` from the
    left, sum of ``(mrec[i] - mrec[i-1]) * mpre[i]`` over the indices where ``mrec`` changes, divided by
    ``max_threshold``. The YCB code hard-wires 0.1 m (``* 10``); this generalizes it to ``/ max_threshold``.

    - All errors 0 gives exactly 100.0; all errors above ``max_threshold`` (or ``inf``) give 0.0.
    - Empty ``errors`` give ``nan`` (no estimate to score; the MATLAB code fails there).
    - Pass ``inf`` for a missed object to count it as a failure (YCB-Video protocol); leave it out to score only
      detected objects (the thesis' protocol, Sec. 4.3.2).
    - Note the quirk this reproduces: each step takes the accuracy at its right end, so the score exceeds the
      exact area under the empirical CDF by ``max finite error / (n * max_threshold)`` -- at most ``100 / n``
      points (a single estimate with any error <= 0.1 m scores 100.0).
    """
    e = _errors(errors)
    limit = _positive(max_threshold, "max_threshold")
    n = e.size
    if n == 0:
        return float("nan")
    d = np.sort(np.where(e > limit, np.inf, e))
    accuracy = np.arange(1, n + 1, dtype=np.float64) / n
    keep = np.isfinite(d)
    d, accuracy = d[keep], accuracy[keep]
    if d.size == 0:
        return 0.0
    mrec = np.concatenate([[0.0], d, [limit]])
    mpre = np.maximum.accumulate(np.concatenate([[0.0], accuracy, [accuracy[-1]]]))
    i = np.flatnonzero(mrec[1:] != mrec[:-1]) + 1
    return float(100.0 * np.sum((mrec[i] - mrec[i - 1]) * mpre[i]) / limit)


def fraction_below(errors, threshold: float = 0.02) -> float:
    """Percentage of ``errors`` strictly below ``threshold`` (DenseFusion's "ADD-S < 2 cm"; the YCB-Video
    toolbox counts ``numel(d(d < 0.02)) / n``). Empty ``errors`` give ``nan``; ``inf`` counts as a failure."""
    e = _errors(errors)
    limit = _positive(threshold, "threshold")
    if e.size == 0:
        return float("nan")
    return float(100.0 * np.count_nonzero(e < limit) / e.size)


def accuracy_curve(errors, max_threshold: float = 0.1, n: int = 1001) -> tuple[np.ndarray, np.ndarray]:
    """The accuracy-threshold curve for plots (thesis Fig. 4.4): ``(thresholds, accuracy)``.

    ``thresholds`` = ``n`` evenly spaced values in ``[0, max_threshold]``; ``accuracy`` = percentage of errors
    ``<= threshold`` (the empirical CDF the YCB toolbox plots). Empty ``errors`` give an all-``nan`` accuracy.
    """
    e = _errors(errors)
    limit = _positive(max_threshold, "max_threshold")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ConfigError(f"expected n as an integer >= 2 (points on the curve), found {n!r}")
    thresholds = np.linspace(0.0, limit, int(n))
    if e.size == 0:
        return thresholds, np.full(int(n), np.nan)
    counts = np.searchsorted(np.sort(e), thresholds, side="right")
    return thresholds, 100.0 * counts / e.size


# ----------------------------------------------------------------------------------------------------------------
# masks and detections


def _mask_stack(masks, what: str) -> np.ndarray:
    """(K, H, W) bool from an array (K, H, W) or a sequence of (H, W) masks; K may be 0."""
    if isinstance(masks, np.ndarray):
        if masks.ndim != 3:
            raise ConfigError(f"expected {what} as (K, H, W) masks or a list of (H, W) masks, found {describe(masks)}")
        return as_bool(masks, what)
    items = [as_mask(m, f"{what}[{k}]") for k, m in enumerate(masks)]
    if not items:
        return np.zeros((0, 0, 0), dtype=bool)
    shapes = {m.shape for m in items}
    if len(shapes) > 1:
        raise ConfigError(f"expected all {what} to have one (H, W) shape, found {sorted(shapes)}")
    return np.stack(items)


def iou(mask_a, mask_b) -> float:
    """Intersection over union of two (H, W) boolean masks (paper Eq. 2: area of overlap / area of union).

    Two empty masks give 0.0, as pycocotools' ``maskUtils.iou`` and bop_toolkit's ``cou_mask`` (error 1.0) do:
    an empty prediction never counts as a match, so ``iou(a, a) == 1`` only for a non-empty ``a``.
    """
    a, b = as_mask(mask_a, "mask_a"), as_mask(mask_b, "mask_b")
    if a.shape != b.shape:
        raise ConfigError(f"expected mask_a and mask_b of one shape, found {a.shape} and {b.shape}")
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0


def _iou_matrix(det: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(D, G) IoU between stacks of masks (0 where the union is empty, as :func:`iou`)."""
    if det.shape[0] == 0 or gt.shape[0] == 0:
        return np.zeros((det.shape[0], gt.shape[0]))
    dtype = np.float32 if det.shape[1] * det.shape[2] < 2**24 else np.float64  # exact integer counts
    d = det.reshape(det.shape[0], -1).astype(dtype)
    g = gt.reshape(gt.shape[0], -1).astype(dtype)
    inter = (d @ g.T).astype(np.float64)
    union = d.sum(axis=1, dtype=np.float64)[:, None] + g.sum(axis=1, dtype=np.float64)[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


@dataclass(frozen=True, eq=False)
class Matching:
    """One image's one-to-one matching of detections to ground-truth objects (see :func:`match_detections`).

    ``gt_to_det[g]`` is the detection matched to ground-truth object ``g`` (-1: missed); ``det_to_gt[d]`` the
    ground-truth object matched to detection ``d`` (-1: unmatched, a false positive); ``ious`` the (D, G) mask
    IoU matrix; labels as given.
    """

    gt_to_det: np.ndarray
    det_to_gt: np.ndarray
    ious: np.ndarray
    gt_labels: tuple
    det_labels: tuple
    iou_threshold: float

    @property
    def n_gt(self) -> int:
        return len(self.gt_labels)

    @property
    def n_detections(self) -> int:
        return len(self.det_labels)

    @property
    def n_matched(self) -> int:
        """Ground-truth objects with a matched detection (the thesis' "classified objects")."""
        return int(np.count_nonzero(self.gt_to_det >= 0))

    @property
    def wrong_class(self) -> np.ndarray:
        """(G,) bool: matched to a detection whose label differs from the ground truth's."""
        return np.array(
            [d >= 0 and self.det_labels[d] != self.gt_labels[g] for g, d in enumerate(self.gt_to_det)], dtype=bool
        )

    @property
    def n_wrong_class(self) -> int:
        return int(np.count_nonzero(self.wrong_class))

    @property
    def n_unmatched_detections(self) -> int:
        return int(np.count_nonzero(self.det_to_gt < 0))

    @property
    def gt_iou(self) -> np.ndarray:
        """(G,) IoU of each ground-truth object with its matched detection; 0.0 where missed."""
        out = np.zeros(self.n_gt)
        hit = self.gt_to_det >= 0
        out[hit] = self.ious[self.gt_to_det[hit], np.flatnonzero(hit)]
        return out

    @property
    def pairs(self) -> list[tuple[int, int, float]]:
        """``[(det_index, gt_index, iou), ...]`` in ground-truth order."""
        return [(int(d), g, float(self.ious[d, g])) for g, d in enumerate(self.gt_to_det) if d >= 0]


def match_detections(gt_masks, gt_labels, det_masks, det_labels, det_scores, iou_threshold: float = 0.5) -> Matching:
    """Match one image's detections to its ground-truth objects, one to one, greedily by score.

    Rule (COCOeval's greedy matching, but class-agnostic so that a wrong-class detection can still be matched
    and counted as a classification error): detections are visited by descending score (ties: input order);
    each takes the still-unmatched ground-truth object of highest mask IoU (ties: the lower index) if that IoU
    is ``>= iou_threshold``. Masks are (K, H, W) arrays or lists of (H, W) boolean masks; labels are class names
    or category ids (compared with ``==``); ``det_scores`` are finite numbers.
    """
    gt = _mask_stack(gt_masks, "gt_masks")
    det = _mask_stack(det_masks, "det_masks")
    if gt.shape[0] and det.shape[0] and gt.shape[1:] != det.shape[1:]:
        raise ConfigError(
            f"expected gt_masks and det_masks of one (H, W) shape, found {gt.shape[1:]} and {det.shape[1:]}"
        )
    gt_labels, det_labels = tuple(gt_labels), tuple(det_labels)
    scores = float_array(det_scores, "det_scores").reshape(-1)
    if len(gt_labels) != gt.shape[0]:
        raise ConfigError(f"expected one gt label per gt mask ({gt.shape[0]}), found {len(gt_labels)} labels")
    if len(det_labels) != det.shape[0] or scores.size != det.shape[0]:
        raise ConfigError(
            f"expected one label and one score per detection mask ({det.shape[0]}), "
            f"found {len(det_labels)} labels and {scores.size} scores"
        )
    _check_finite(scores, "det_scores")
    threshold = _positive(iou_threshold, "iou_threshold")
    if threshold > 1:
        raise ConfigError(f"expected iou_threshold in (0, 1], found {iou_threshold!r}")
    ious = _iou_matrix(det, gt)
    gt_to_det = np.full(gt.shape[0], -1, dtype=np.int64)
    det_to_gt = np.full(det.shape[0], -1, dtype=np.int64)
    for d in np.argsort(-scores, kind="stable"):
        candidates = np.where(gt_to_det < 0, ious[d], -1.0)
        if candidates.size == 0:
            break
        g = int(np.argmax(candidates))
        if candidates[g] >= threshold:
            gt_to_det[g], det_to_gt[d] = d, g
    return Matching(gt_to_det, det_to_gt, ious, gt_labels, det_labels, threshold)


def detection_rates(matchings: Matching | Iterable[Matching]) -> dict:
    """The thesis' detection and error rates (Sec. 4.3.2) over one or many images' :class:`Matching`.

    Thesis: "The detection rate is defined as number of classified objects with respect to the number of ground
    truth objects. The error rates are defined as the number of wrong class predictions with respect to the
    number of classified objects." Here a "classified object" is a ground-truth object matched to a detection
    by :func:`match_detections`; so

    - ``detection_rate`` = matched ground-truth objects / all ground-truth objects, in percent;
    - ``error_rate`` = matched ground-truth objects whose detection has the wrong class / matched ones, percent.

    Unmatched detections (false positives) enter neither rate, as in the thesis; they are counted in
    ``n_unmatched_detections``. A rate over zero objects is ``nan``. Returns plain Python numbers:
    ``{"detection_rate", "error_rate", "n_gt", "n_detected", "n_wrong_class", "n_detections",
    "n_unmatched_detections"}``.
    """
    items = [matchings] if isinstance(matchings, Matching) else list(matchings)
    for k, m in enumerate(items):
        if not isinstance(m, Matching):
            raise ConfigError(f"expected Matching objects from match_detections, found {type(m).__name__} at {k}")
    n_gt = sum(m.n_gt for m in items)
    n_det = sum(m.n_matched for m in items)
    n_wrong = sum(m.n_wrong_class for m in items)
    return {
        "detection_rate": 100.0 * n_det / n_gt if n_gt else float("nan"),
        "error_rate": 100.0 * n_wrong / n_det if n_det else float("nan"),
        "n_gt": n_gt,
        "n_detected": n_det,
        "n_wrong_class": n_wrong,
        "n_detections": sum(m.n_detections for m in items),
        "n_unmatched_detections": sum(m.n_unmatched_detections for m in items),
    }


# ----------------------------------------------------------------------------------------------------------------
# COCO


def _get(det, key: str, where: str):
    if isinstance(det, Mapping):
        if key not in det:
            raise ConfigError(f"expected {where} to have {key!r}, found keys {sorted(map(str, det))}")
        return det[key]
    if not hasattr(det, key):
        raise ConfigError(f"expected {where} to have a {key!r} attribute, found {type(det).__name__}")
    return getattr(det, key)


def _int_id(value, what: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < minimum:
        raise ConfigError(f"expected {what} as an integer >= {minimum}, found {value!r}")
    return int(value)


def coco_results(detections) -> list[dict]:
    """Detections as a COCO results list (the segm results format, JSON-ready).

    ``detections`` maps ``image_id -> [detection, ...]`` (or is an iterable of ``(image_id, detections)``
    pairs); a detection is a mapping or an object (e.g. ``Detection``) with ``mask`` ((H, W) bool),
    ``category_id`` (int >= 1) and ``score``. Each result is ``{"image_id", "category_id", "segmentation":
    {"size": [H, W], "counts": str}, "score"}``; pycocotools' ``loadRes`` derives ``area`` and ``bbox`` from the
    mask, so the same list scores both ``iou_type="segm"`` and ``"bbox"`` in :func:`coco_ap`.
    """
    pairs = detections.items() if isinstance(detections, Mapping) else detections
    out = []
    for image_id, dets in pairs:
        image_id = _int_id(image_id, "image_id", 0)
        for k, det in enumerate(dets):
            where = f"detection {k} of image {image_id}"
            score = float_array(_get(det, "score", where), f"the score of {where}")
            if score.ndim != 0 or not np.isfinite(score):
                raise ConfigError(f"expected the score of {where} as one finite number, found {score!r}")
            out.append(
                {
                    "image_id": image_id,
                    "category_id": _int_id(_get(det, "category_id", where), f"the category_id of {where}", 1),
                    "segmentation": encode_mask(_get(det, "mask", where)),
                    "score": float(score),
                }
            )
    return out


def _quiet_coco(dataset: dict) -> COCO:
    coco = COCO()
    coco.dataset = dataset
    with contextlib.redirect_stdout(io.StringIO()):
        coco.createIndex()
    return coco


def _gt_coco(coco_gt) -> COCO:
    if isinstance(coco_gt, COCO):
        return coco_gt
    if isinstance(coco_gt, Mapping):
        for key in ("images", "annotations", "categories"):
            if not isinstance(coco_gt.get(key), list):
                found = type(coco_gt.get(key)).__name__ if key in coco_gt else "no such key"
                raise ConfigError(f"expected a COCO ground-truth dict with a list {key!r}, found {found}")
        # COCOeval writes into the annotations it evaluates ('ignore', RLE segmentations): copy them
        return _quiet_coco({**coco_gt, "annotations": [dict(a) for a in coco_gt["annotations"]]})
    hint = " (load a file with tablesim.dataset.coco.load_coco first)" if isinstance(coco_gt, (str, Path)) else ""
    found = type(coco_gt).__name__
    raise ConfigError(f"expected coco_gt as a pycocotools COCO or a COCO dict, found {found}{hint}")


def _check_gt(gt: COCO, iou_type: str) -> None:
    need = ("area", "iscrowd", "segmentation" if iou_type == "segm" else "bbox")
    for ann in gt.dataset.get("annotations", []):
        missing = [k for k in need if k not in ann]
        if missing:
            raise ConfigError(
                f"expected ground-truth annotation {ann.get('id')!r} to have {list(need)} for {iou_type} AP, "
                f"found it without {missing}"
            )


def _check_results(results: list, gt: COCO, iou_type: str) -> None:
    image_ids, cat_ids = set(gt.getImgIds()), set(gt.getCatIds())
    for k, r in enumerate(results):
        if not isinstance(r, Mapping):
            raise ConfigError(f"expected results[{k}] as a dict, found {type(r).__name__}")
        for key in ("image_id", "category_id", "score"):
            if key not in r:
                raise ConfigError(f"expected results[{k}] to have {key!r}, found keys {sorted(r)}")
        if r["image_id"] not in image_ids:
            raise ConfigError(
                f"expected results[{k}] to name an image of the ground truth, found image_id {r['image_id']!r} "
                f"(ground truth has {len(image_ids)} images)"
            )
        if r["category_id"] not in cat_ids:
            raise ConfigError(
                f"expected results[{k}] to name a category in {sorted(cat_ids)}, found {r['category_id']!r}"
            )
        score = r["score"]
        if isinstance(score, bool) or not isinstance(score, (int, float, np.number)) or not math.isfinite(score):
            raise ConfigError(f"expected results[{k}]['score'] as a finite number, found {score!r}")
        seg = r.get("segmentation")
        if iou_type == "segm" or "bbox" not in r:
            if not isinstance(seg, Mapping) or "size" not in seg or not isinstance(seg.get("counts"), (str, bytes)):
                raise ConfigError(
                    f"expected results[{k}]['segmentation'] as compressed RLE {{'size': [H, W], 'counts': str}}, "
                    f"found {seg!r:.80}"
                )
            img = gt.imgs[r["image_id"]]
            if "height" in img and "width" in img and list(seg["size"]) != [img["height"], img["width"]]:
                raise ConfigError(
                    f"expected results[{k}]['segmentation'] of size [{img['height']}, {img['width']}] "
                    f"(image {r['image_id']}), found {list(seg['size'])}"
                )
        elif len(r["bbox"]) != 4:
            raise ConfigError(f"expected results[{k}]['bbox'] as [x, y, w, h], found {r['bbox']!r}")


def _nan_if_missing(value: float) -> float:
    return float("nan") if value < 0 else float(value)


def coco_ap(coco_gt, results, iou_type: str = "segm") -> dict:
    """COCO average precision of ``results`` against ``coco_gt`` with pycocotools' COCOeval (quietly).

    ``coco_gt`` is a ``pycocotools.coco.COCO`` (e.g. from ``tablesim.dataset.coco.load_coco``) or a COCO dict;
    ``results`` a list as made by :func:`coco_results` (or the path of such a JSON file);
    ``iou_type`` ``"segm"`` or ``"bbox"``.
    Every ground-truth image is evaluated (an image without results counts its objects as missed).

    Returns plain floats on COCO's own 0..1 scale (as the paper's Table 2 reports mAP 0.39 / 0.46):
    ``{"mAP": AP@[.50:.95], "AP50", "AP75", "per_class": {category name: AP@[.50:.95]}, "stats": [the 12
    COCOeval summary numbers]}`` (``per_class`` is keyed by category id instead if two categories share a
    name). ``per_class`` averages ``eval["precision"][:, :, k, area "all", maxDets 100]``
    over IoU thresholds and recall levels, ignoring -1 (COCOeval's own rule for ``stats[0]``); a class without
    ground truth, like every COCOeval -1, is ``nan``. An empty ``results`` list scores 0.0 (every object missed).
    """
    if iou_type not in ("segm", "bbox"):
        raise ConfigError(f"expected iou_type 'segm' or 'bbox', found {iou_type!r}")
    gt = _gt_coco(coco_gt)
    if isinstance(results, (str, Path)):
        try:
            results = json.loads(Path(results).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"expected a readable COCO results JSON file at {results}, found: {exc}") from None
    if not isinstance(results, list):
        raise ConfigError(f"expected results as a list of COCO result dicts, found {type(results).__name__}")
    _check_gt(gt, iou_type)
    _check_results(results, gt, iou_type)
    with contextlib.redirect_stdout(io.StringIO()):
        if results:
            dt = gt.loadRes([dict(r) for r in results])  # loadRes adds keys to each dict: copy them
        else:
            dt = _quiet_coco({"images": list(gt.dataset["images"]), "categories": list(gt.dataset["categories"]),
                              "annotations": []})
        ev = COCOeval(gt, dt, iouType=iou_type)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    stats = [_nan_if_missing(float(s)) for s in ev.stats]
    precision = ev.eval["precision"]  # [T, R, K, A, M]
    a = ev.params.areaRngLbl.index("all")
    m = int(np.argmax(ev.params.maxDets))
    names = [gt.cats[c].get("name", c) for c in ev.params.catIds]
    if len(set(names)) != len(names):
        names = list(ev.params.catIds)  # repeated names: key by category id instead
    per_class = {}
    for k, name in enumerate(names):
        p = precision[:, :, k, a, m]
        valid = p[p > -1]
        per_class[name] = float(valid.mean()) if valid.size else float("nan")
    return {"mAP": stats[0], "AP50": stats[1], "AP75": stats[2], "per_class": per_class, "stats": stats}
