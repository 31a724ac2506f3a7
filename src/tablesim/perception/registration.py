"""Batched rigid registration of model point sets to observed point clouds: coherent point drift and ICP.

One implementation runs on numpy (float64) or torch (CPU or GPU); every function works on a batch of B
independent problems padded to common sizes, with 0/1 weights marking the real entries:

- ``X`` (B, N, 3) observed points, ``xw`` (B, N) their weights;
- ``Y`` (B, M, 3) model points in the model frame, ``Yn`` (B, M, 3) their outward normals, ``yw`` (B, M);
- ``R`` (B, 3, 3), ``t`` (B, 3): model-to-camera transforms ``x ~ R y + t``.

Rigid CPD with the scale fixed at 1 (Myronenko & Song, "Point Set Registration: Coherent Point Drift", TPAMI
2010, Fig. 2 with s = 1). The GMM centroids are the posed model points ``R y_m + t`` with priors ``pi_m``
(uniform over the model points visible under the current pose: front-facing normals), plus a uniform outlier
component of weight ``w``. E-step::

    P_mn = pi_m exp(-|x_n - R y_m - t|^2 / 2s2) / (sum_k pi_k exp(-|x_n - R y_k - t|^2 / 2s2) + c),
    c    = (2 pi s2)^(3/2) w / (1 - w) / N            (pi sums to 1; the paper's M/N with pi_m = 1/M)

M-step (minimise ``Q = 1/(2 s2) sum P_mn |x_n - R y_m - t|^2 + 3/2 N_P log s2`` with ``N_P = sum P_mn``)::

    mu_x = X^T P^T 1 / N_P,  mu_y = Y^T P 1 / N_P,  Xh = X - mu_x,  Yh = Y - mu_y
    A = Xh^T P^T Yh = U S V^T,  R = U diag(1, 1, det(U V^T)) V^T,  t = mu_x - R mu_y
    s2 = (tr(Xh^T d(P^T 1) Xh) - 2 tr(A^T R) + tr(Yh^T d(P 1) Yh)) / (3 N_P)

The paper's ``s2 = (tr(Xh^T d(P^T 1) Xh) - s tr(A^T R)) / (3 N_P)`` substitutes the optimal scale
``s = tr(A^T R) / tr(Yh^T d(P1) Yh)``; with s fixed at 1 that substitution is invalid and the full expansion of
``sum P |Xh_n - R Yh_m|^2`` above must be used (dropping the model term underestimates s2 and freezes the EM early).
"""

from __future__ import annotations

import math

import numpy as np

from tablesim import lens
from tablesim.geometry import CameraIntrinsics, dist_coefficients

S2_FLOOR = 1e-7  # m^2, (0.3 mm)^2: the variance never goes below this
#: exponents of the CPD's Gaussians are cut at this value: exp(-60) ~ 1e-26 is nothing beside the outlier term, and
#: it keeps float32 out of subnormal numbers (exp below about -87), which made every later product many times slower
EXP_FLOOR = -60.0


