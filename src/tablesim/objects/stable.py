"""Stable resting poses of a mesh and their probabilities (``T_rest_obj``; see ``tablesim.catalog``).

trimesh's quasi-static drop probabilities (``trimesh.poses.compute_stable_poses``, uniform density) per face of
the convex hull of what touches the table: the mesh, or a decomposed class's convex parts (with the centre of
mass the scene gives it); resting directions that a continuous symmetry makes equivalent, or that lie within
``MERGE_ANGLE`` of a likelier one, are merged into it; rare poses are dropped and the rest renormalised.
Copies related by a discrete symmetry (the faces of a cube) stay separate poses. The built-in classes
(``tools/make_meshes.py``) and imported ones (``tablesim.objects.importer``) use this one function.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

MIN_STABLE_PROB = 0.02  # stable poses less likely than this are dropped
MAX_STABLE_POSES = 8
MERGE_ANGLE = np.deg2rad(12.0)  # resting directions closer than this are one pose (faceted round bodies)
DOWN = np.array([0.0, 0.0, -1.0])
SNAP_ANGLE = np.deg2rad(3.0)  # a convex parts' resting direction this close to a face of the mesh's hull is that face
#: trimesh's drop probabilities take minutes beyond a few thousand hull faces (87 s at 20k); a denser hull is
#: thinned (its vertices snapped to a grid, the hull of those) to at most this many faces first. The resting
#: heights still come from the full mesh. No built-in class comes near it, so their poses are unchanged.
MAX_HULL_FACES = 2000


def stable_poses(mesh: trimesh.Trimesh, continuous: Sequence = (), center_mass: np.ndarray | None = None,
                 support: trimesh.Trimesh | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distinct stable resting poses ``T_rest_obj`` (k, 4, 4), metres, and their probabilities (k,), summing to 1.

    ``mesh``: vertices in the model frame (m); need not be watertight (the hull is what rests on the table).
    ``continuous``: the mesh's continuous symmetry axes (3,) through the origin; two or more (a sphere) mean
    every orientation is the same resting state, so one pose is returned. ``center_mass`` (3,) m: default the
    solid's (trimesh's, uniform density); an open mesh should pass :func:`shell_center_mass`. ``support``: the
    shape that touches the table when it is not ``mesh`` (a decomposed class's :func:`merged_parts`): its hull
    gives the resting directions and probabilities (each snapped onto a face of the mesh's hull within
    SNAP_ANGLE); the heights still put the lowest ``mesh`` vertex on z = 0.
    """
    if len(continuous) >= 2:
        return rest_pose(mesh, DOWN)[None], np.ones(1)
    resting = resting_hull(mesh if support is None else support)
    if resting is not mesh and center_mass is None:
        center_mass = mesh.center_mass
    with np.errstate(invalid="ignore"):  # trimesh takes square roots of tiny negative numbers on flat hull faces
        transforms, probs = trimesh.poses.compute_stable_poses(resting, center_mass=center_mass)
    downs = -transforms[:, 2, :3]  # the object-frame direction that points down onto the table
    order = np.lexsort((-downs[:, 0], downs[:, 2], -np.round(probs, 6)))
    axis = np.asarray(continuous[0], dtype=np.float64) if len(continuous) else None
    clusters: list[list[int]] = []  # member indices, the likeliest first
    for i in order:
        home = next((c for c in clusters if _rest_angle(downs[i], downs[c[0]], axis) < MERGE_ANGLE), None)
        if home is None:
            clusters.append([i])
        else:
            home.append(i)
    mass = np.array([probs[c].sum() for c in clusters])
    ranked = np.argsort(-np.round(mass, 6), kind="stable")
    keep = [k for k in ranked if mass[k] >= MIN_STABLE_PROB][:MAX_STABLE_POSES] or [ranked[0]]  # (a finely
    # faceted ball without its declared symmetry: every facet is rare)
    chosen = [downs[_representative(clusters[k], downs, axis)] for k in keep]
    if support is not None:
        chosen = [_snapped(d, mesh) for d in chosen]
    poses = np.stack([rest_pose(mesh, d) for d in chosen])
    return poses, mass[keep] / mass[keep].sum()


