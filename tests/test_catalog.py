"""Tests of the object catalog: meshes, model points, symmetries, stable poses and error messages."""

from __future__ import annotations

import importlib.util
import itertools
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from tablesim.catalog import (
    MIN_MODEL_POINTS,
    clear_catalog_cache,
    load_catalog,
)
from tablesim.errors import AssetError, ConfigError
from tablesim.paths import assets_dir, root

THESIS = ("cube", "sphere", "lego_toy", "teapot", "cup", "jug", "bowl")
ALL = THESIS + ("box", "cylinder", "box_small")
SURFACE_TOL = 1e-6  # m, model points vs. mesh surface
SYMMETRY_TOL = 1e-3  # m, a symmetry maps every surface point to within this of the surface
NOT_SYMMETRY = 3e-3  # m, a rotation that is not a symmetry moves some point at least this far off
N_CHECK = 200  # model points used per symmetry check


@pytest.fixture(scope="module")
def catalog():
    return load_catalog()


def _surface_distance(obj, points: np.ndarray) -> np.ndarray:
    """(n,) distance (m) from each point to the mesh surface of ``obj``."""
    return trimesh.proximity.closest_point(obj.mesh, points)[1]


def _moved(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def _rotation_about(axis, offset, angle: float) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_rotvec(angle * np.asarray(axis)).as_matrix()
    transform[:3, 3] = offset - transform[:3, :3] @ offset
    return transform


def _check_points(obj) -> np.ndarray:
    return obj.model_points[:: len(obj.model_points) // N_CHECK]


# ------------------------------------------------------------------------------------------------ classes


def test_catalog_lists_the_ten_classes_in_id_order(catalog):
    assert catalog.names == ALL
    assert [c.category_id for c in catalog] == list(range(1, 11))
    assert len(catalog) == 10 and "teapot" in catalog and "mug" not in catalog
    assert tuple(c.name for c in catalog.in_set("thesis")) == THESIS
    assert tuple(c.name for c in catalog.in_set("grasp")) == ("cup", "box", "cylinder", "box_small")
    assert catalog.get("cup").sets == ("thesis", "grasp")
    assert catalog.by_id(4) is catalog.get("teapot")


def test_load_is_cached_per_folder():
    first = load_catalog()
    assert load_catalog() is first and load_catalog(assets_dir()) is first
    assert load_catalog(str(assets_dir() / "meshes" / "..")) is first


@pytest.mark.parametrize("name", ALL)
def test_mesh_is_a_centred_watertight_solid_of_the_stated_size(catalog, name):
    obj = catalog.get(name)
    mesh = obj.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert obj.vertices.dtype == np.float64 and obj.faces.dtype == np.int64
    centre = (obj.vertices.min(0) + obj.vertices.max(0)) / 2
    np.testing.assert_allclose(centre, 0.0, atol=1e-6)
    np.testing.assert_allclose(obj.extents, mesh.extents, atol=1e-12)
    assert 0.04 <= obj.extents.max() <= 0.16 and obj.extents.min() >= 0.015
    assert obj.extents.max() <= obj.diameter <= 0.17
    assert 12 <= len(obj.faces) <= 4000


def test_diameter_is_the_largest_vertex_distance(catalog):
    for obj in catalog:
        v = obj.vertices[:: max(1, len(obj.vertices) // 400)]
        brute = np.linalg.norm(v[:, None] - v[None], axis=-1).max()
        assert brute <= obj.diameter + 1e-12, obj.name
    np.testing.assert_allclose(catalog.get("cube").diameter, 0.05 * np.sqrt(3), rtol=1e-9)
    np.testing.assert_allclose(catalog.get("sphere").diameter, 0.06, rtol=1e-6)


def test_open_vessels_have_a_real_cavity(catalog):
    """A vertical ray down the axis of a cup or bowl enters the solid only at the floor, far below the rim."""
    for name in ("cup", "bowl", "jug"):
        obj = catalog.get(name)
        top = obj.vertices[:, 2].max()
        hits = obj.mesh.ray.intersects_location([[0, 0, top + 0.01]], [[0, 0, -1]])[0]
        first = hits[:, 2].max()
        assert first < top - 0.6 * obj.extents[2], f"{name}: first hit {first:.4f}, top {top:.4f}"


def test_mujoco_compiles_every_mesh_with_the_same_volume(catalog):
    import mujoco

    spec = mujoco.MjSpec()
    for obj in catalog:
        exact = mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT
        spec.add_mesh(name=obj.name, file=str(obj.mesh_path), inertia=exact)
        spec.worldbody.add_body(name=obj.name).add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=obj.name)
    model = spec.compile()
    for obj in catalog:
        mass = model.body(obj.name).mass[0]  # default density 1000 kg/m^3
        np.testing.assert_allclose(mass / 1000.0, obj.mesh.volume, rtol=1e-5, err_msg=obj.name)


# ------------------------------------------------------------------------------------------ model points


def test_model_points_lie_on_the_surface_with_outward_normals(catalog):
    for obj in catalog:
        points, normals = obj.model_points, obj.model_normals
        assert points.shape == normals.shape and points.shape[0] >= MIN_MODEL_POINTS and points.shape[1] == 3
        assert _surface_distance(obj, points[::4]).max() < SURFACE_TOL, obj.name
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
        # stepping out along the normal leaves the solid, stepping in enters it
        step = 2e-4 * normals[::8]
        assert not obj.mesh.contains(points[::8] + step).any(), obj.name
        assert obj.mesh.contains(points[::8] - step).mean() > 0.98, obj.name


def test_model_points_are_spread_evenly(catalog):
    from scipy.spatial import cKDTree

    for obj in catalog:
        gaps = cKDTree(obj.model_points).query(obj.model_points, k=2)[0][:, 1]
        expected = np.sqrt(obj.mesh.area / len(obj.model_points))
        assert gaps.min() > 0.45 * expected and np.median(gaps) < 1.5 * expected, obj.name
    # each side of the cube gets about a sixth of the points
    cube = catalog.get("cube")
    side = np.argmax(np.abs(cube.model_normals), axis=1) * 2 + (cube.model_normals.max(1) > 0.5)
    counts = np.bincount(side, minlength=6)
    assert counts.min() > 0.8 * len(side) / 6, counts


def test_model_points_are_the_same_after_a_fresh_load(catalog):
    clear_catalog_cache()
    fresh = load_catalog()
    assert fresh is not catalog
    for a, b in zip(catalog, fresh, strict=True):
        np.testing.assert_array_equal(a.model_points, b.model_points)
        np.testing.assert_array_equal(a.model_normals, b.model_normals)
        np.testing.assert_array_equal(a.vertices, b.vertices)


def test_arrays_are_read_only(catalog):
    with pytest.raises(ValueError):
        catalog.get("cube").model_points[0, 0] = 1.0


# ------------------------------------------------------------------------------------------- symmetries


def test_declared_symmetries(catalog):
    counts = {obj.name: (len(obj.symmetries_discrete), len(obj.symmetries_continuous)) for obj in catalog}
    assert counts == {
        "cube": (24, 0),
        "sphere": (1, 2),
        "lego_toy": (2, 0),
        "teapot": (1, 0),
        "cup": (1, 0),
        "jug": (1, 0),
        "bowl": (1, 1),
        "box": (4, 0),
        "cylinder": (2, 1),
        "box_small": (4, 0),
    }
    for obj in catalog:
        np.testing.assert_array_equal(obj.symmetries_discrete[0], np.eye(4))
        for axis, offset in obj.symmetries_continuous:
            np.testing.assert_allclose(np.linalg.norm(axis), 1.0)
            np.testing.assert_allclose(offset, 0.0)


def test_each_discrete_symmetry_maps_the_mesh_onto_itself(catalog):
    for obj in catalog:
        points = _check_points(obj)
        for sym in obj.symmetries_discrete:
            for transform in (sym, np.linalg.inv(sym)):
                assert _surface_distance(obj, _moved(points, transform)).max() < SYMMETRY_TOL, obj.name


def test_each_continuous_symmetry_maps_the_mesh_onto_itself(catalog):
    for obj in catalog:
        points = _check_points(obj)
        for (axis, offset), angle in itertools.product(obj.symmetries_continuous, (0.37, 1.9, 4.4)):
            moved = _moved(points, _rotation_about(axis, offset, angle))
            assert _surface_distance(obj, moved).max() < SYMMETRY_TOL, f"{obj.name} about {axis} by {angle}"


def test_sphere_is_symmetric_under_any_rotation(catalog):
    sphere = catalog.get("sphere")
    rng = np.random.default_rng(7)
    for rotation in Rotation.random(5, random_state=rng).as_matrix():
        moved = _check_points(sphere) @ rotation.T
        assert _surface_distance(sphere, moved).max() < SYMMETRY_TOL


def _in_declared_group(obj, rotation: np.ndarray) -> bool:
    """Whether ``rotation`` (3, 3) is a declared discrete symmetry times a turn about a continuous axis."""
    if len(obj.symmetries_continuous) >= 2:
        return True
    for sym in obj.symmetries_discrete[:, :3, :3]:
        rest = rotation @ sym.T
        if np.allclose(rest, np.eye(3), atol=1e-9):
            return True
        if obj.symmetries_continuous and np.allclose(
            rest @ obj.symmetries_continuous[0][0], obj.symmetries_continuous[0][0], atol=1e-9
        ):
            return True
    return False


def test_no_axis_aligned_symmetry_is_missing_or_wrong(catalog):
    """Of the 24 axis-aligned rotations, exactly the declared ones map each mesh onto itself."""
    signed_permutations = [
        np.diag(signs)[list(perm)]
        for perm in itertools.permutations(range(3))
        for signs in itertools.product((1.0, -1.0), repeat=3)
    ]
    rotations = [m for m in signed_permutations if np.linalg.det(m) > 0]
    assert len(rotations) == 24
    for obj in catalog:
        points = _check_points(obj)
        for rotation in rotations:
            distance = _surface_distance(obj, points @ rotation.T).max()
            if _in_declared_group(obj, rotation):
                assert distance < SYMMETRY_TOL, f"{obj.name}: declared symmetry moves points {distance:.4f} m"
            else:
                assert distance > NOT_SYMMETRY, f"{obj.name}: undeclared symmetry\n{rotation}"


# ----------------------------------------------------------------------------------------- stable poses


def _inside(points_xy: np.ndarray, query: np.ndarray, tol: float) -> bool:
    """Whether ``query`` (2,) lies in the convex hull of ``points_xy`` (n, 2), within ``tol``."""
    spread = points_xy - points_xy.mean(0)
    if len(points_xy) >= 3 and np.linalg.matrix_rank(spread, tol=1e-9) == 2:
        hull = ConvexHull(points_xy)
        return bool((hull.equations[:, :2] @ query + hull.equations[:, 2] <= tol).all())
    a, b = points_xy[0], points_xy[np.argmax(np.linalg.norm(spread, axis=1))]
    t = np.clip((query - a) @ (b - a) / max((b - a) @ (b - a), 1e-30), 0.0, 1.0)
    return bool(np.linalg.norm(a + t * (b - a) - query) <= tol)


def test_stable_poses_rest_on_the_table_and_are_statically_stable(catalog):
    for obj in catalog:
        poses, probs = obj.stable_poses, obj.stable_probs
        assert poses.shape == (len(probs), 4, 4) and 1 <= len(probs) <= 8, obj.name
        np.testing.assert_allclose(probs.sum(), 1.0, atol=1e-9)
        assert (probs >= 0.02).all() and (np.diff(probs) <= 1e-9).all(), obj.name
        for pose in poses:
            rotation = pose[:3, :3]
            np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-9)
            assert np.linalg.det(rotation) > 0
            np.testing.assert_allclose(pose[3], [0, 0, 0, 1])
            np.testing.assert_allclose(pose[:2, 3], 0.0)
            rested = _moved(obj.vertices, pose)
            assert abs(rested[:, 2].min()) < 1e-9, obj.name
            contact = rested[rested[:, 2] < 1e-7, :2]
            com = _moved(obj.mesh.center_mass[None], pose)[0, :2]
            assert _inside(contact, com, 1e-6), f"{obj.name}: centre of mass outside the support"


def test_natural_upright_pose_is_among_the_stable_ones(catalog):
    for name in ALL:
        poses = catalog.get(name).stable_poses
        assert any(np.allclose(p[:3, :3], np.eye(3), atol=1e-9) for p in poses), name


# --------------------------------------------------------------------------------------- models_info.json


def test_models_info_matches_the_loaded_classes_in_mm(catalog):
    info = json.loads((assets_dir() / "models_info.json").read_text())
    assert sorted(info, key=int) == [str(c.category_id) for c in catalog]
    for obj in catalog:
        entry = info[str(obj.category_id)]
        np.testing.assert_allclose(entry["diameter"], obj.diameter * 1000, atol=1e-6)
        lo = obj.vertices.min(0) * 1000
        np.testing.assert_allclose([entry["min_x"], entry["min_y"], entry["min_z"]], lo, atol=1e-6)
        np.testing.assert_allclose(
            [entry["size_x"], entry["size_y"], entry["size_z"]], obj.extents * 1000, atol=1e-6
        )
        discrete = np.reshape(entry.get("symmetries_discrete", np.zeros((0, 16))), (-1, 4, 4))
        expected = obj.symmetries_discrete[1:].copy()
        expected[:, :3, 3] *= 1000
        np.testing.assert_allclose(discrete, expected, atol=1e-12)
        continuous = entry.get("symmetries_continuous", [])
        assert len(continuous) == len(obj.symmetries_continuous)
        for sym, (axis, offset) in zip(continuous, obj.symmetries_continuous, strict=True):
            np.testing.assert_allclose(sym["axis"], axis)
            np.testing.assert_allclose(sym["offset"], offset * 1000)


def _make_meshes(monkeypatch):
    spec = importlib.util.spec_from_file_location("make_meshes", root() / "tools" / "make_meshes.py")
    make_meshes = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "make_meshes", make_meshes)
    spec.loader.exec_module(make_meshes)
    return make_meshes


def test_committed_assets_match_the_generator(tmp_path, monkeypatch):
    """tools/make_meshes.py regenerates the committed files (compared by value, not by bytes)."""
    make_meshes = _make_meshes(monkeypatch)
    make_meshes.write_assets(make_meshes.build_all(), tmp_path)
    for name in ("models_info.json", "catalog.json"):
        fresh, committed = (json.loads((d / name).read_text()) for d in (tmp_path, assets_dir()))
        if name == "catalog.json":
            _equate_poses_up_to_symmetry(fresh, committed)
            for c in fresh["classes"] + committed["classes"]:  # the digest of the OBJ bytes: compared by value
                c["source"].pop("sha256")
        _assert_json_close(fresh, committed, name)
    for path in sorted((assets_dir() / "meshes").glob("*.obj")):
        fresh, committed = (trimesh.load_mesh(p) for p in (tmp_path / "meshes" / path.name, path))
        assert len(fresh.faces) == len(committed.faces), path.name
        np.testing.assert_allclose(fresh.bounds, committed.bounds, atol=1e-8)
        np.testing.assert_allclose(fresh.volume, committed.volume, rtol=1e-7)


def test_the_builtin_classes_come_through_the_importer_byte_for_byte(tmp_path, monkeypatch):
    """make_meshes hands its meshes to the importer (prepare + write_catalog: the code of ``tablesim objects
    add``): on the recorded stack the files are the committed bytes (the catalog's values exactly, equally likely
    stable poses in any order), and the loaded classes equal the committed ones exactly (names, ids, symmetries,
    stable poses, model points)."""
    from golden import load_records, stack

    if all(stack() != r["stack"] for r in load_records()):
        pytest.skip("the committed assets were made on the golden record's stack (install with -c constraints.txt)")
    make_meshes = _make_meshes(monkeypatch)
    built = make_meshes.build_all()
    prepared = make_meshes.prepared_classes(built)
    assert [p.entry["collision"] for p in prepared] == ["hull"] * 10 and all(p.files == {} for p in prepared)
    make_meshes.write_assets(built, tmp_path)
    committed = assets_dir()
    names = ["catalog.json", "models_info.json", *(f"meshes/{c.name}.obj" for c in load_catalog())]
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()) == sorted(names)
    for name in names:
        if name != "catalog.json":
            assert (tmp_path / name).read_bytes() == (committed / name).read_bytes(), name
    # catalog.json: the same values exactly, but the order among equally likely stable poses (mirror images, whose
    # probabilities differ in the last bits by the CPU's SIMD/BLAS kernels: an AVX2 machine lists some pairs the
    # other way round from the AVX-512 one the assets were made on)
    fresh_json, committed_json = (json.loads((d / "catalog.json").read_text()) for d in (tmp_path, committed))
    for f, c in zip(fresh_json["classes"], committed_json["classes"], strict=True):
        assert sorted(f["stable_probs"]) == sorted(c["stable_probs"]), c["name"]
    _equate_poses_up_to_symmetry(fresh_json, committed_json)
    assert fresh_json == committed_json
    (tmp_path / "catalog.json").write_text(json.dumps(fresh_json))
    fresh, old = load_catalog(tmp_path), load_catalog(committed)
    assert fresh.names == old.names and fresh.category_ids == old.category_ids
    for a, b in zip(fresh, old, strict=True):
        assert a.sets == b.sets and not a.has_file_offset and a.collision == "hull" and a.watertight
        for key in ("vertices", "faces", "symmetries_discrete", "stable_poses", "stable_probs", "model_points"):
            assert np.array_equal(getattr(a, key), getattr(b, key)), (a.name, key)
        assert [tuple(map(tuple, s)) for s in a.symmetries_continuous] == \
            [tuple(map(tuple, s)) for s in b.symmetries_continuous]


