"""Detect a mesh's symmetries: discrete rotations that map it onto itself, continuous axes of revolution.

Kept simple on purpose. Candidates are rotations about the model origin (the bounding-box centre) only:

- discrete: the 23 non-identity rotations of the cube group (signed permutations of the model axes) and the
  rotations by ``360 k / n`` degrees about the z axis (n = 3..12), so an object must be aligned with its model
  axes for its symmetries to be found (a scan in an arbitrary orientation gets none);
- continuous: the x, y and z axes through the origin, each accepted when several unrelated angles
  (``PROBE_ANGLES``) all map the mesh onto itself. Two accepted axes mean a sphere (every rotation).

A rotation ``S`` is accepted when the surface points moved by it lie within ``tolerance`` of the surface: the
``QUANTILE`` quantile of the distances of ``S``-moved surface samples to a denser surface sample (a k-d tree),
so one stray vertex does not veto a symmetry. The tolerance defaults to ``TOLERANCE_FRACTION`` of the diameter.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

TOLERANCE_FRACTION = 0.01  # of the diameter
QUANTILE = 0.99
PROBE_POINTS = 2000  # moved samples
REFERENCE_POINTS = 40000  # the denser sample they are compared with
SAMPLE_SEED = 17
PROBE_ANGLES = np.deg2rad([7.0, 23.0, 41.0, 97.0, 163.0])  # none a multiple of a small-n discrete turn
MAX_ORDER_Z = 12
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def cube_rotations() -> list[np.ndarray]:
    """The 23 non-identity rotations (3, 3) of the cube: signed permutation matrices with determinant +1."""
    mats = []
    for perm in ([0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]):
        for signs in np.ndindex(2, 2, 2):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = 1.0 - 2.0 * np.array(signs)
            if np.linalg.det(m) > 0 and not np.allclose(m, np.eye(3)):
                mats.append(m)
    return mats


def rotation(axis, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about the unit ``axis`` (3,)."""
    return Rotation.from_rotvec(angle * np.asarray(axis, dtype=np.float64)).as_matrix()


class SymmetryTest:
    """``accepts(R)``: whether the (3, 3) rotation ``R`` about the origin maps ``mesh`` onto itself."""

    def __init__(self, mesh: trimesh.Trimesh, tolerance: float | None = None):
        diameter = float(np.linalg.norm(mesh.extents))
        self.tolerance = TOLERANCE_FRACTION * diameter if tolerance is None else float(tolerance)
        reference, _ = trimesh.sample.sample_surface(mesh, REFERENCE_POINTS, seed=SAMPLE_SEED)
        self.probe, _ = trimesh.sample.sample_surface(mesh, PROBE_POINTS, seed=SAMPLE_SEED + 1)
        self.tree = cKDTree(np.vstack([reference, mesh.vertices]))

    def error(self, R: np.ndarray) -> float:
        """The ``QUANTILE`` distance (m) of the moved probe points to the surface sample, capped at twice the
        tolerance (the search stops there: far points are what makes k-d tree queries slow)."""
        cap = 2.0 * self.tolerance
        distances, _ = self.tree.query(self.probe @ np.asarray(R).T, distance_upper_bound=cap)
        return float(np.quantile(np.minimum(distances, cap), QUANTILE))

    def accepts(self, R: np.ndarray) -> bool:
        return self.error(R) <= self.tolerance


def _z_turns() -> list[np.ndarray]:
    angles = {round(360.0 * k / n, 9) for n in range(3, MAX_ORDER_Z + 1) for k in range(1, n)}
    angles = sorted(angles - {90.0, 180.0, 270.0})
    return [rotation(AXES["z"], np.deg2rad(a)) for a in angles]  # quarter and half turns are cube rotations


def detect_symmetries(mesh: trimesh.Trimesh, tolerance: float | None = None) -> tuple[list[np.ndarray], list[tuple]]:
    """``(discrete, continuous)``: non-identity rotations (3, 3) about the origin that map ``mesh`` (model
    frame, m) onto itself, and continuous axes (unit (3,) tuples through the origin).

    With a continuous axis, only the discrete rotations that turn that axis over are kept (one half turn):
    the rest are already rotations about it. With two continuous axes (a sphere) no discrete ones are listed.
    """
    test = SymmetryTest(mesh, tolerance)
    continuous = [axis for axis in AXES.values() if all(test.accepts(rotation(axis, a)) for a in PROBE_ANGLES)]
    if len(continuous) >= 2:
        return [], continuous
    if continuous:
        axis = np.asarray(continuous[0])
        flips = [R for R in cube_rotations() if np.allclose(R @ axis, -axis) and np.isclose(np.trace(R), -1.0)]
        return [R for R in flips if test.accepts(R)][:1], continuous
    return [R for R in cube_rotations() + _z_turns() if test.accepts(R)], []
