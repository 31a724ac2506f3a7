"""Collision geometry of imported objects: convex decomposition (CoACD) and simplification of dense meshes.

MuJoCo collides a mesh geom through its convex hull, so a bowl or cup drawn from one mesh is solid to physics.
An object imported with ``collision: decomposed`` is simulated by a set of convex parts instead (CoACD,
Wei et al., "Approximate convex decomposition for 3D meshes with collision-aware concavity and tree search",
SIGGRAPH 2022): a sphere can rest inside a bowl, an object can lean into a cup. ``hull`` keeps MuJoCo's hull of
the whole mesh (the built-in classes).

- :func:`concavity`: how far the mesh's convex hull lies from the mesh, as a fraction of its bounding-box diagonal;
  ``auto`` picks ``decomposed`` above ``CollisionConfig.concavity`` (a bowl, cup or torus), else ``hull``.
- :func:`decompose`: the convex parts, ``(vertices (n, 3) m, faces (m, 3))`` each, in the model frame, at most
  ``part_vertices`` vertices a part. An open (non-watertight) mesh is first given a wall (:func:`thicken`): CoACD
  wants a closed manifold, and its own voxel remeshing of a thin shell takes minutes.
- :func:`simplify`: a mesh above ``max_faces`` faces decimated (quadric error, ``fast-simplification``) for
  rendering and physics; the catalog keeps the original for ``models/``, model points and metrics.

Everything is deterministic: fixed CoACD seed and parameters, seeded hull samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from tablesim.errors import AssetError, ConfigError

COLLISION_MODES = ("auto", "hull", "decomposed")
CONCAVITY_SAMPLES = 2048  # points on the hull surface whose distance to the mesh measures concavity
CONCAVITY_SEED = 17
INSTALL = "pip install 'tablesim[objects]' (or: pip install coacd fast-simplification)"


@dataclass(frozen=True)
class CollisionConfig:
    """How import builds an object's physics shape. Lengths in metres, fractions of the bounding-box diagonal.

    mode : ``auto`` (``decomposed`` when :func:`concavity` exceeds ``concavity``, else ``hull``), ``hull`` or
        ``decomposed``
    concavity : the ``auto`` threshold, a fraction of the bounding-box diagonal
    max_faces : meshes with more faces are simplified to this many for rendering and physics
    part_vertices : vertex budget of each convex part
    max_parts : at most this many parts (CoACD merges the closest ones beyond it)
    coacd_threshold : CoACD's concavity threshold (its own normalisation; lower: more, tighter parts)
    shell_wall : wall given to an open mesh before decomposition, fraction of its largest extent ...
    min_wall : ... but at least this, m
    """

    mode: str = "auto"
    concavity: float = 0.03
    max_faces: int = 20_000
    part_vertices: int = 48
    max_parts: int = 32
    coacd_threshold: float = 0.1
    shell_wall: float = 0.03
    min_wall: float = 0.002
    seed: int = 0
    resolution: int = 800  # CoACD's surface samples per concavity evaluation
    mcts_iterations: int = 30  # CoACD's tree search (its defaults 150, 20, 3 take several times longer)
    mcts_nodes: int = 8
    mcts_max_depth: int = 2

    def __post_init__(self):
        if self.mode not in COLLISION_MODES:
            raise ConfigError(f"expected --collision one of {', '.join(COLLISION_MODES)}, found {self.mode!r}")
        if not 0.0 < self.concavity < 1.0:
            raise ConfigError(f"expected a concavity threshold in (0, 1) (a fraction of the bounding-box diagonal), "
                              f"found {self.concavity!r}")
        if self.max_faces < 100 or self.part_vertices < 4 or self.max_parts < 1:
            raise ConfigError(f"expected max_faces >= 100, part_vertices >= 4 and max_parts >= 1, found "
                              f"{self.max_faces}, {self.part_vertices}, {self.max_parts}")


def concavity(mesh: trimesh.Trimesh) -> float:
    """The largest distance from seeded samples of the convex hull's surface to the mesh, divided by the bounding
    box diagonal: 0 for a convex solid, about 0.4 for a bowl. Works for open meshes too (an open cup's missing
    lid is far from its walls)."""
    hull = mesh.convex_hull
    points, _ = trimesh.sample.sample_surface(hull, CONCAVITY_SAMPLES, seed=CONCAVITY_SEED)
    _, distance, _ = trimesh.proximity.closest_point(mesh, points)
    return float(distance.max() / np.linalg.norm(mesh.extents))


def choose_mode(mesh: trimesh.Trimesh, config: CollisionConfig) -> str:
    """``hull`` or ``decomposed`` for ``config.mode`` (``auto`` measures :func:`concavity`)."""
    if config.mode != "auto":
        return config.mode
    return "decomposed" if concavity(mesh) > config.concavity else "hull"


def simplify(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh | None:
    """``mesh`` decimated to at most ``max_faces`` faces (quadric error metric), or None when it has no more
    than that already."""
    if len(mesh.faces) <= max_faces:
        return None
    try:
        import fast_simplification
    except ImportError as exc:
        raise ConfigError(f"simplifying a mesh of {len(mesh.faces)} faces needs fast-simplification: "
                          f"{INSTALL}") from exc
    vertices, faces = fast_simplification.simplify(np.asarray(mesh.vertices, np.float64),
                                                   np.asarray(mesh.faces, np.int64),
                                                   target_reduction=1.0 - (max_faces - 2) / len(mesh.faces))
    out = trimesh.Trimesh(vertices, faces, process=True)
    out.remove_unreferenced_vertices()
    return out


def thicken(mesh: trimesh.Trimesh, wall: float) -> trimesh.Trimesh:
    """An open shell made a closed solid: the surface, a copy moved ``wall`` m inwards along the vertex normals
    (flipped), and a strip of faces along every boundary edge. "Inwards" is against the normals when they point
    away from the hull's centre on the whole (the usual winding), else along them."""
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    trimesh.repair.fix_winding(mesh)
    centre = mesh.convex_hull.center_mass
    outward = ((mesh.triangles_center - centre) * mesh.face_normals * mesh.area_faces[:, None]).sum() >= 0
    normals = mesh.vertex_normals if outward else -mesh.vertex_normals
    faces = mesh.faces if outward else mesh.faces[:, ::-1]
    n = len(mesh.vertices)
    boundary = trimesh.grouping.group_rows(np.sort(_directed_edges(faces), axis=1), require_count=1)
    a, b = _directed_edges(faces)[boundary].T
    solid = trimesh.Trimesh(np.vstack([mesh.vertices, mesh.vertices - wall * normals]),
                            np.vstack([faces, faces[:, ::-1] + n, np.column_stack([b, a, a + n]),
                                       np.column_stack([b, a + n, b + n])]), process=True)
    return solid