def _equate_poses_up_to_symmetry(fresh: dict, committed: dict) -> None:
    """Where the fresh stable poses are the committed ones up to order among equally likely poses and up to a
    symmetry of the model (``B = A @ S``, S a listed discrete symmetry or a turn about the continuous axis z),
    take the committed list: the same resting states. Among poses of equal probability (mirror images of a
    mirror-symmetric mesh) the generator keeps the order trimesh lists them in, which changed between versions."""
    info = json.loads((assets_dir() / "models_info.json").read_text())
    for f, c in zip(fresh["classes"], committed["classes"], strict=True):
        sym = info[str(c["category_id"])]
        discrete = [np.eye(4)] + [np.reshape(d, (4, 4)) * [1, 1, 1, 1e-3] for d in sym.get("symmetries_discrete", [])]

        def same(a, b, pa, pb, sym=sym, discrete=discrete):
            S = np.linalg.inv(np.reshape(a, (4, 4))) @ np.reshape(b, (4, 4))
            turn = bool(sym.get("symmetries_continuous")) and np.allclose(S[2], [0, 0, 1, 0], atol=1e-6)
            return abs(pa - pb) < 1e-4 and (turn or any(np.allclose(S, D, atol=1e-6) for D in discrete))

        pairs = list(zip(f["stable_poses"], f["stable_probs"]))
        matched = [next((k for k, (a, pa) in enumerate(pairs) if same(a, b, pa, pb)), None)
                   for b, pb in zip(c["stable_poses"], c["stable_probs"])]
        if len(pairs) == len(matched) and None not in matched and len(set(matched)) == len(matched):
            f["stable_poses"], f["stable_probs"] = c["stable_poses"], c["stable_probs"]


