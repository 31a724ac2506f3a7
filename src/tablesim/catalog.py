"""The object catalog: classes, their meshes, model points, diameters, symmetries and resting poses.

Files (under ``assets/``, made by ``tools/make_meshes.py`` through the importer, ``tablesim.objects``):

- ``catalog.json``: ``{"classes": [{"name", "category_id", "mesh", "sets", "stable_poses", "stable_probs"}]}``
  (``mesh`` relative to ``assets/``; poses flattened row-major); every class written by the importer (the
  built-ins too: ``tablesim objects add``, ``tablesim.objects``) also has ``"file_origin"`` (see below),
  ``"watertight"`` (false: an open scan, accepted as given), ``"source"`` (the file it came from, or the stored
  mesh for one handed over in memory, its units and sha256), ``"collision"``, where the file had a texture or vertex
  colours ``"texture"``: ``{"image": "textures/<name>.png", "uv": "textures/<name>.uv.npy", "from": ...}``
  (``tablesim.objects.appearance``; drawn with a preset's ``appearance: texture``; a missing file is a warning
  and the class is drawn in its hue), and may have ``"collision": "decomposed"`` with ``"collision_parts"``
  (a parts file, see below; default ``"hull"``: MuJoCo's convex hull of the mesh) and ``"render_mesh"`` (a
  simplified copy of a dense mesh, drawn and simulated in its place; it keeps no texture coordinates);
- ``models_info.json``: BOP models info, millimetres, keyed by category id as a string, in the model frame;
- ``meshes/<name>.obj``: triangle meshes in metres (watertight unless the entry says otherwise).
- ``collision/<name>.obj`` (imported, ``collision: decomposed``): the convex parts (``tablesim.objects.collision``),
  model frame, metres, one OBJ object (``o part_NN``) per part; ``meshes/<name>.simplified.obj`` (a dense import):
  the mesh decimated for rendering and physics, in the same format (one object). Read by :func:`load_parts`.

A user catalog (``tablesim objects add|import-bop --catalog DIR``) is a folder with the same three parts.

Frames and units. Everything an :class:`ObjectClass` holds is in metres, in the object's *model frame*: origin
at the centre of the mesh's axis-aligned 3D bounding box, z up, i.e. +z is the object's natural upright
direction and its base faces -z (BOP's rule; DESIGN.md).

The model file's own frame. An imported mesh is stored re-centred on its bounding box; ``file_origin`` (3,) m is
where the origin of the file as given lies in the model frame, so ``T_obj_file = translate(file_origin)`` maps
the file's points (scaled to metres) into the model frame. Poses written to COCO and BOP files are those of the
file (``ObjectClass.to_file_frame``: ``T_cam_file = T_cam_obj @ T_obj_file``), and so are the BOP ``models/``
PLYs and their ``models_info`` (``tablesim.dataset.bop``); readers convert back (``from_file_frame``). The
built-in classes are centred files: their ``T_obj_file`` is the identity and nothing changes for them.

Stable poses. ``stable_poses[i]`` is a 4x4 ``T_rest_obj``: it maps model-frame points into a *rest frame*
whose xy-plane is the table top (z up, z = 0 on the table) and whose origin lies on the table directly below
the model origin. Its rotation part is the smallest rotation that turns the object's downward-facing contact
direction (a face of its convex hull) to point along -z; its translation is ``(0, 0, h)``, with ``h`` the
height that puts the lowest mesh vertex exactly at z = 0. An object resting in pose ``i``, turned by a yaw
``psi`` about the vertical and set down at table point ``p`` is therefore at
``T_world_obj = T_world_table @ translate(p) @ rot_z(psi) @ stable_poses[i]``. ``stable_probs[i]`` is the
quasi-static probability of landing that way when dropped at random (``trimesh.poses.compute_stable_poses``,
uniform density). Poses that a continuous symmetry makes identical are one pose; copies related by a discrete
symmetry (the six faces of a cube) are kept as separate poses.

Symmetries. ``symmetries_discrete`` (k, 4, 4) lists rotations ``S`` with ``S(mesh) == mesh``, the identity
first (BOP's ``models_info.json`` omits the identity; its translations are millimetres there, metres here).
``symmetries_continuous`` lists ``(axis, offset)`` pairs: the mesh is unchanged by any rotation about the line
through ``offset`` along ``axis``. When a class lists two continuous axes (only the sphere), together they
generate all of SO(3): every rotation about the centre is a symmetry. BOP's format cannot say that directly;
a BOP tool that samples each listed axis on its own sees a subset of the true symmetries.

Model points. ``model_points`` (n >= 1000, 3) is a deterministic, roughly evenly spaced sample of the surface
(``MODEL_POINTS`` points, seeded by the category id), computed at load time; ``model_normals`` holds the
outward unit normal of the face each point lies on.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.distance import cdist, pdist

from tablesim.errors import AppearanceWarning, AssetError, DatasetError, unknown
from tablesim.io import read_json, read_png
from tablesim.paths import assets_dir

CATALOG_FILE = "catalog.json"
MODELS_INFO_FILE = "models_info.json"
MODEL_POINTS = 2048  # surface samples per class
MIN_MODEL_POINTS = 1000
MODEL_POINT_SEED = 20240  # + category id
ORIGIN_TOL = 1e-6  # m, model origin vs. bounding-box centre
ROTATION_TOL = 1e-6  # orthonormality of stored rotations
MM = 1e-3  # metres per millimetre
DIAMETER_CHUNK = 4096  # hull vertices per block of the pairwise diameter search


@dataclass(frozen=True, eq=False)
class ObjectClass:
    """One object class. Arrays are read-only, float64 metres in the model frame (see the module docstring).

    Attributes
    ----------
    name : str
    category_id : int, 1..K
    mesh_path : Path to the mesh file
    vertices : (n, 3) float64, m
    faces : (m, 3) int64, outward (counter-clockwise) winding
    diameter : float, m, the largest distance between two vertices
    extents : (3,) float64, m, size of the axis-aligned bounding box
    symmetries_discrete : (k, 4, 4) float64, identity first, translations in m
    symmetries_continuous : tuple of (axis (3,) unit, offset (3,) m)
    model_points : (p, 3) float64, m, surface samples, p >= MIN_MODEL_POINTS
    model_normals : (p, 3) float64, outward unit normals at ``model_points``
    stable_poses : (s, 4, 4) float64, ``T_rest_obj``, translation in m
    stable_probs : (s,) float64, sums to 1
    sets : tuple of str, e.g. ("thesis", "grasp")
    T_obj_file : (4, 4) float64, maps points of the mesh file as given (m) into the model frame (a translation;
        the identity for the built-in classes)
    watertight : bool, False for an imported open mesh (rendered as given; simulated by its collision shape)
    collision : ``"hull"`` (MuJoCo's convex hull of the drawn mesh) or ``"decomposed"`` (``collision_parts``)
    collision_parts : tuple of (vertices (n, 3) float64 m, faces (m, 3) int64), convex, model frame
    visual : (vertices, faces) of the mesh drawn and simulated when it is not the model itself (a dense mesh
        simplified at import), else None; the model (``vertices``, ``faces``) stays what metrics and BOP use
    texture : Path to the class's own texture image (RGB PNG), or None (no appearance of its own: drawn in its hue)
    face_uv : (m, 3, 2) float32 texture coordinates of each face corner (OBJ convention: v up), or None
    """

    name: str
    category_id: int
    mesh_path: Path
    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray = field(repr=False)
    diameter: float
    extents: np.ndarray = field(repr=False)
    symmetries_discrete: np.ndarray = field(repr=False)
    symmetries_continuous: tuple[tuple[np.ndarray, np.ndarray], ...] = field(repr=False)
    model_points: np.ndarray = field(repr=False)
    model_normals: np.ndarray = field(repr=False)
    stable_poses: np.ndarray = field(repr=False)
    stable_probs: np.ndarray = field(repr=False)
    sets: tuple[str, ...] = ()
    T_obj_file: np.ndarray = field(default_factory=lambda: _frozen(np.eye(4)), repr=False)
    watertight: bool = True
    texture: Path | None = None
    face_uv: np.ndarray | None = field(default=None, repr=False)

    collision: str = "hull"
    collision_parts: tuple[tuple[np.ndarray, np.ndarray], ...] = field(default=(), repr=False)
    visual: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @functools.cached_property
    def texture_image(self) -> np.ndarray | None:
        """(H, W, 3) uint8 RGB of ``texture`` (row 0 the image's top), read once; None without a texture."""
        return None if self.texture is None else read_png(self.texture, "rgb")

    @property
    def visual_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (n, 3) m, faces (m, 3)) that the scene draws and, with ``collision: hull``, simulates."""
        return self.visual if self.visual is not None else (self.vertices, self.faces)

    @functools.cached_property
    def visual_watertight(self) -> bool:
        """True when :attr:`visual_mesh` is a closed solid (then it gives the object's inertia)."""
        if self.visual is None:
            return self.watertight
        return bool(trimesh.Trimesh(*self.visual, process=False).is_watertight)

    @property
    def has_file_offset(self) -> bool:
        """True when the model file's frame differs from the model frame (an off-centre imported file)."""
        return not np.array_equal(self.T_obj_file, np.eye(4))

    def to_file_frame(self, T_x_obj: np.ndarray) -> np.ndarray:
        """``T_x_file`` (4, 4): a pose of the model frame turned into the pose of the model file as given."""
        T_x_obj = np.asarray(T_x_obj, dtype=np.float64)
        return T_x_obj @ self.T_obj_file if self.has_file_offset else T_x_obj

    def from_file_frame(self, T_x_file: np.ndarray) -> np.ndarray:
        """``T_x_obj`` (4, 4): the inverse of :meth:`to_file_frame`."""
        T_x_file = np.asarray(T_x_file, dtype=np.float64)
        if not self.has_file_offset:
            return T_x_file
        T_file_obj = np.eye(4)
        T_file_obj[:3, 3] = -self.T_obj_file[:3, 3]
        return T_x_file @ T_file_obj

    @functools.cached_property
    def mesh(self) -> trimesh.Trimesh:
        """The mesh as a ``trimesh.Trimesh`` (cached and shared: ``.copy()`` it before changing it)."""
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @property
    def is_symmetric(self) -> bool:
        """True when the class has any symmetry besides the identity."""
        return len(self.symmetries_discrete) > 1 or len(self.symmetries_continuous) > 0


class Catalog:
    """The object classes, ordered by category id. Look up by ``get(name)`` or ``by_id(category_id)``."""

    def __init__(self, classes: Sequence[ObjectClass], root: Path):
        self.root = Path(root)
        self._classes = tuple(sorted(classes, key=lambda c: c.category_id))
        self._by_name = {c.name: c for c in self._classes}
        self._by_id = {c.category_id: c for c in self._classes}

    @property
    def classes(self) -> tuple[ObjectClass, ...]:
        return self._classes

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self._classes)

    @property
    def category_ids(self) -> tuple[int, ...]:
        return tuple(c.category_id for c in self._classes)

    @property
    def set_names(self) -> tuple[str, ...]:
        return tuple(sorted({s for c in self._classes for s in c.sets}))

    def get(self, name: str) -> ObjectClass:
        """The class called ``name``; ConfigError listing the valid names if there is none."""
        if name not in self._by_name:
            raise unknown("object class", name, self.names)
        return self._by_name[name]

    def by_id(self, category_id: int) -> ObjectClass:
        """The class with ``category_id``; ConfigError listing the valid ids if there is none."""
        if category_id not in self._by_id:
            raise unknown("category id", category_id, self.category_ids)
        return self._by_id[category_id]

    def in_set(self, set_name: str) -> tuple[ObjectClass, ...]:
        """The classes of one set ("thesis", "grasp"), ordered by id."""
        if set_name not in self.set_names:
            raise unknown("object set", set_name, self.set_names)
        return tuple(c for c in self._classes if set_name in c.sets)

    def __len__(self) -> int:
        return len(self._classes)

    def __iter__(self) -> Iterator[ObjectClass]:
        return iter(self._classes)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __repr__(self) -> str:
        return f"Catalog({', '.join(self.names)}; root={str(self.root)!r})"


# -------------------------------------------------------------------------------------------------- loading


def load_catalog(assets: Path | str | None = None) -> Catalog:
    """Load (once per folder, then from a cache) the catalog under ``assets`` (default: tablesim's assets/).

    Raises AssetError when a file is missing or broken: a catalog entry without a required key, a mesh that
    does not parse, has no faces, is not watertight or is not centred on its bounding box.
    """
    root = Path(assets) if assets is not None else assets_dir()
    return _load_cached(root.resolve())


def clear_catalog_cache() -> None:
    """Forget every loaded catalog, so the next ``load_catalog`` reads the files again."""
    _load_cached.cache_clear()


@functools.lru_cache(maxsize=8)
def _load_cached(root: Path) -> Catalog:
    catalog_path, info_path = root / CATALOG_FILE, root / MODELS_INFO_FILE
    entries = _field(_read_json(catalog_path), "classes", catalog_path, "the top level")
    if not isinstance(entries, list) or not entries:
        raise AssetError(f"{catalog_path}: expected 'classes' to be a non-empty list, found {entries!r}")
    info = _read_json(info_path)
    classes = [_load_class(e, i, root, catalog_path, info, info_path) for i, e in enumerate(entries)]
    _check_unique(classes, catalog_path)
    return Catalog(classes, root)


def _read_json(path: Path):
    return read_json(path, AssetError, "; regenerate it with tools/make_meshes.py")


def _field(record, key: str, path: Path, where: str):
    if not isinstance(record, dict):
        found = type(record).__name__
        raise AssetError(f"{path}: expected an object with key {key!r} in {where}, found a {found}")
    if key not in record:
        raise AssetError(f"{path}: expected key {key!r} in {where}, found keys {sorted(record)}")
    return record[key]


def _check_unique(classes: list[ObjectClass], path: Path) -> None:
    for attribute in ("name", "category_id"):
        values = [getattr(c, attribute) for c in classes]
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            raise AssetError(f"{path}: expected unique class {attribute}s, found repeats of {repeated}")


def _load_class(entry, index: int, root: Path, catalog_path: Path, info, info_path: Path) -> ObjectClass:
    where = f"classes[{index}]"
    name = str(_field(entry, "name", catalog_path, where))
    where = f"class {name!r}"
    category_id = _field(entry, "category_id", catalog_path, where)
    if not isinstance(category_id, int) or isinstance(category_id, bool) or category_id < 1:
        raise AssetError(
            f"{catalog_path}: expected {where} to have an integer category_id >= 1, found {category_id!r}"
        )
    mesh_path = root / str(_field(entry, "mesh", catalog_path, where))
    watertight = entry.get("watertight", True)
    if not isinstance(watertight, bool):
        raise AssetError(f"{catalog_path}: expected 'watertight' of {where} to be true or false, found {watertight!r}")
    vertices, faces = load_mesh(mesh_path, solid=watertight)
    origin = _as_array(entry.get("file_origin", [0.0, 0.0, 0.0]), (3,), catalog_path, f"file_origin of {where}")
    record = _model_info(info, category_id, name, info_path)
    sym_discrete, sym_continuous = _symmetries(record, info_path, name)
    poses, probs = _stable_poses(entry, catalog_path, where)
    _check_rest_heights(poses, vertices, catalog_path, where)
    collision, parts, visual = _physics_shapes(entry, root, catalog_path, where)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    points, normals = sample_model_points(mesh, MODEL_POINTS, MODEL_POINT_SEED + category_id)
    return ObjectClass(
        name=name,
        category_id=category_id,
        mesh_path=mesh_path,
        vertices=_frozen(vertices),
        faces=_frozen(faces),
        diameter=mesh_diameter(vertices),
        extents=_frozen(vertices.max(0) - vertices.min(0)),
        symmetries_discrete=_frozen(sym_discrete),
        symmetries_continuous=sym_continuous,
        model_points=_frozen(points),
        model_normals=_frozen(normals),
        stable_poses=_frozen(poses),
        stable_probs=_frozen(probs),
        sets=_sets(_field(entry, "sets", catalog_path, where), catalog_path, where),
        T_obj_file=_frozen(_translation(origin)),
        watertight=watertight,
        **_texture(entry.get("texture"), root, len(faces), catalog_path, where),
        collision=collision,
        collision_parts=parts,
        visual=visual,
    )


def _texture(record, root: Path, n_faces: int, path: Path, where: str) -> dict:
    """``texture`` and ``face_uv`` of a class's ``"texture"`` entry (empty without one). A missing file is an
    AppearanceWarning naming it (the class is then drawn in its hue); a broken one an AssetError."""
    if record is None:
        return {}
    if not (isinstance(record, dict) and isinstance(record.get("image"), str) and isinstance(record.get("uv"), str)):
        raise AssetError(f"{path}: expected 'texture' of {where} to name its 'image' (PNG) and 'uv' (.npy) files, "
                         f"found {record!r}")
    image, uv_file = root / record["image"], root / record["uv"]
    for f in (image, uv_file):
        if not f.is_file():
            warnings.warn(f"{path}: expected the texture file {f} of {where}, found none; it is drawn in its hue",
                          AppearanceWarning, stacklevel=5)
            return {}
    try:
        uv = np.load(uv_file, allow_pickle=False)
        read_png(image, "rgb")
    except (OSError, ValueError, DatasetError) as exc:
        raise AssetError(f"{path}: expected readable texture files of {where}, found an error: {exc}") from exc
    if uv.shape != (n_faces, 3, 2) or not np.isfinite(uv).all():
        raise AssetError(f"{uv_file}: expected ({n_faces}, 3, 2) finite texture coordinates (one per face corner of "
                         f"{where}), found an array of shape {uv.shape}")
    return {"texture": image, "face_uv": _frozen(uv.astype(np.float32))}


COLLISION_SHAPES = ("hull", "decomposed")


def _physics_shapes(entry: dict, root: Path, path: Path, where: str):
    """(collision, parts, visual) of a catalog entry: see :class:`ObjectClass`."""
    collision = entry.get("collision", "hull")
    if collision not in COLLISION_SHAPES:
        raise AssetError(f"{path}: expected 'collision' of {where} to be one of {', '.join(COLLISION_SHAPES)}, "
                         f"found {collision!r}")
    parts = ()
    if collision == "decomposed":
        parts = tuple((_frozen(v), _frozen(f)) for v, f in load_parts(root / str(_field(entry, "collision_parts",
                                                                                          path, where))))
    visual = None
    if "render_mesh" in entry:
        meshes = load_parts(root / str(entry["render_mesh"]), convex=False)
        if len(meshes) != 1:
            raise AssetError(f"{path}: expected the render_mesh of {where} to hold one mesh, found {len(meshes)}")
        visual = (_frozen(meshes[0][0]), _frozen(meshes[0][1]))
    return collision, parts, visual


PARTS_DIGITS = 9  # decimals of the parts files (metres): 1 nm


def parts_obj_text(parts) -> str:
    """OBJ text of meshes [(vertices (n, 3) m, faces (m, 3))], one object ``part_NN`` each, global 1-based indices."""
    lines, base = [], 1
    for k, (vertices, faces) in enumerate(parts):
        lines.append(f"o part_{k:02d}")
        lines += ["v " + " ".join(f"{x:.{PARTS_DIGITS}f}" for x in row)
                  for row in np.round(np.asarray(vertices, np.float64), PARTS_DIGITS) + 0.0]
        lines += [f"f {a} {b} {c}" for a, b, c in np.asarray(faces, np.int64) + base]
        base += len(vertices)
    return "\n".join(lines) + "\n"


def load_parts(path: Path, convex: bool = True) -> list[tuple[np.ndarray, np.ndarray]]:
    """The meshes of a parts file (:func:`parts_obj_text`): [(vertices (n, 3) float64 m, faces (m, 3) int64)].

    Raises AssetError unless the file exists and every object has >= 4 finite vertices and faces indexing its own
    vertices, and (``convex``) encloses a volume (a collision part)."""
    path = Path(path)
    if not path.is_file():
        raise AssetError(f"expected a collision parts file at {path}, found none")
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise AssetError(f"expected a parts file of OBJ objects (o, v, f lines) at {path}, found: {exc}") from exc
    return parse_parts(text, path, convex)


def parse_parts(text: str, path: Path | str, convex: bool = True) -> list[tuple[np.ndarray, np.ndarray]]:
    """The meshes of parts-file ``text`` (:func:`load_parts`, ``path`` naming it in errors)."""
    objects: list[tuple[list, list]] = []
    try:
        for line in text.splitlines():
            key, _, rest = line.partition(" ")
            if key == "o":
                objects.append(([], []))
            elif key in ("v", "f") and objects:
                objects[-1][0 if key == "v" else 1].append([float(x) if key == "v" else int(x) for x in rest.split()])
        offset, out = 0, []
        for vertices, faces in objects:
            v, f = np.array(vertices, np.float64).reshape(-1, 3), np.array(faces, np.int64).reshape(-1, 3) - 1 - offset
            offset += len(v)
            if len(v) < 4 or not len(f) or f.min() < 0 or f.max() >= len(v) or not np.isfinite(v).all():
                raise ValueError(f"part {len(out)} with {len(v)} vertices and {len(f)} faces indexing "
                                 f"{f.min(initial=0)}..{f.max(initial=0)}")
            if convex and trimesh.Trimesh(v, f, process=False).volume <= 0:
                raise ValueError(f"part {len(out)} encloses no volume")
            out.append((v, f))
    except (ValueError, UnicodeDecodeError) as exc:
        raise AssetError(f"expected a parts file of OBJ objects (o, v, f lines) at {path}, found: {exc}") from exc
    if not out:
        raise AssetError(f"expected at least one object (an 'o' line) in the parts file {path}, found none")
    return out


def _translation(offset: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = offset
    return T


def _sets(value, path: Path, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
        raise AssetError(f"{path}: expected 'sets' of {where} to be a list of names, found {value!r}")
    return tuple(value)


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array)
    array.setflags(write=False)
    return array


# ---------------------------------------------------------------------------------------------------- meshes


def load_mesh(path: Path, solid: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Read and check a catalog mesh: vertices (n, 3) float64 m and faces (m, 3) int64.

    Raises AssetError unless the file exists, parses as a triangle mesh with faces, is watertight with
    consistent outward winding (only checked when ``solid``: imported open meshes are accepted as they are),
    and has its origin at the centre of its bounding box (within ORIGIN_TOL).
    """
    path = Path(path)
    if not path.is_file():
        raise AssetError(f"expected a mesh file at {path}, found none")
    try:
        mesh = trimesh.load_mesh(path, process=True)
    except Exception as error:  # trimesh raises many types on broken files
        raise AssetError(f"expected a readable triangle mesh in {path}, found an error: {error}") from error
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise AssetError(f"expected a triangle mesh with faces in {path}, found no faces")
    if solid:
        _check_solid(mesh, path)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    centre = (vertices.min(0) + vertices.max(0)) / 2
    if np.abs(centre).max() > ORIGIN_TOL:
        raise AssetError(
            f"expected the model origin of {path} at its bounding-box centre, "
            f"found the centre at {np.round(centre, 9).tolist()} m"
        )
    return vertices, np.asarray(mesh.faces, dtype=np.int64)


def _check_solid(mesh: trimesh.Trimesh, path: Path) -> None:
    if not mesh.is_watertight:
        open_edges = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
        raise AssetError(
            f"expected a watertight mesh in {path}, found {open_edges} boundary edges "
            f"({len(mesh.faces)} faces)"
        )
    if not mesh.is_winding_consistent or mesh.volume <= 0:
        raise AssetError(
            f"expected consistent outward face winding in {path}, found "
            f"winding_consistent={mesh.is_winding_consistent}, volume={mesh.volume:.3g} m^3"
        )


def mesh_diameter(vertices: np.ndarray) -> float:
    """Largest distance (m) between two of the (n, 3) ``vertices`` of a solid (BOP's model diameter)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    hull = vertices[ConvexHull(vertices).vertices]
    if len(hull) <= DIAMETER_CHUNK:
        return float(pdist(hull).max())
    return _large_diameter(hull)


def _large_diameter(hull: np.ndarray) -> float:
    """The exact diameter of many (n, 3) hull points without an n x n matrix: a lower bound ``best`` from a few
    farthest-point hops, then only points that can be the end of a longer chord (``|p - c| + R > best`` about
    the box centre ``c``) are compared, in blocks."""
    centre = (hull.min(0) + hull.max(0)) / 2
    radius = np.linalg.norm(hull - centre, axis=1)
    a, best = hull[int(np.argmax(radius))], 0.0
    for _ in range(4):
        far = np.linalg.norm(hull - a, axis=1)
        best, a = max(best, float(far.max())), hull[int(np.argmax(far))]
    ends = hull[radius + radius.max() > best]
    blocks = (cdist(ends[i:i + DIAMETER_CHUNK], ends[i:]).max() for i in range(0, len(ends), DIAMETER_CHUNK))
    return float(max([best, *blocks]))


def sample_model_points(mesh: trimesh.Trimesh, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` roughly evenly spaced surface points (count, 3) and their face normals (count, 3).

    Deterministic for a given mesh and seed: 6 x ``count`` seeded uniform samples, thinned so no two are
    closer than a radius (shrunk until at least ``count`` remain), the first ``count`` kept.
    """
    points, face_index = trimesh.sample.sample_surface(mesh, 6 * count, seed=seed)
    radius = np.sqrt(mesh.area / (2.5 * count))
    while True:
        kept, mask = trimesh.points.remove_close(points, radius)
        if len(kept) >= count:
            normals = mesh.face_normals[face_index[mask][:count]]
            return np.asarray(kept[:count], dtype=np.float64), np.asarray(normals, dtype=np.float64)
        radius *= 0.85


# -------------------------------------------------------------------------------------------- info and poses


def _model_info(info, category_id: int, name: str, info_path: Path) -> dict:
    if not isinstance(info, dict) or str(category_id) not in info:
        found = sorted(info) if isinstance(info, dict) else type(info).__name__
        raise AssetError(
            f"{info_path}: expected an entry for category id {category_id} ({name}), found {found}"
        )
    record = info[str(category_id)]
    if not isinstance(record, dict):
        raise AssetError(f"{info_path}: expected an object for category id {category_id}, found {record!r}")
    return record


def _symmetries(record: dict, path: Path, name: str):
    """Discrete (k, 4, 4) in metres with the identity first, and continuous ((axis, offset m), ...)."""
    where = f"the entry of {name!r}"
    flat = record.get("symmetries_discrete", [])
    flat = _as_array(flat, (-1, 16), path, f"symmetries_discrete of {name!r}")
    discrete = flat.reshape(-1, 4, 4).copy()
    discrete[:, :3, 3] *= MM
    for matrix in discrete:
        _check_rotation(matrix, path, f"a discrete symmetry of {name!r}")
    discrete = np.concatenate([np.eye(4)[None], discrete])
    continuous = []
    for sym in record.get("symmetries_continuous", []):
        axis = _as_array(_field(sym, "axis", path, where), (3,), path, f"a symmetry axis of {name!r}")
        offset = _as_array(_field(sym, "offset", path, where), (3,), path, f"a symmetry offset of {name!r}")
        if np.linalg.norm(axis) < 1e-9:
            raise AssetError(f"{path}: expected a non-zero symmetry axis for {name!r}, found {axis.tolist()}")
        continuous.append((_frozen(axis / np.linalg.norm(axis)), _frozen(offset * MM)))
    return discrete, tuple(continuous)


def _stable_poses(entry: dict, path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    poses = _as_array(_field(entry, "stable_poses", path, where), (-1, 16), path, f"stable_poses of {where}")
    probs = _as_array(_field(entry, "stable_probs", path, where), (-1,), path, f"stable_probs of {where}")
    poses = poses.reshape(-1, 4, 4)
    if len(poses) == 0 or len(poses) != len(probs) or abs(probs.sum() - 1.0) > 1e-6 or (probs < 0).any():
        raise AssetError(
            f"{path}: expected {where} to have as many stable_probs as stable_poses (>= 1), "
            f"non-negative and summing to 1; found {len(poses)} poses, probs {probs.tolist()}"
        )
    for pose in poses:
        _check_rotation(pose, path, f"a stable pose of {where}")
    return poses, probs


def _check_rest_heights(poses: np.ndarray, vertices: np.ndarray, path: Path, where: str) -> None:
    """Each stable pose must put the lowest vertex on the table (z = 0) and the origin above z's axis."""
    lowest = np.array([(vertices @ pose[2, :3]).min() + pose[2, 3] for pose in poses])
    if np.abs(lowest).max() > ORIGIN_TOL or np.abs(poses[:, :2, 3]).max() > ORIGIN_TOL:
        raise AssetError(
            f"{path}: expected each stable pose of {where} to rest the mesh on z = 0 with no x/y offset, "
            f"found lowest points at z = {np.round(lowest, 9).tolist()} m, x/y offsets "
            f"{np.round(poses[:, :2, 3], 9).tolist()} m"
        )


def _as_array(value, shape: tuple[int, ...], path: Path, what: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
        if shape[0] == -1 and array.size == 0:
            return np.zeros((0, *shape[1:]))
        array = array.reshape(shape) if len(shape) == array.ndim else None
    except (TypeError, ValueError):
        array = None
    if array is None or (shape[0] != -1 and array.shape != shape) or not np.isfinite(array).all():
        expected = "x".join("n" if s == -1 else str(s) for s in shape)
        found = repr(value) if len(repr(value)) < 200 else repr(value)[:200] + "..."
        raise AssetError(f"{path}: expected {what} as a {expected} array of finite numbers, found {found}")
    return array


def _check_rotation(matrix: np.ndarray, path: Path, what: str) -> None:
    rotation = matrix[:3, :3]
    ok = np.allclose(rotation.T @ rotation, np.eye(3), atol=ROTATION_TOL) and np.linalg.det(rotation) > 0
    if not ok or not np.allclose(matrix[3], [0, 0, 0, 1]):
        raise AssetError(
            f"{path}: expected {what} to be a rigid 4x4 transform (rotation, det +1), "
            f"found {np.round(matrix, 6).tolist()}"
        )