def _directed_edges(faces: np.ndarray) -> np.ndarray:
    return np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def decompose(mesh: trimesh.Trimesh, config: CollisionConfig, source: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex parts of ``mesh`` (model frame, m): ``[(vertices (n, 3) float64, faces (m, 3) int64)]``, each the
    convex hull of a CoACD part, n <= ``config.part_vertices``; ordered by their lowest corner (z, y, x) so the
    order does not depend on CoACD's. Raises AssetError naming ``source`` when CoACD fails or gives no part."""
    try:
        import coacd
    except ImportError as exc:
        raise ConfigError(f"--collision decomposed needs coacd: {INSTALL}; or pass --collision hull") from exc
    solid = mesh
    if not mesh.is_watertight:
        solid = thicken(mesh, max(config.min_wall, config.shell_wall * float(mesh.extents.max())))
    coacd.set_log_level("error")
    try:
        raw = coacd.run_coacd(
            coacd.Mesh(np.asarray(solid.vertices, np.float64), np.asarray(solid.faces, np.int32)),
            threshold=config.coacd_threshold, max_convex_hull=config.max_parts,
            preprocess_mode="auto" if solid.is_watertight else "on", resolution=config.resolution,
            mcts_nodes=config.mcts_nodes, mcts_iterations=config.mcts_iterations,
            mcts_max_depth=config.mcts_max_depth, decimate=True, max_ch_vertex=config.part_vertices,
            seed=config.seed)
    except Exception as exc:  # CoACD raises RuntimeError and others on meshes it cannot cut
        raise AssetError(f"expected a convex decomposition of {source}, found an error in CoACD: {exc}; pass "
                         "--collision hull to simulate its convex hull instead") from exc
    parts = [_part(v, f) for v, f in raw]
    parts = [p for p in parts if p is not None]
    if not parts:
        raise AssetError(f"expected a convex decomposition of {source} with at least one part of non-zero volume, "
                         f"found {len(raw)} parts, none with volume; pass --collision hull")
    return sorted(parts, key=lambda p: tuple(np.round(p[0].min(0)[::-1], 9)) + (len(p[0]),))


def _part(vertices, faces) -> tuple[np.ndarray, np.ndarray] | None:
    """The convex hull of one CoACD part as (vertices, faces), or None when it is flat."""
    try:
        hull = trimesh.convex.convex_hull(np.asarray(vertices, np.float64))
    except Exception:  # qhull refuses flat or tiny point sets
        return None
    if hull.volume <= 0 or len(hull.vertices) < 4:
        return None
    return np.asarray(hull.vertices, np.float64), np.asarray(hull.faces, np.int64)
