"""A plain textbook dense rigid CPD (Myronenko & Song 2010, Fig. 2, scale fixed at 1), for benchmarks only.

No tricks: one problem at a time, the full M x N posterior matrix P formed explicitly, uniform mixture weights
over all model points (no visibility), stop when the relative change of the negative log-likelihood is below
``tol`` or after ``max_iter`` iterations. ``register`` runs it from each given initial rotation and keeps the
result with the smallest final variance.
"""

from __future__ import annotations

import math

import numpy as np


def cpd_rigid(X: np.ndarray, Y: np.ndarray, R: np.ndarray, t: np.ndarray, w: float = 0.1, max_iter: int = 50,
              tol: float = 1e-5):
    """Register model points Y (M, 3) to observations X (N, 3) from (R, t). Returns (R, t, s2, iterations)."""
    N, D = X.shape
    M = len(Y)
    TY = Y @ R.T + t
    s2 = ((X[None, :, :] - TY[:, None, :]) ** 2).sum() / (D * M * N)
    L_old = np.inf
    n_iter = 0
    for _ in range(max_iter):
        n_iter += 1
        d2 = ((X[None, :, :] - TY[:, None, :]) ** 2).sum(axis=2)  # (M, N)
        G = np.exp(-d2 / (2 * s2))
        c = (2 * math.pi * s2) ** (D / 2) * w / (1 - w) * M / N
        den = G.sum(axis=0) + c
        P = G / den
        L = -np.log(den).sum() + D * N * math.log(s2) / 2
        NP = P.sum()
        mu_x = X.T @ P.sum(axis=0) / NP
        mu_y = Y.T @ P.sum(axis=1) / NP
        Xh, Yh = X - mu_x, Y - mu_y
        A = Xh.T @ P.T @ Yh
        U, _, Vt = np.linalg.svd(A)
        C = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
        R = U @ C @ Vt
        t = mu_x - R @ mu_y
        s2 = (np.sum(P.sum(axis=0) * (Xh ** 2).sum(axis=1)) - 2 * np.trace(A.T @ R)
              + np.sum(P.sum(axis=1) * (Yh ** 2).sum(axis=1))) / (NP * D)
        s2 = max(s2, 1e-10)
        TY = Y @ R.T + t
        if abs(L_old - L) <= tol * abs(L):
            break
        L_old = L
    return R, t, s2, n_iter


def register(X: np.ndarray, Y: np.ndarray, rotations: np.ndarray, w: float = 0.1, max_iter: int = 50):
    """Best-of CPD over initial ``rotations`` (h, 3, 3), translation from the centroids. Returns a 4x4 pose."""
    best = None
    for R0 in rotations:
        t0 = X.mean(axis=0) - R0 @ Y.mean(axis=0)
        R, t, s2, _ = cpd_rigid(X, Y, R0, t0, w, max_iter)
        if best is None or s2 < best[2]:
            best = (R, t, s2)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = best[0], best[1]
    return T