def _assert_json_close(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert sorted(a) == sorted(b), where
        for key in a:
            _assert_json_close(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_json_close(x, y, f"{where}[{i}]")
    elif isinstance(a, float | int) and not isinstance(a, bool):
        np.testing.assert_allclose(a, b, atol=1e-6, err_msg=where)
    else:
        assert a == b, where


# ----------------------------------------------------------------------------------------------- errors


def test_unknown_names_raise_config_errors_listing_the_valid_ones(catalog):
    with pytest.raises(ConfigError, match=r"unknown object class 'mug'; expected one of: .*bowl.*teapot"):
        catalog.get("mug")
    with pytest.raises(ConfigError, match=r"unknown category id 99; expected one of: 1, 10, 2"):
        catalog.by_id(99)
    with pytest.raises(ConfigError, match=r"unknown object set 'kitchen'; expected one of: grasp, thesis"):
        catalog.in_set("kitchen")


@pytest.fixture()
def assets_copy(tmp_path) -> Path:
    """A private copy of the catalog files, to break."""
    for name in ("catalog.json", "models_info.json"):
        shutil.copy(assets_dir() / name, tmp_path / name)
    shutil.copytree(assets_dir() / "meshes", tmp_path / "meshes")
    return tmp_path


def test_a_copied_catalog_loads(assets_copy):
    copy = load_catalog(assets_copy)
    assert copy.names == load_catalog().names and copy.root == assets_copy.resolve()


def test_garbage_mesh_file_raises_asset_error_naming_it(assets_copy):
    (assets_copy / "meshes" / "cup.obj").write_text("this is not a mesh\n1 2 3\n")
    with pytest.raises(AssetError, match=r"expected a triangle mesh with faces in .*meshes/cup\.obj"):
        load_catalog(assets_copy)


def test_open_mesh_raises_asset_error_counting_boundary_edges(assets_copy):
    cube = trimesh.load_mesh(assets_copy / "meshes" / "cube.obj")
    cube.update_faces(np.arange(1, len(cube.faces)))
    cube.export(assets_copy / "meshes" / "cube.obj")
    with pytest.raises(AssetError, match=r"watertight mesh in .*cube\.obj, found 3 boundary edges"):
        load_catalog(assets_copy)


def test_off_centre_mesh_raises_asset_error(assets_copy):
    box = trimesh.load_mesh(assets_copy / "meshes" / "box.obj")
    box.apply_translation([0.0, 0.0, 0.01])
    box.export(assets_copy / "meshes" / "box.obj")
    with pytest.raises(AssetError, match=r"origin of .*box\.obj at its bounding-box centre, found .*0\.01\]"):
        load_catalog(assets_copy)


def test_inside_out_mesh_raises_asset_error(assets_copy):
    box = trimesh.load_mesh(assets_copy / "meshes" / "box.obj")
    box.invert()
    box.export(assets_copy / "meshes" / "box.obj")
    with pytest.raises(AssetError, match=r"outward face winding in .*box\.obj"):
        load_catalog(assets_copy)


def test_missing_mesh_file_raises_asset_error_naming_it(assets_copy):
    (assets_copy / "meshes" / "jug.obj").unlink()
    with pytest.raises(AssetError, match=r"expected a mesh file at .*meshes/jug\.obj, found none"):
        load_catalog(assets_copy)


def _edit_catalog(folder: Path, edit) -> None:
    path = folder / "catalog.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_missing_key_in_catalog_json_raises_asset_error_naming_file_and_key(assets_copy):
    _edit_catalog(assets_copy, lambda d: d["classes"][3].pop("stable_poses"))
    with pytest.raises(AssetError, match=r"catalog\.json: expected key 'stable_poses' in class 'teapot'"):
        load_catalog(assets_copy)
    clear_catalog_cache()
    _edit_catalog(assets_copy, lambda d: d.pop("classes"))
    with pytest.raises(AssetError, match=r"catalog\.json: expected key 'classes' in the top level"):
        load_catalog(assets_copy)


def test_malformed_stable_poses_raise_asset_error(assets_copy):
    _edit_catalog(assets_copy, lambda d: d["classes"][0]["stable_poses"][0].pop())
    with pytest.raises(AssetError, match=r"stable_poses of class 'cube' as a nx16 array"):
        load_catalog(assets_copy)


def test_stable_pose_off_the_table_raises_asset_error(assets_copy):
    def lift(data):
        data["classes"][1]["stable_poses"][0][11] += 0.01  # the sphere, 1 cm above the table

    _edit_catalog(assets_copy, lift)
    with pytest.raises(AssetError, match=r"stable pose of class 'sphere' to rest the mesh on z = 0"):
        load_catalog(assets_copy)


def test_invalid_json_raises_asset_error(assets_copy):
    (assets_copy / "catalog.json").write_text("{not json")
    with pytest.raises(AssetError, match=r"expected valid JSON in .*catalog\.json"):
        load_catalog(assets_copy)


def test_missing_models_info_entry_raises_asset_error(assets_copy):
    info = json.loads((assets_copy / "models_info.json").read_text())
    del info["7"]
    (assets_copy / "models_info.json").write_text(json.dumps(info))
    with pytest.raises(AssetError, match=r"models_info\.json: expected an entry for category id 7 \(bowl\)"):
        load_catalog(assets_copy)


def test_missing_catalog_folder_raises_asset_error(tmp_path):
    with pytest.raises(AssetError, match=r"expected the file .*catalog\.json, found none"):
        load_catalog(tmp_path / "nowhere")