class Backend:
    """The few array operations the registration needs, for numpy or torch."""

    def __init__(self, lib: str = "numpy", device: str | None = None, dtype: str = "float64"):
        self.lib = lib
        if lib == "numpy":
            self.xp = np
            self.dtype = np.dtype(dtype)
            self.device = "cpu"
        elif lib == "torch":
            import torch

            self.xp = torch
            self.dtype = getattr(torch, dtype)
            self.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        else:
            raise ValueError(f"expected backend 'numpy' or 'torch', found {lib!r}")

    def asarray(self, a):
        if self.lib == "numpy":
            return np.asarray(a, dtype=self.dtype)
        if isinstance(a, self.xp.Tensor):
            return a.to(device=self.device, dtype=self.dtype)
        return self.xp.as_tensor(np.asarray(a), dtype=self.dtype, device=self.device)

    def asindex(self, a):
        if self.lib == "numpy":
            return np.asarray(a, dtype=np.int64)
        return self.xp.as_tensor(np.asarray(a), dtype=self.xp.int64, device=self.device)

    def numpy(self, a) -> np.ndarray:
        if self.lib == "numpy":
            return np.asarray(a)
        return a.detach().cpu().numpy()

    def eye(self, B: int):
        e = self.asarray(np.eye(3))
        return e[None].repeat(B, 1, 1) if self.lib == "torch" else np.repeat(e[None], B, axis=0)

    def min(self, a, axis: int):
        return a.min(axis=axis) if self.lib == "numpy" else a.min(dim=axis).values

    def clip_min(self, a, lo: float):
        return np.maximum(a, lo) if self.lib == "numpy" else a.clamp(min=lo)

    def clip_min_(self, a, lo: float):
        """``a`` clipped below at ``lo``, in place."""
        return np.maximum(a, lo, out=a) if self.lib == "numpy" else a.clamp_(min=lo)

    def cross(self, a, b):
        return np.cross(a, b) if self.lib == "numpy" else self.xp.linalg.cross(a, b)

    def stack(self, arrays, axis: int):
        return np.stack(arrays, axis=axis) if self.lib == "numpy" else self.xp.stack(arrays, dim=axis)

    def gather_rows(self, a, idx):
        """a (B, M, k), idx (B, N) -> (B, N, k)."""
        if self.lib == "numpy":  # flat indices: several times faster than take_along_axis at these sizes
            B, M, k = a.shape
            return a.reshape(B * M, k)[_flat(idx, M)].reshape(idx.shape[0], idx.shape[1], k)
        return self.xp.gather(a, 1, idx[:, :, None].expand(-1, -1, a.shape[2]))

    def take(self, a, idx):
        """a (B, M), idx (B, K) -> (B, K)."""
        if self.lib == "numpy":
            return a.reshape(-1)[_flat(idx, a.shape[1])].reshape(idx.shape)
        return self.xp.gather(a, 1, idx)

    def visible_first(self, vis):
        """(B, K) indices of each row's entries with ``vis`` > 0 first (in order), then the others; K is the
        largest count of such entries in a row (at least 1)."""
        k = max(1, int(self.numpy((vis > 0).sum(axis=1)).max()))
        if self.lib == "numpy":
            return np.argsort(vis <= 0, axis=1, kind="stable")[:, :k]
        return self.xp.argsort((vis <= 0).to(self.xp.uint8), dim=1, stable=True)[:, :k]

    def exp_(self, a):
        return np.exp(a, out=a) if self.lib == "numpy" else a.exp_()

    def concat(self, arrays, axis: int):
        return np.concatenate(arrays, axis=axis) if self.lib == "numpy" else self.xp.cat(arrays, dim=axis)

    def where(self, c, a, b):
        return self.xp.where(c, a, b)


# ---------------------------------------------------------------------------------------------------- helpers


def _flat(idx: np.ndarray, M: int) -> np.ndarray:
    """Row indices ``idx`` (B, K) into rows of length ``M`` as indices into the flattened (B * M) array."""
    return (idx + (np.arange(idx.shape[0]) * M)[:, None]).reshape(-1)


def rowdot(bk: Backend, a, b):
    """(...,) dot products of the last axes of ``a`` and ``b`` (..., 3): an einsum, several times faster than
    ``(a * b).sum(axis=-1)`` over so short an axis."""
    return bk.xp.einsum("...k,...k->...", a, b)


def wsum(bk: Backend, wts, a):
    """(B, k) weighted sums ``sum_m wts_m a_m`` of ``a`` (B, M, k) with ``wts`` (B, M), as a matrix product."""
    return (wts[:, None, :] @ a)[:, 0, :]


def posed(bk: Backend, Y, R, t):
    """(B, M, 3) model points under the transforms."""
    return Y @ R.swapaxes(1, 2) + t[:, None, :]


def sq_dists(bk: Backend, X, Q):
    """(B, M, N) squared distances between posed model points Q (B, M, 3) and observations X (B, N, 3)."""
    d = rowdot(bk, Q, Q)[:, :, None] + rowdot(bk, X, X)[:, None, :] - 2.0 * (Q @ X.swapaxes(1, 2))
    return bk.clip_min(d, 0.0)


