"""Collision by convex decomposition, and simplification of dense meshes (``tablesim.objects.collision``).

The meshes are made here with trimesh. CoACD runs with a cheaper search than the default (``FAST``: fewer tree
search iterations, a coarser threshold) so the file stays quick on two busy cores; the properties checked are
those any decomposition must have.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from tablesim.catalog import load_catalog
from tablesim.errors import AssetError
from tablesim.geometry import project, transform
from tablesim.objects import add_objects
from tablesim.objects.collision import CollisionConfig, concavity
from tablesim.scene import COLLISION_GROUP, OBJECT_FRICTION, add_class_meshes, add_object_geoms

from conftest import rasterize

FAST = CollisionConfig(coacd_threshold=0.15, mcts_iterations=20, mcts_nodes=5, mcts_max_depth=1, resolution=500)
RIM = 0.05  # m, the bowl's height
INNER_RADIUS = 0.064  # m, the bowl's radius at the rim, inside
BALL = 0.015  # m, radius of the dropped sphere


def _bowl() -> trimesh.Trimesh:
    """A watertight bowl with a 6 mm wall and a flat foot: 140 mm across, 50 mm high (metres)."""
    profile = np.array([[0, 0], [0.03, 0], [0.07, RIM], [INNER_RADIUS, RIM], [0.026, 0.006], [0, 0.006]])
    return trimesh.creation.revolve(profile, sections=24)


def _open_cup() -> trimesh.Trimesh:
    """An 80 x 90 mm cup without its lid: an open shell, not watertight."""
    cup = trimesh.creation.cylinder(radius=0.04, height=0.09, sections=20)
    return trimesh.Trimesh(cup.vertices, cup.faces[cup.face_normals[:, 2] < 0.5])


def _tree(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("meshes")
    out = {"bowl": d / "bowl.stl", "cup": d / "open_cup.obj"}
    _bowl().export(out["bowl"])
    _open_cup().export(out["cup"])
    return out


@pytest.fixture(scope="module")
def catalog_dir(files, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cat") / "catalog"
    add_objects([files["bowl"], files["cup"]], root, collision=FAST)  # auto: both clearly non-convex
    add_objects([files["bowl"]], root, names=["bowl_hull"], collision=CollisionConfig(mode="hull"))
    return root


def _drop_ball_into(cls, seconds: float = 1.5) -> tuple[np.ndarray, mujoco.MjModel]:
    """World position (3,) m of a sphere dropped 4 cm above the upright object's top, after ``seconds``."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    add_class_meshes(spec, cls)
    body = spec.worldbody.add_body(name="object", pos=[0, 0, cls.extents[2] / 2 + 0.001])
    body.add_freejoint()
    add_object_geoms(body, "object_geom", cls, (0.8, 0.2, 0.2, 1.0))
    ball = spec.worldbody.add_body(name="ball", pos=[0.005, 0.0, cls.extents[2] + 0.04])
    ball.add_freejoint()
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[BALL, 0, 0], density=400.0, condim=6,
                  friction=list(OBJECT_FRICTION))
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=round(seconds / model.opt.timestep))
    return data.xpos[model.body("ball").id].copy(), model


def test_auto_decomposes_clearly_non_convex_meshes_and_keeps_the_hull_of_convex_ones(catalog_dir):
    assert concavity(trimesh.creation.box(extents=(0.08, 0.05, 0.03))) < 1e-6
    assert concavity(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)) < 1e-6
    assert concavity(_bowl()) > 0.15 and concavity(_open_cup()) > 0.15
    cat = load_catalog(catalog_dir)
    assert [cat.get(n).collision for n in ("bowl", "open_cup", "bowl_hull")] == ["decomposed", "decomposed", "hull"]
    for name in ("bowl", "open_cup"):
        parts = cat.get(name).collision_parts
        assert len(parts) >= 3 and all(len(v) <= FAST.part_vertices for v, _ in parts)
        for vertices, faces in parts:  # each part convex: every vertex on the inner side of every face plane
            mesh = trimesh.Trimesh(vertices, faces, process=False)
            assert mesh.volume > 0
            assert ((vertices[None] - mesh.triangles_center[:, None]) @ mesh.face_normals[..., None]).max() < 1e-7
    assert cat.get("bowl_hull").collision_parts == ()