def _snapped(down: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """``down`` (3,), a resting direction on the support's hull, turned onto the nearest outward face normal of the
    mesh's own hull when that lies within SNAP_ANGLE: convex parts approximate the mesh, and a flat base that
    they tilt by a degree is the mesh's base."""
    normals = mesh.convex_hull.face_normals
    nearest = normals[int(np.argmax(normals @ down))]
    return nearest if np.arccos(np.clip(nearest @ down, -1.0, 1.0)) < SNAP_ANGLE else down


def resting_hull(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """What the drop probabilities are computed on: ``mesh`` itself (trimesh takes its convex hull) unless that
    hull has more than MAX_HULL_FACES faces, else the hull of its vertices snapped to a grid, coarsened until it has
    at most that many."""
    hull = mesh.convex_hull
    if len(hull.faces) <= MAX_HULL_FACES:
        return mesh
    cell = float(hull.extents.max()) / 64
    while True:
        snapped = np.unique(np.round(hull.vertices / cell), axis=0) * cell
        coarse = trimesh.convex.convex_hull(snapped)
        if len(coarse.faces) <= MAX_HULL_FACES:
            return coarse
        cell *= 1.4


def merged_parts(parts) -> trimesh.Trimesh:
    """One mesh of convex parts [(vertices (n, 3) m, faces (m, 3))] (not a solid; its hull is the parts' hull)."""
    return trimesh.util.concatenate([trimesh.Trimesh(v, f, process=False) for v, f in parts])


def parts_center_mass(parts) -> np.ndarray:
    """(3,) m: the centre of mass of convex parts of uniform density, each counted whole (as MuJoCo sums the
    masses of a body's geoms, overlaps twice)."""
    solids = [trimesh.Trimesh(v, f, process=False) for v, f in parts]
    volumes = np.array([s.volume for s in solids])
    return (np.stack([s.center_mass for s in solids]) * volumes[:, None]).sum(0) / volumes.sum()


def shell_center_mass(mesh: trimesh.Trimesh) -> np.ndarray:
    """(3,) m: the centre of mass of the surface as a thin shell of uniform density (an open mesh has no volume;
    MuJoCo's shell inertia, which the scene uses for it, puts the mass there too)."""
    return (mesh.triangles_center * mesh.area_faces[:, None]).sum(0) / mesh.area


def _representative(members: list[int], downs: np.ndarray, axis: np.ndarray | None) -> int:
    """The likeliest member; about a continuous symmetry axis (z), the one whose down points nearest +x."""
    if axis is None:
        return members[0]
    azimuth = np.abs(np.arctan2(downs[members, 1], downs[members, 0]))
    return members[int(np.argmin(np.round(azimuth, 9)))]


def _rest_angle(d1: np.ndarray, d2: np.ndarray, axis: np.ndarray | None) -> float:
    """Angle (rad) between two resting directions, ignoring rotation about a continuous symmetry axis."""
    if axis is None:
        return float(np.arccos(np.clip(d1 @ d2, -1.0, 1.0)))
    return float(abs(np.arccos(np.clip(d1 @ axis, -1, 1)) - np.arccos(np.clip(d2 @ axis, -1, 1))))


def rest_pose(mesh: trimesh.Trimesh, down: np.ndarray) -> np.ndarray:
    """``T_rest_obj`` (4, 4): the smallest rotation turning the model-frame direction ``down`` (3,) to -z, lifted
    so the lowest vertex is at z = 0."""
    axis = np.cross(down, DOWN)
    if np.linalg.norm(axis) < 1e-9:
        rotation = np.eye(3) if down @ DOWN > 0 else Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix()
    else:
        angle = np.arctan2(np.linalg.norm(axis), down @ DOWN)
        rotation = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[2, 3] = -(mesh.vertices @ rotation[2]).min()
    return pose