def front_facing(bk: Backend, Yn, yny, R, t, yw, eye):
    """(B, M) 0/1: the posed model points whose normal faces the camera centre ``eye`` (B, 3), times ``yw``.
    ``yny`` (B, M): ``rowdot(Yn, Y)`` of the model points, which stays the same over the iterations: the posed
    normal's dot product with the ray from the eye, ``R n . (R y + t - eye) = n . y + n . R^T (t - eye)``, is
    then a (B, M, 3) x (B, 3, 1) product."""
    v = R.swapaxes(1, 2) @ (t - eye)[:, :, None]
    f = (yny + (Yn @ v)[:, :, 0]) < 0
    return f * yw


#: entries of the flattened 3x3 matrix whose products give its cofactors: C = X[_C1] X[_C2] - X[_C3] X[_C4]
_C1, _C2 = np.array([4, 5, 3, 2, 0, 1, 1, 2, 0]), np.array([8, 6, 7, 7, 8, 6, 5, 3, 4])
_C3, _C4 = np.array([5, 3, 4, 1, 2, 0, 2, 0, 1]), np.array([7, 8, 6, 8, 6, 7, 4, 5, 3])
#: from this batch size on, numpy's rotations come from the polar iteration (numpy's batched SVD costs ~5-10 us
#: per 3x3 matrix; the iteration's cost is mostly per call)
POLAR_MIN_BATCH = 48


def _polar_rotations(A: np.ndarray, iters: int = 8):
    """(B, 3, 3) float64 orthogonal polar factors of A by Newton's iteration with Higham's scaling,
    ``X <- (g X + X^{-T} / g) / 2``, ``g = (|X^{-1}| / |X|)^(1/2)``, in the flat (9, B) layout (the inverse
    from cofactors), and (B,) bool: the rows where it is the Kabsch rotation (det A clearly positive, converged);
    the polar factor of a matrix with det > 0 is U V^T of its SVD, the Kabsch rotation."""
    X = np.ascontiguousarray(A.reshape(-1, 9).T, dtype=np.float64)
    scale = np.sqrt(np.einsum("ib,ib->b", X, X))
    X = X / np.maximum(scale, 1e-300)
    ok = (X[:3] * (X[_C1[:3]] * X[_C2[:3]] - X[_C3[:3]] * X[_C4[:3]])).sum(axis=0) > 1e-9
    X[:, ~ok] = np.eye(3).reshape(9, 1)
    for _ in range(iters):
        C = X[_C1] * X[_C2] - X[_C3] * X[_C4]  # det(X) X^{-T}
        C /= (X[:3] * C[:3]).sum(axis=0)
        g = np.sqrt(np.sqrt(np.einsum("ib,ib->b", C, C) / np.einsum("ib,ib->b", X, X)))
        X = 0.5 * (g * X + C / g)
    R = X.T.reshape(-1, 3, 3)
    err = np.abs(R @ R.swapaxes(1, 2) - np.eye(3)).max(axis=(1, 2))
    return R, ok & (err < 1e-9)


def proper_rotation(bk: Backend, A):
    """Closest rotations U diag(1, 1, det(U V^T)) V^T to the (B, 3, 3) matrices A (Kabsch/Umeyama).

    numpy, large batches: from :func:`_polar_rotations` where det A > 0, the SVD for the other rows."""
    if bk.lib == "numpy" and len(A) >= POLAR_MIN_BATCH:
        R, ok = _polar_rotations(A)
        if not ok.all():
            R[~ok] = _svd_rotation(bk, A[~ok])
        return R.astype(A.dtype)
    return _svd_rotation(bk, A)


def _svd_rotation(bk: Backend, A):
    U, _, Vh = bk.xp.linalg.svd(A)
    d = bk.xp.linalg.det(U @ Vh)
    ones = d * 0 + 1
    D = bk.stack([ones, ones, d], axis=1)
    return (U * D[:, None, :]) @ Vh


def rodrigues(bk: Backend, w):
    """(B, 3, 3) rotations exp([w]x) of rotation vectors w (B, 3)."""
    theta = bk.xp.sqrt((w * w).sum(axis=1))
    small = theta < 1e-12
    th = bk.where(small, theta * 0 + 1.0, theta)
    k = w / th[:, None]
    z = k[:, 0] * 0
    Kx = bk.stack([bk.stack([z, -k[:, 2], k[:, 1]], 1), bk.stack([k[:, 2], z, -k[:, 0]], 1),
                   bk.stack([-k[:, 1], k[:, 0], z], 1)], 1)
    s = bk.where(small, z, bk.xp.sin(th))[:, None, None]
    c = bk.where(small, z, 1.0 - bk.xp.cos(th))[:, None, None]
    return bk.eye(len(w)) + s * Kx + c * (Kx @ Kx)