def test_a_sphere_dropped_into_the_decomposed_bowl_rests_inside_it_and_on_top_of_its_hull(catalog_dir):
    cat = load_catalog(catalog_dir)
    inside, _ = _drop_ball_into(cat.get("bowl"))
    on_hull, _ = _drop_ball_into(cat.get("bowl_hull"))
    assert inside[2] < RIM - BALL / 2 and np.linalg.norm(inside[:2]) < INNER_RADIUS, inside
    assert on_hull[2] > RIM + 0.5 * BALL, on_hull  # the hull is solid: the ball lies on its lid


def test_an_open_cup_imports_settles_upright_and_holds_a_ball(catalog_dir):
    cup = load_catalog(catalog_dir).get("open_cup")
    assert not cup.watertight and cup.collision == "decomposed"
    ball, model = _drop_ball_into(cup, seconds=2.0)
    assert model.body("object").mass[0] > 0.005  # inertia from the parts: an open shell has no volume
    assert ball[2] < cup.extents[2] - BALL and np.linalg.norm(ball[:2]) < 0.04, ball
    spec = mujoco.MjSpec()  # dropped alone, tilted 10 degrees, from 2 cm: it comes to rest on its foot
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    add_class_meshes(spec, cup)
    body = spec.worldbody.add_body(name="cup", pos=[0, 0, 0.07], euler=[np.deg2rad(10), 0, 0])
    body.add_freejoint()
    add_object_geoms(body, "cup_geom", cup, (0.2, 0.8, 0.2, 1.0))
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=round(2.0 / model.opt.timestep))
    R = data.xmat[model.body("cup").id].reshape(3, 3)
    lowest = (cup.vertices @ R.T + data.xpos[model.body("cup").id])[:, 2].min()
    assert np.abs(data.qvel).max() < 0.05 and R[2, 2] > 0.999 and abs(lowest) < 0.004, (data.qvel, R[2], lowest)


