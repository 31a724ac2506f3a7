"""Import the user's meshes (OBJ, PLY, STL, GLB/glTF) and BOP model sets into a catalog folder.

A catalog folder has the layout of tablesim's built-in ``assets/`` (``tablesim.catalog``): ``catalog.json``,
``models_info.json`` (BOP, mm, model frame) and ``meshes/<name>.obj`` (metres, re-centred on the bounding box).
Import computes, per mesh:

- units: the file's coordinates times ``UNITS[units]``; a model larger than ``MAX_SIZE`` or smaller than
  ``MIN_SIZE`` across is refused with the ``--units`` that would make it fit (a millimetre file read as metres);
- the model frame: the mesh is re-centred on its bounding box; ``file_origin`` (m) records where the file's
  own origin lies in that frame, so poses written to COCO/BOP are those of the file as given (``origin='keep'``:
  a mesh already centred keeps its coordinates; ``tools/make_meshes.py`` hands the built-ins over so, in memory);
- stable resting poses and their probabilities (``tablesim.objects.stable``) on the collision shape: the
  mesh's convex hull, or for a decomposed class the hull of its convex parts and their centre of mass;
- symmetries: detected (``auto``, ``tablesim.objects.symmetry``), none, a declared continuous z axis, or those a
  BOP ``models_info.json`` gives (converted from the file frame to the model frame);
- ``models_info`` (diameter, box, symmetries in mm); model points are sampled when the catalog loads;
- the physics shape (``tablesim.objects.collision``, ``CollisionConfig``): ``collision: hull`` (MuJoCo's convex
  hull) or ``decomposed`` (CoACD convex parts in ``collision/<name>.obj``; ``auto`` picks it for a clearly
  non-convex mesh), and, for a mesh above ``max_faces`` faces, ``meshes/<name>.simplified.obj``, drawn and
  simulated in place of the original (which stays ``meshes/<name>.obj``, for ``models/``, model points, metrics).

- its own appearance, where it has one: a texture image and UVs, or vertex colours baked into a texture
  (``tablesim.objects.appearance``; ``textures/<name>.png`` and ``.uv.npy``), drawn with ``appearance: texture``.

Open (non-watertight) meshes are accepted and marked ``"watertight": false``. Writing is atomic: the new catalog
is built and loaded (validated) in a temporary folder beside the target, then swapped in, so a failed import
leaves the catalog as it was. The same inputs give the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from tablesim.catalog import (
    CATALOG_FILE,
    MM,
    MODELS_INFO_FILE,
    ORIGIN_TOL,
    clear_catalog_cache,
    load_catalog,
    mesh_diameter,
    parse_parts,
    parts_obj_text,
)
from tablesim.errors import AssetError, ConfigError
from tablesim.io import atomic_write_bytes, current_umask
from tablesim.objects.appearance import read_look
from tablesim.objects.collision import CollisionConfig, choose_mode, decompose, simplify
from tablesim.objects.stable import merged_parts, parts_center_mass, shell_center_mass, stable_poses
from tablesim.objects.symmetry import AXES, detect_symmetries
from tablesim.paths import assets_dir

UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}  # metres per file unit
MM_PER_M = 1000.0
SYMMETRY_MODES = ("auto", "none", "z-continuous")
MIN_SIZE = 0.005  # m, the largest extent of a model must be at least this ...
MAX_SIZE = 2.0  # ... and at most this
MIN_VOLUME_FRACTION = 1e-6  # hull volume / (largest extent)^3 below this: a flat or degenerate mesh
MESH_FORMATS = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
OBJ_DIGITS = 9  # decimals in the stored OBJ files (metres): 1 nm
JSON_DIGITS = 12
NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]{0,62}$")


@dataclass(frozen=True, eq=False)
class Prepared:
    """One class ready to be written: its centred mesh as OBJ text and its two JSON entries."""

    name: str
    category_id: int
    obj_text: str = field(repr=False)
    entry: dict = field(repr=False)  # catalog.json entry
    info: dict = field(repr=False)  # models_info.json entry (mm, model frame)
    files: dict = field(default_factory=dict, repr=False)  # more catalog files: relative path -> bytes (textures)


# ---------------------------------------------------------------------------------------------- reading


def read_mesh(path: str | Path, units: str = "m") -> trimesh.Trimesh:
    """The triangle mesh in ``path`` in metres, in the file's own frame (a multi-part scene is merged).

    Raises AssetError naming the file when it is missing, unreadable, has no faces, encloses no volume, or is
    larger than MAX_SIZE / smaller than MIN_SIZE once scaled (with the ``--units`` that would fit).
    """
    path = Path(path)
    if units not in UNITS:
        raise ConfigError(f"expected --units one of {', '.join(UNITS)}, found {units!r}")
    if not path.is_file():
        raise AssetError(f"expected a mesh file at {path}, found none")
    if path.suffix.lower() not in MESH_FORMATS:
        raise AssetError(f"expected a mesh file ({', '.join(MESH_FORMATS)}) at {path}, found a {path.suffix or 'file'} "
                         "without a mesh extension")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as error:  # trimesh raises many types on broken files
        raise AssetError(f"expected a readable triangle mesh in {path}, found an error: {error}") from error
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise AssetError(f"expected a triangle mesh with faces in {path}, found an empty mesh")
    if not np.isfinite(mesh.vertices).all():
        raise AssetError(f"expected finite vertex coordinates in {path}, found NaN or infinite values")
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, np.float64) * UNITS[units], np.asarray(mesh.faces, np.int64),
                           process=True)
    mesh.remove_unreferenced_vertices()
    _check_size(mesh, path, units)
    _check_volume(mesh, path)
    if mesh.is_watertight:
        mesh.fix_normals()
    return mesh


def _check_size(mesh: trimesh.Trimesh, path: Path, units: str) -> None:
    size = float(mesh.extents.max())
    if MIN_SIZE <= size <= MAX_SIZE:
        return
    fits = [u for u, s in UNITS.items() if MIN_SIZE <= size / UNITS[units] * s <= MAX_SIZE]
    hint = f"; the file is probably in {' or '.join(fits)}: pass --units {fits[0]}" if fits else ""
    raise AssetError(f"expected a model between {MIN_SIZE * 1000:g} mm and {MAX_SIZE:g} m across in {path}, found "
                     f"{size:.4g} m with --units {units}{hint}")


def _check_volume(mesh: trimesh.Trimesh, path: Path) -> None:
    size = float(mesh.extents.max())
    try:
        volume = float(mesh.convex_hull.volume)
    except Exception:  # qhull refuses flat point sets
        volume = 0.0
    if volume < MIN_VOLUME_FRACTION * size**3 or float(mesh.extents.min()) <= 0.0:
        raise AssetError(f"expected a mesh that encloses a volume in {path}, found a flat or degenerate one "
                         f"(extents {np.round(mesh.extents * 1000, 3).tolist()} mm, hull volume {volume:.3g} m^3)")


def clean_name(text: str) -> str:
    """A class name from a file stem: lower case, runs of other characters made ``_``, a leading letter."""
    name = re.sub(r"[^a-z0-9_]+", "_", text.lower()).strip("_")
    return name if name[:1].isalpha() else f"obj_{name}"


# ------------------------------------------------------------------------------------------------ preparing


ORIGINS = ("centre", "keep")


def prepare(source: str | Path | trimesh.Trimesh, name: str, category_id: int, units: str = "m",
            symmetry: str = "auto", sets: Sequence[str] = ("imported",), declared: tuple[list, list] | None = None,
            collision: CollisionConfig | None = None, origin: str = "centre") -> Prepared:
    """Read, scale, centre and analyse one mesh (nothing is written).

    ``source``: a mesh file, or a ``trimesh.Trimesh`` in metres (``tools/make_meshes.py`` hands over the built-in
    classes so): a file is analysed as the catalog will load it (its stored OBJ text read back), an in-memory
    mesh as given, at full precision. ``symmetry``: ``auto`` (detected), ``none`` or ``z-continuous``;
    ``declared`` = (discrete (k, 4, 4) in the file frame, m; continuous [(axis (3,), offset (3,) m in the file
    frame)]) overrides it (BOP-given, or the built-ins' construction). ``collision``: the physics shape (default
    ``CollisionConfig()``: ``auto``, 20k faces). ``origin``: ``centre`` (re-centre on the bounding box, recording
    ``file_origin``) or ``keep`` (a mesh already centred within ``ORIGIN_TOL``, stored with its own coordinates;
    ``file_origin`` is zero).
    """
    where = "the mesh given in memory" if isinstance(source, trimesh.Trimesh) else str(source)
    if not NAME_PATTERN.match(name):
        raise ConfigError(f"expected a class name of lower-case letters, digits and '_' (starting with a letter) for "
                          f"{where}, found {name!r}")
    if symmetry not in SYMMETRY_MODES:
        raise ConfigError(f"expected --symmetry one of {', '.join(SYMMETRY_MODES)}, found {symmetry!r}")
    if origin not in ORIGINS:
        raise ConfigError(f"expected origin one of {', '.join(ORIGINS)}, found {origin!r}")
    raw = _given_mesh(source, units) if isinstance(source, trimesh.Trimesh) else read_mesh(source, units)
    centre = (raw.vertices.min(0) + raw.vertices.max(0)) / 2
    if origin == "keep":
        if np.abs(centre).max() > ORIGIN_TOL:
            raise ConfigError(f"expected {where} centred on its bounding box to keep its origin, found the centre "
                              f"at {np.round(centre, 9).tolist()} m (import it with origin='centre')")
        centre = np.zeros(3)
        text = _obj_text(raw)
    else:
        text = _obj_text(trimesh.Trimesh(raw.vertices - centre, raw.faces, process=False))
    if isinstance(source, trimesh.Trimesh):
        mesh = raw if origin == "keep" else trimesh.Trimesh(raw.vertices - centre, raw.faces, process=False)
        digest, file_name = hashlib.sha256(text.encode()).hexdigest(), f"meshes/{name}.obj"
    else:
        mesh = trimesh.load(trimesh.util.wrap_as_stream(text), file_type="obj", process=True)  # what the catalog loads
        digest, file_name = hashlib.sha256(Path(source).read_bytes()).hexdigest(), Path(source).name
    file_origin = np.round(-centre, JSON_DIGITS) + 0.0
    if declared is not None:
        discrete, continuous = _to_model_frame(declared, file_origin)
    else:
        discrete, continuous = _symmetries(mesh, symmetry)
    physics, shapes, parts, drawn = _physics(mesh, name, collision or CollisionConfig(), where)
    poses, probs = _resting(mesh, drawn, parts, [axis for axis, _ in continuous])
    entry = {
        "name": name, "category_id": int(category_id), "mesh": f"meshes/{name}.obj", "sets": list(sets),
        "stable_poses": [_numbers(p) for p in poses], "stable_probs": _numbers(probs),
        "file_origin": _numbers(file_origin), "watertight": bool(mesh.is_watertight),
        "source": {"file": file_name, "units": units, "sha256": digest},
    }
    look = None if isinstance(source, trimesh.Trimesh) else read_look(source, UNITS[units], centre, mesh)
    if look is not None:  # its texture or vertex colours (tablesim.objects.appearance)
        entry["texture"] = look.entry(name)
    files = look.files(name) if look is not None else {}
    files.update({rel: obj.encode() for rel, obj in shapes.items()})  # OBJ text of the physics meshes
    return Prepared(name, int(category_id), text, {**entry, **physics}, _info(mesh, discrete, continuous), files)


def _given_mesh(mesh: trimesh.Trimesh, units: str) -> trimesh.Trimesh:
    """An in-memory mesh scaled to metres, checked like a file (size, volume); as given when in metres."""
    if units not in UNITS:
        raise ConfigError(f"expected --units one of {', '.join(UNITS)}, found {units!r}")
    if len(mesh.faces) == 0 or not np.isfinite(mesh.vertices).all():
        raise AssetError("expected a triangle mesh with faces and finite vertices in memory, found none or NaN")
    if units != "m":
        mesh = trimesh.Trimesh(np.asarray(mesh.vertices, np.float64) * UNITS[units], mesh.faces, process=True)
    _check_size(mesh, Path("<in memory>"), units)
    _check_volume(mesh, Path("<in memory>"))
    return mesh


def _physics(mesh: trimesh.Trimesh, name: str, config: CollisionConfig, where: str):
    """(the catalog entry's physics keys, the files they name, the convex parts or None, the drawn mesh): a
    simplified mesh above ``config.max_faces`` faces, the convex parts when decomposed (computed on the
    simplified mesh)."""
    entry, files, parts = {}, {}, None
    simple = simplify(mesh, config.max_faces)
    if simple is not None:
        entry["render_mesh"] = f"meshes/{name}.simplified.obj"
        files[entry["render_mesh"]] = parts_obj_text([(simple.vertices, simple.faces)])
    drawn = simple if simple is not None else mesh
    entry["collision"] = choose_mode(drawn, config)
    if entry["collision"] == "decomposed":
        entry["collision_parts"] = f"collision/{name}.obj"
        text = parts_obj_text(decompose(drawn, config, where))
        files[entry["collision_parts"]] = text
        parts = parse_parts(text, entry["collision_parts"])  # as the catalog will load them
    return entry, files, parts, drawn


def _resting(mesh: trimesh.Trimesh, drawn: trimesh.Trimesh, parts, continuous) -> tuple[np.ndarray, np.ndarray]:
    """Stable poses on the shape the scene simulates (``tablesim.scene.add_object_geoms``): with hull collision
    the mesh (an open one's mass a shell); decomposed, the convex parts touch the table and the mass lies in the
    drawn solid, or, for an open drawn mesh, in the parts."""
    if parts is None:
        return stable_poses(mesh, continuous, None if mesh.is_watertight else shell_center_mass(mesh))
    centre_mass = drawn.center_mass if drawn.is_watertight else parts_center_mass(parts)
    return stable_poses(mesh, continuous, centre_mass, support=merged_parts(parts))


def _obj_text(mesh: trimesh.Trimesh) -> str:
    return trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False, include_color=False,
                                           digits=OBJ_DIGITS, header=None)


def _symmetries(mesh: trimesh.Trimesh, mode: str) -> tuple[list[np.ndarray], list[tuple]]:
    """(discrete (4, 4) model frame, continuous [(axis, offset)]) for a ``--symmetry`` mode."""
    if mode == "none":
        return [], []
    if mode == "z-continuous":
        return [], [(np.array(AXES["z"]), np.zeros(3))]
    rotations, axes = detect_symmetries(mesh)
    return [_pose(R) for R in rotations], [(np.asarray(a, dtype=np.float64), np.zeros(3)) for a in axes]


def _pose(R: np.ndarray, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _to_model_frame(declared: tuple[list, list], origin: np.ndarray) -> tuple[list[np.ndarray], list[tuple]]:
    """File-frame symmetries (m) in the model frame: ``S_obj = T_obj_file S_file T_file_obj`` with
    ``T_obj_file = translate(origin)``; a continuous axis keeps its direction, its offset moves by ``origin`` and
    is then taken as the point of the axis line nearest the model origin."""
    discrete = [_pose(S[:3, :3], S[:3, 3] + origin - S[:3, :3] @ origin) for S in declared[0]]
    continuous = []
    for a, o in declared[1]:
        axis = np.asarray(a, np.float64) / np.linalg.norm(a)
        offset = np.asarray(o, np.float64) + origin
        continuous.append((axis, offset - (offset @ axis) * axis))
    return discrete, continuous


def _info(mesh: trimesh.Trimesh, discrete: list[np.ndarray], continuous: list[tuple]) -> dict:
    """The models_info entry (mm, model frame) computed as ``tablesim.dataset.bop`` recomputes it to check it."""
    lo, hi = mesh.bounds * MM_PER_M
    size = hi - lo
    info = {"diameter": mesh_diameter(mesh.vertices) * MM_PER_M, "min_x": lo[0], "min_y": lo[1], "min_z": lo[2],
            "size_x": size[0], "size_y": size[1], "size_z": size[2]}
    info = {k: float(v) for k, v in info.items()}  # unrounded: the built-ins' values since their first version
    if discrete:
        info["symmetries_discrete"] = [_numbers(_pose(S[:3, :3], S[:3, 3] / MM)) for S in discrete]
    if continuous:
        info["symmetries_continuous"] = [{"axis": _numbers(a), "offset": _numbers(o / MM)} for a, o in continuous]
    return info


def _numbers(a) -> list[float]:
    """Row-major floats rounded to JSON_DIGITS (exact zeros and ones stay exact; -0.0 becomes 0.0)."""
    return [float(x) for x in (np.round(np.asarray(a, dtype=np.float64), JSON_DIGITS) + 0.0).ravel()]


# ----------------------------------------------------------------------------------------------- importing


def add_objects(paths: Sequence[str | Path], catalog_dir: str | Path, names: Sequence[str] | None = None,
                units: str = "m", symmetry: str = "auto", sets: Sequence[str] = ("imported",),
                collision: CollisionConfig | None = None, origin: str = "centre") -> list[str]:
    """Import mesh files into the catalog folder ``catalog_dir`` (made when missing); returns the new names.

    Category ids continue after the catalog's largest. ``names`` (one per path) default to the file stems.
    ``origin``: ``centre`` or ``keep`` (:func:`prepare`). Raises (and leaves the catalog as it was) on any bad
    file, a name or id already taken, or a bad option.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise ConfigError("expected at least one mesh file to import, found none")
    if names is not None and len(names) != len(paths):
        raise ConfigError(f"expected one --name per file ({len(paths)} files), found {len(names)} names")
    classes, infos = read_catalog_files(catalog_dir)
    next_id = max((int(c["category_id"]) for c in classes), default=0) + 1
    prepared = [prepare(p, names[i] if names else clean_name(p.stem), next_id + i, units, symmetry, sets,
                        collision=collision, origin=origin) for i, p in enumerate(paths)]
    write_catalog(catalog_dir, prepared, [str(p) for p in paths])
    return [p.name for p in prepared]


def import_bop(models_dir: str | Path, catalog_dir: str | Path, sets: Sequence[str] = ("bop",),
               collision: CollisionConfig | None = None) -> list[str]:
    """Import a BOP ``models/`` (or ``models_eval/``) folder: ``obj_{id:06d}.ply`` (mm) per ``models_info.json``
    entry, keeping the BOP obj ids as category ids (names ``obj_{id:06d}``) and the given symmetries."""
    models_dir = Path(models_dir)
    info_path = models_dir / MODELS_INFO_FILE
    if not info_path.is_file():
        raise AssetError(f"expected a BOP models folder with {MODELS_INFO_FILE} at {models_dir}, found none")
    try:
        info = json.loads(info_path.read_text())
        ids = sorted(int(k) for k in info)
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError, TypeError) as exc:
        raise AssetError(f"{info_path}: expected BOP models info keyed by obj id, found a parse error: {exc}") from exc
    if not ids or min(ids) < 1:
        raise AssetError(f"{info_path}: expected obj ids >= 1, found {ids}")
    prepared, sources = [], []
    for obj_id in ids:
        ply = models_dir / f"obj_{obj_id:06d}.ply"
        declared = _bop_symmetries(info[str(obj_id)], info_path, obj_id)
        prepared.append(prepare(ply, f"obj_{obj_id:06d}", obj_id, "mm", "none", sets, declared, collision))
        sources.append(str(ply))
    write_catalog(catalog_dir, prepared, sources)
    return [p.name for p in prepared]


def _bop_symmetries(record, path: Path, obj_id: int) -> tuple[list, list]:
    """BOP symmetries of one entry in metres, file frame: (discrete (4, 4), continuous [(axis, offset)])."""
    try:
        discrete = [np.asarray(s, np.float64).reshape(4, 4) for s in record.get("symmetries_discrete", [])]
        continuous = [(np.asarray(s["axis"], np.float64).reshape(3), np.asarray(s["offset"], np.float64).reshape(3))
                      for s in record.get("symmetries_continuous", [])]
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise AssetError(f"{path}: expected BOP symmetries (16 numbers; axis and offset) for obj_id {obj_id}, "
                         f"found {record!r}") from exc
    for S in discrete:
        S[:3, 3] *= MM
        if not np.allclose(S[:3, :3].T @ S[:3, :3], np.eye(3), atol=1e-4) or np.linalg.det(S[:3, :3]) < 0:
            raise AssetError(f"{path}: expected rotations in the discrete symmetries of obj_id {obj_id}, found "
                             f"{np.round(S, 6).tolist()}")
    return discrete, [(a, o * MM) for a, o in continuous]


# ---------------------------------------------------------------------------------------------- catalog files


def read_catalog_files(catalog_dir: str | Path) -> tuple[list[dict], dict]:
    """The raw ``classes`` list and ``models_info`` dict of a catalog folder (empty for a new or empty folder)."""
    root = Path(catalog_dir)
    if root.exists() and not root.is_dir():
        raise ConfigError(f"expected --catalog to be a folder, found the file {root}")
    if not (root / CATALOG_FILE).is_file():
        entries = sorted(p.name for p in root.iterdir()) if root.is_dir() else []
        if entries:
            raise ConfigError(f"expected a tablesim catalog folder (with {CATALOG_FILE}) or a new or empty one at "
                              f"{root}, found {', '.join(entries[:5])}")
        return [], {}
    try:
        classes = json.loads((root / CATALOG_FILE).read_text())["classes"]
        info = json.loads((root / MODELS_INFO_FILE).read_text()) if (root / MODELS_INFO_FILE).is_file() else {}
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise AssetError(f"expected a readable catalog in {root}, found an error: {exc}") from exc
    return list(classes), dict(info)


def write_catalog(catalog_dir: str | Path, prepared: Sequence[Prepared], sources: Sequence[str]) -> Path:
    """Add ``prepared`` classes to the catalog folder atomically: build the whole new catalog in a temporary
    folder, load it (the full check), then swap it in. ``sources`` name the input files in error messages."""
    root = Path(catalog_dir)
    if root.resolve() == assets_dir().resolve():
        raise ConfigError(f"expected a catalog folder of your own, found tablesim's built-in {root} "
                          "(it is made by tools/make_meshes.py)")
    classes, info = read_catalog_files(root)
    _check_new(classes, prepared, sources, root)
    classes = sorted([*classes, *(p.entry for p in prepared)], key=lambda c: int(c["category_id"]))
    info = {**info, **{str(p.category_id): p.info for p in prepared}}
    info = {k: info[k] for k in sorted(info, key=int)}
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.", suffix=".tmp", dir=root.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())
        if root.is_dir():
            shutil.copytree(root, tmp, dirs_exist_ok=True)
        for p in prepared:
            atomic_write_bytes(tmp / p.entry["mesh"], p.obj_text.encode())
            for rel, data in p.files.items():
                atomic_write_bytes(tmp / rel, data)
        atomic_write_bytes(tmp / MODELS_INFO_FILE, catalog_json(info).encode())
        atomic_write_bytes(tmp / CATALOG_FILE, catalog_json({"classes": classes}).encode())
        load_catalog(tmp)  # the full check of what will be the catalog
        _swap(tmp, root)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        clear_catalog_cache()
    return root


def _check_new(classes: list[dict], prepared: Sequence[Prepared], sources: Sequence[str], root: Path) -> None:
    names = {str(c["name"]) for c in classes}
    ids = {int(c["category_id"]) for c in classes}
    for p, source in zip(prepared, sources):
        if p.name in names:
            raise ConfigError(f"{source}: expected a new class name, found {p.name!r} already in {root} or in this "
                              "import (pass --name)")
        if p.category_id in ids:
            raise ConfigError(f"{source}: expected a new category id, found {p.category_id} already in {root} or in "
                              "this import")
        names.add(p.name)
        ids.add(p.category_id)


def _swap(new: Path, root: Path) -> None:
    """Put the folder ``new`` in the place of ``root`` (two renames; the old one removed after)."""
    if not root.exists():
        os.replace(new, root)
        return
    old = root.with_name(f".{root.name}.{os.getpid()}.old")
    os.replace(root, old)
    try:
        os.replace(new, root)
    except BaseException:
        os.replace(old, root)
        raise
    shutil.rmtree(old, ignore_errors=True)


def catalog_json(obj) -> str:
    """JSON with two-space indents but every list of numbers on one line (a 4x4 pose is one line)."""
    text = json.dumps(obj, indent=2)
    return re.sub(r"\[\s+([^\[\]{}]*?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"