def _zeros_eye(bk: Backend, X, eye):
    return X[:, 0, :] * 0 if eye is None else eye


# ---------------------------------------------------------------------------------------------------- CPD


def initial_variance(bk: Backend, X, xw, Q, pi):
    """The paper's initial s2: mean squared distance over all weighted (model, observation) pairs / 3.

    The pair weights ``pi_m xw_n`` factor, so the mean is ``E|q|^2 + E|x|^2 - 2 E[q] . E[x]`` under the two
    weightings: O(B (M + N)) instead of forming the (B, M, N) distances."""
    sp = bk.clip_min(pi.sum(axis=1), 1e-12)
    sx = bk.clip_min(xw.sum(axis=1), 1e-12)
    mq = wsum(bk, pi, Q) / sp[:, None]
    mx = wsum(bk, xw, X) / sx[:, None]
    eq = (pi * rowdot(bk, Q, Q)).sum(axis=1) / sp
    ex = (xw * rowdot(bk, X, X)).sum(axis=1) / sx
    return bk.clip_min(eq + ex - 2.0 * (mq * mx).sum(axis=1), 1e-12) / 3.0


def _gaussians(bk: Backend, Q, X, XX, pi, inv):
    """(B, M, N) ``E_mn = pi_m exp(-|x_n - q_m|^2 inv)`` with the exponent cut at ``EXP_FLOOR`` (invisible model
    points, ``pi_m = 0``, land there too). The whole exponent ``log pi_m - inv |q_m|^2 + 2 inv q_m . x_n -
    inv |x_n|^2`` is one matrix product of augmented coordinates ``[2 inv q, log pi - inv |q|^2, 1]`` and
    ``[x, 1, -inv |x|^2]``, so the (B, M, N) array is written once, then clipped and exponentiated in place."""
    lead = bk.xp.log(bk.clip_min(pi, 1e-30)) - rowdot(bk, Q, Q) * inv[:, None]  # (B, M)
    one_q, one_x = Q[:, :, :1] * 0 + 1, X[:, :, :1] * 0 + 1
    Qa = bk.concat([Q * (2.0 * inv)[:, None, None], lead[:, :, None], one_q], 2)
    Xa = bk.concat([X, one_x, -(XX * inv[:, None])[:, :, None]], 2)
    E = Qa @ Xa.swapaxes(1, 2)
    return bk.exp_(bk.clip_min_(E, EXP_FLOOR))