def _rest_in(cls, pose: np.ndarray, seconds: float = 1.5) -> tuple[float, float]:
    """(tilt in degrees, speed m/s) of ``cls`` set 2 mm above the table in its stable pose ``pose`` (4, 4) and
    simulated for ``seconds``: the angle between the object-frame up direction at the start and at the end."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    add_class_meshes(spec, cls)
    sunk = max(0.0, -min(float((v @ pose[2, :3]).min()) + pose[2, 3] for v, _ in cls.collision_parts))
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose[:3, :3]).ravel())
    body = spec.worldbody.add_body(name="object", pos=[0, 0, pose[2, 3] + sunk + 0.002], quat=quat)
    body.add_freejoint()
    add_object_geoms(body, "object_geom", cls, (0.8, 0.2, 0.2, 1.0))
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=round(seconds / model.opt.timestep))
    up_end = data.xmat[model.body("object").id].reshape(3, 3)[2]  # world z in the object frame
    tilt = np.degrees(np.arccos(np.clip(up_end @ pose[2, :3], -1.0, 1.0)))
    return float(tilt), float(np.abs(data.qvel[:3]).max())


@pytest.mark.parametrize("name", ["bowl", "open_cup"])
def test_a_decomposed_objects_stable_poses_are_ones_it_really_rests_in(catalog_dir, name):
    """Computed on the convex parts (their hull on the table, the scene's centre of mass): dropped in each pose
    from 2 mm, the object stays in it within a few degrees; a bowl rests on its foot and on its rim."""
    cls = load_catalog(catalog_dir).get(name)
    downs = -cls.stable_poses[:, 2, :3]
    assert len(cls.stable_poses) >= 2 and downs[:, 2].min() < -0.99 and downs[:, 2].max() > 0.99, downs
    for pose in cls.stable_poses:
        tilt, speed = _rest_in(cls, pose)
        assert tilt < 4.0 and speed < 0.02, (name, np.round(pose[2, :3], 3), tilt, speed)


def test_masks_of_decomposed_objects_are_those_of_the_drawn_mesh(catalog_dir):
    """The parts collide but are never drawn: amodal and visible masks equal the visual mesh's projection."""
    from tablesim.presets import load_preset
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    preset = load_preset("thesis", camera={"width": 320, "height": 240}, catalog=str(catalog_dir),
                         classes=("bowl", "open_cup"), num_objects=2, exact=True, random_arms=False)
    scene = sample_scene(preset, sample_rng(3, 0))
    parts = [g for o in scene.objects for g in o.collision_geoms]
    assert len(parts) >= 6 and not set(parts) & set(scene.object_geoms.tolist())
    assert (scene.model.geom_group[parts] == COLLISION_GROUP).all() and (scene.model.geom_rgba[parts, 3] == 0).all()
    with Renderer(320, 240) as renderer:
        frame = renderer.render(scene)
    cat = load_catalog(catalog_dir)
    for o in frame.objects:
        cls = cat.get(o.label)
        raster = rasterize(project(frame.camera.K, transform(o.T_cam_obj, cls.vertices)), cls.faces, frame.shape)
        assert raster.sum() > 300
        amodal = frame.amodal_mask(o.instance_id)
        assert (raster & amodal).sum() / (raster | amodal).sum() >= 0.99, o.label
        if cls.watertight:  # (the table hides the inside bottom of an open cup: it rests a hair below the top)
            visible = frame.instances == o.instance_id
            expected = raster & ~((frame.instances > 0) & ~visible)  # less another object in front
            assert (expected & visible).sum() / (expected | visible).sum() >= 0.99, o.label


def test_a_dense_mesh_is_simplified_for_physics_and_rendering_and_its_original_kept(tmp_path):
    from tablesim.dataset.bop import load_ply, write_models
    from tablesim.presets import load_preset
    from tablesim.scene import compose

    dense = trimesh.creation.box(extents=(0.08, 0.06, 0.04))
    for _ in range(6):  # 49152 faces; convex: collision hull
        dense = dense.subdivide()
    dense.export(tmp_path / "ball.ply")
    add_objects([tmp_path / "ball.ply"], tmp_path / "cat", symmetry="none", collision=CollisionConfig(max_faces=8000))
    cat = load_catalog(tmp_path / "cat")
    cls = cat.get("ball")
    assert len(cls.faces) == len(dense.faces) == 49152 and cls.collision == "hull"
    vertices, faces = cls.visual_mesh
    assert 7000 <= len(faces) <= 8000 and cls.visual_watertight
    assert (np.abs(vertices) / [0.04, 0.03, 0.02]).max(1).min() > 1 - 1e-6  # still the box: all on its faces
    written = write_models(tmp_path / "bop", cat)
    assert len(load_ply(next(p for p in written if p.suffix == ".ply"))["faces"]) == 49152  # models/: the original
    preset = load_preset("thesis", catalog=str(tmp_path / "cat"), classes=("ball",))
    model = compose(preset, [], [], None, cat)
    assert model.mesh_facenum[model.mesh("mesh_ball").id] <= 8000  # what MuJoCo draws and collides


def test_import_is_deterministic(catalog_dir, files, tmp_path):
    add_objects([files["bowl"]], tmp_path / "again", collision=FAST)
    mine = {k: v for k, v in _tree(catalog_dir).items() if "bowl." in k and "hull" not in k}
    again = _tree(tmp_path / "again")
    assert set(mine) == {"meshes/bowl.obj", "collision/bowl.obj"} and {k: again[k] for k in mine} == mine


def test_a_failed_decomposition_leaves_the_catalog_as_it_was(catalog_dir, files, tmp_path, monkeypatch):
    import shutil

    import coacd

    root = tmp_path / "catalog"
    shutil.copytree(catalog_dir, root)
    before = _tree(root)

    def broken(*args, **kwargs):
        raise RuntimeError("no cut found")

    monkeypatch.setattr(coacd, "run_coacd", broken)
    with pytest.raises(AssetError, match=r"convex decomposition of .*bowl.stl.*no cut found.*--collision hull"):
        add_objects([files["bowl"]], root, names=["bowl2"], collision=FAST)
    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: [])
    with pytest.raises(AssetError, match=r"at least one part of non-zero volume, found 0 parts"):
        add_objects([files["bowl"]], root, names=["bowl2"], collision=FAST)
    assert _tree(root) == before
    (root / "collision" / "bowl.obj").write_text("o part_00\nv 0 0 0\nf 1 1 1\n")  # a broken parts file
    with pytest.raises(AssetError, match=r"parts file .*collision/bowl.obj"):
        load_catalog(root)


def test_objects_show_pictures_the_collision_parts_of_a_decomposed_class(catalog_dir):
    from tablesim.objects.preview import TILE, render_class

    cat = load_catalog(catalog_dir)
    decomposed, hull = render_class(cat.get("bowl")), render_class(cat.get("bowl_hull"))
    assert decomposed.shape[0] == hull.shape[0] + TILE  # one more row: the parts from four sides
    parts_row = decomposed[-TILE:].reshape(-1, 3)
    hues = {tuple(c) for c in (parts_row[parts_row.max(1) > 60] // 32)}
    assert len(hues) >= 5  # the parts in different colours