def cpd_rigid(bk: Backend, X, xw, Y, Yn, yw, R, t, w: float = 0.1, iters: int = 20, s2=None,
              visibility: bool = True, eye=None):
    """Batched rigid CPD with fixed scale (module docstring). Returns ``(R, t, s2)``.

    ``visibility``: the mixture priors are uniform over the model points that face the camera (at ``eye``,
    (B, 3), default the origin) under the current pose, recomputed each iteration; otherwise uniform over all
    (textbook CPD). The posterior matrix P is never formed: with ``E = pi exp(-D / 2 s2)`` and
    ``r_n = xw_n / (sum_m E_mn + c)``, ``P 1 = E r``, ``P^T 1 = r * sum_m E_mn`` and ``P X = E (r X)``.
    """
    eye = _zeros_eye(bk, X, eye)
    Nn = bk.clip_min(xw.sum(axis=1), 1.0)
    XX = rowdot(bk, X, X)
    yny = rowdot(bk, Yn, Y)
    for _ in range(iters):
        Q = posed(bk, Y, R, t)
        vis = front_facing(bk, Yn, yny, R, t, yw, eye) if visibility else yw
        vis = bk.where((vis.sum(axis=1) > 3)[:, None], vis, yw)  # never let the model vanish
        pi = vis / bk.clip_min(vis.sum(axis=1), 1.0)[:, None]
        if s2 is None:
            s2 = initial_variance(bk, X, xw, Q, pi)
        inv = 1.0 / (2.0 * s2)
        # only the visible model points (pi > 0) take part; the others would only add exp(EXP_FLOOR) terms
        idx = bk.visible_first(pi)
        Qv, Yv, pi = bk.gather_rows(Q, idx), bk.gather_rows(Y, idx), bk.take(pi, idx)
        E = _gaussians(bk, Qv, X, XX, pi, inv)
        c = (2.0 * math.pi * s2) ** 1.5 * (w / (1.0 - w)) / Nn
        S = ((pi[:, None, :] * 0 + 1) @ E)[:, 0, :]  # (B, N): sum over the model points, as a product
        r = xw / (S + c[:, None])
        PrX = E @ bk.concat([r[:, :, None], X * r[:, :, None]], 2)  # (B, M, 4): P 1 and P X in one product
        P1, PX = PrX[:, :, 0], PrX[:, :, 1:]
        Pt1 = r * S  # (B, N)
        NP = bk.clip_min(P1.sum(axis=1), 1e-12)
        mu_x = wsum(bk, Pt1, X) / NP[:, None]
        mu_y = wsum(bk, P1, Yv) / NP[:, None]
        A = PX.swapaxes(1, 2) @ Yv - NP[:, None, None] * (mu_x[:, :, None] * mu_y[:, None, :])
        R = proper_rotation(bk, A)
        t = mu_x - (R @ mu_y[:, :, None])[:, :, 0]
        Xc, Yc = X - mu_x[:, None, :], Yv - mu_y[:, None, :]
        Xh2 = (Pt1 * rowdot(bk, Xc, Xc)).sum(axis=1)
        Yh2 = (P1 * rowdot(bk, Yc, Yc)).sum(axis=1)
        trAR = (A * R).sum(axis=(1, 2))
        s2 = bk.clip_min((Xh2 - 2.0 * trAR + Yh2) / (3.0 * NP), S2_FLOOR)
    return R, t, s2


# ---------------------------------------------------------------------------------------------------- ICP


def nearest_visible(bk: Backend, X, Q, vis):
    """Index (B, N) of the nearest visible posed model point to each observation, the point (B, N, 3) and the
    distance (B, N). The (B, N, M) score matrix keeps the model points along its last, contiguous axis, where
    ``argmin`` is several times faster than across rows, and only the visible model points (and as many others
    as the problem with the most visible ones has more) take part."""
    idx = bk.visible_first(vis)
    Qv, vis_v = bk.gather_rows(Q, idx), bk.take(vis, idx)
    # |q|^2 - 2 x . q (+ a penalty on the invisible padding) as one product of augmented coordinates
    # [x, 1] and [-2 q, |q|^2 + penalty]: the (B, N, M) array is written once
    lead = rowdot(bk, Qv, Qv) + (1.0 - vis_v) * 1e6
    E = bk.concat([X, X[:, :, :1] * 0 + 1], 2) @ bk.concat([Qv * -2.0, lead[:, :, None]], 2).swapaxes(1, 2)
    j = bk.take(idx, E.argmin(axis=2))
    q = bk.gather_rows(Q, j)
    dx = X - q
    d = bk.xp.sqrt(rowdot(bk, dx, dx))
    return j, q, d


def icp_point_to_plane(bk: Backend, X, xw, Y, Yn, yw, R, t, iters: int = 10, max_dist: float = 0.01,
                       min_dist: float = 0.003, visibility: bool = True, eye=None, first: int = 0,
                       total: int | None = None):
    """Batched point-to-plane ICP: each observation to its nearest visible posed model point, residual along
    that point's normal, weights ``1 / (1 + (d / tau)^2)`` cut at ``3 tau``, ``tau`` shrinking from
    ``max_dist`` to ``min_dist``. Returns ``(R, t, step)``, ``step`` (B,) the norm of the last update
    (rotation vector in rad and translation in m). ``first`` and ``total``: these are iterations ``first ..
    first + iters - 1`` of a schedule of ``total`` (default ``iters``), so one run can go on from another."""
    eye = _zeros_eye(bk, X, eye)
    step = None
    yny = rowdot(bk, Yn, Y)
    total = iters if total is None else total
    for it in range(first, first + iters):
        tau = max_dist * (min_dist / max_dist) ** (it / max(1, total - 1))
        Q = posed(bk, Y, R, t)
        vis = front_facing(bk, Yn, yny, R, t, yw, eye) if visibility else yw
        j, q, d = nearest_visible(bk, X, Q, vis)
        n = bk.gather_rows(Yn, j) @ R.swapaxes(1, 2)
        wgt = xw * (d < 3.0 * tau) / (1.0 + (d / tau) ** 2)
        r = rowdot(bk, X - q, n)  # (B, N)
        J = bk.concat([bk.cross(q, n), n], 2)
        H = (J * wgt[:, :, None]).swapaxes(1, 2) @ J
        # Levenberg damping relative to H's scale: keeps the step finite along a symmetry's null direction
        lam = 1e-4 * (H * bk.asarray(np.eye(6))[None]).sum(axis=(1, 2)) / 6.0 + 1e-12
        H = H + lam[:, None, None] * bk.asarray(np.eye(6))[None]
        g = wsum(bk, wgt * r, J)[:, :, None]
        xi = bk.xp.linalg.solve(H, g)[:, :, 0]
        dR = rodrigues(bk, xi[:, :3])
        R = dR @ R
        t = (dR @ t[:, :, None])[:, :, 0] + xi[:, 3:]
        step = bk.xp.sqrt((xi * xi).sum(axis=1))
    return R, t, step


# ---------------------------------------------------------------------------------------------------- scores


def fit_scores(bk: Backend, X, xw, Y, Yn, yw, R, t, depth, K, tau: float = 0.005, free_tol: float = 0.01,
               eye=None, lateral: float = 0.015, dist=()):
    """Per problem: ``(inlier fraction of observations within tau of the visible model's surface (point to
    plane of the nearest visible model point, which must lie within ``lateral``), fraction of visible
    model points that violate free space)``. A posed visible model point violates free space when the depth
    image, at the pixel it projects to, measures a surface more than ``free_tol`` behind it (the camera would
    have seen the model there instead). ``depth`` (H, W) backend array, ``K`` 3x3 numpy; ``eye`` (B, 3) the
    camera centre in the coordinates of X and Y (default the origin: X in the camera frame). ``dist``: the
    camera's OpenCV lens coefficients ``(k1, k2, p1, p2, k3)``: model points then project through the lens
    (``lens.distort_xy``; a ray outside the lens's ideal canvas counts as outside the image)."""
    eye = _zeros_eye(bk, X, eye)
    Q = posed(bk, Y, R, t)
    vis = front_facing(bk, Yn, rowdot(bk, Yn, Y), R, t, yw, eye)
    j, q, d = nearest_visible(bk, X, Q, vis)
    n = bk.gather_rows(Yn, j) @ R.swapaxes(1, 2)
    d_plane = abs(rowdot(bk, X - q, n))
    Nn = bk.clip_min(xw.sum(axis=1), 1.0)
    inl = (xw * ((d_plane < tau) & (d < lateral))).sum(axis=1) / Nn
    if depth is None:
        return inl, inl * 0
    H, W = depth.shape
    Q = Q - eye[:, None, :]
    z = bk.clip_min(Q[:, :, 2], 1e-3)
    xn, yn = Q[:, :, 0] / z, Q[:, :, 1] / z
    in_canvas = None
    if dist_coefficients(dist):
        x0, x1, y0, y1 = lens.canvas_bounds(CameraIntrinsics.from_K(K, W, H, dist))
        in_canvas = (xn >= x0) & (xn <= x1) & (yn >= y0) & (yn <= y1)
        xn, yn = lens.distort_xy(xn, yn, dist)
    u = xn * float(K[0, 0]) + float(K[0, 2])
    v = yn * float(K[1, 1]) + float(K[1, 2])
    if bk.lib == "torch":
        ui, vi = bk.xp.round(u).long(), bk.xp.round(v).long()
    else:
        ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
    inside = (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
    if in_canvas is not None:
        inside = inside & in_canvas
    ui, vi = bk.where(inside, ui, ui * 0), bk.where(inside, vi, vi * 0)
    zo = depth.reshape(-1)[vi * W + ui]
    viol = inside & (zo > 0) & (zo > z + free_tol)
    nv = bk.clip_min(vis.sum(axis=1), 1.0)
    violation = (vis * viol).sum(axis=1) / nv
    return inl, violation
