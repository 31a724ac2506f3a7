"""Generate tablesim's object catalog: meshes, BOP ``models_info.json`` and ``catalog.json``.

Run from the repository root::

    .venv/bin/python tools/make_meshes.py [--no-preview]

Builds the ten meshes here and hands them to the importer (``tablesim.objects.importer.prepare`` and
``write_catalog``, the code ``tablesim objects add`` runs: one way in), which computes the stable poses,
models_info and stored OBJ text. Writes, deterministically (the same bytes on every run):

- ``assets/meshes/<name>.obj``: watertight triangle meshes in metres, model frame at the centre of the
  axis-aligned bounding box, z up (the natural upright resting direction is +z, the base at -z);
- ``assets/models_info.json``: BOP models info (millimetres) with the classes' symmetries;
- ``assets/catalog.json``: class names, category ids, sets and stable resting poses (see
  ``tablesim.catalog`` for what the pose matrices mean);
- ``data/meshes_preview.png``: a MuJoCo render of all meshes, to look at (skip with ``--no-preview``).

Shapes are built from revolved 2D profiles (``trimesh.creation.revolve``), boxes, cylinders and swept tubes,
joined with manifold3d booleans. Symmetries are declared here, per class, from the construction; the
catalog tests check that each one maps its mesh onto itself.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))
from tablesim.catalog import clear_catalog_cache  # noqa: E402
from tablesim.objects.collision import CollisionConfig  # noqa: E402
from tablesim.objects.importer import Prepared, prepare, write_catalog  # noqa: E402
from tablesim.objects.symmetry import cube_rotations  # noqa: E402

ASSETS = REPO / "assets"
PREVIEW = REPO / "data" / "meshes_preview.png"

VESSEL_SECTIONS = 48  # revolve sections for cup, jug, teapot, bowl (bowl's continuous-symmetry error 0.14 mm)
TUBE_RING = 14  # vertices around a swept tube (spouts, handles)
HULL = CollisionConfig(mode="hull")  # the built-ins are simulated by MuJoCo's convex hull of the mesh


# ----------------------------------------------------------------------------------------------- geometry


def _union(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.boolean.union(list(meshes), engine="manifold")


def _difference(a: trimesh.Trimesh, b: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.boolean.difference([a, b], engine="manifold")


def _revolve(profile: list | np.ndarray, sections: int = VESSEL_SECTIONS) -> trimesh.Trimesh:
    """Solid of revolution about z of an (n, 2) (radius, z) profile that starts and ends on the axis.

    The profile runs counter-clockwise in the (r, z) half-plane (bottom centre, outwards, up, back to the
    top centre), so the normals point outwards.
    """
    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)
    _check_volume(mesh, "revolved profile")
    return mesh


def _arc(centre, radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    """(n, 2) points on a circle arc in the (r, z) plane, angles in radians from +r towards +z."""
    a = np.linspace(a0, a1, n)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def _bezier(control, n: int) -> np.ndarray:
    """(n, 3) points of a Bezier curve in the xz-plane from (k, 2) (x, z) control points."""
    control = np.asarray(control, dtype=np.float64)
    degree = len(control) - 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    basis = np.hstack([math.comb(degree, i) * t**i * (1 - t) ** (degree - i) for i in range(degree + 1)])
    xz = basis @ control
    return np.column_stack([xz[:, 0], np.zeros(n), xz[:, 1]])


def _tube(path: np.ndarray, radii, ring: int = TUBE_RING) -> trimesh.Trimesh:
    """Watertight tube with flat end caps along a polyline ``path`` (n, 3) lying in the xz-plane.

    ``radii`` is one radius (m) or one per path point (a tapered tube).
    """
    path = np.asarray(path, dtype=np.float64)
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (len(path),))
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    binormal = np.array([0.0, 1.0, 0.0])
    normal = np.cross(binormal, tangent)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    theta = np.linspace(0.0, 2.0 * np.pi, ring, endpoint=False)
    offsets = np.cos(theta)[None, :, None] * normal[:, None, :] + np.sin(theta)[None, :, None] * binormal
    rings = path[:, None, :] + radii[:, None, None] * offsets
    vertices = np.vstack([rings.reshape(-1, 3), path[[0, -1]]])
    faces = _tube_faces(len(path), ring)
    mesh = trimesh.Trimesh(vertices, faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    _check_volume(mesh, "tube")
    return mesh


def _tube_faces(n: int, ring: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(n - 1), np.arange(ring), indexing="ij")
    a = i * ring + j
    b = i * ring + (j + 1) % ring
    c = a + ring
    d = b + ring
    side = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
    start, end = n * ring, n * ring + 1
    j = np.arange(ring)
    cap0 = np.column_stack([np.full(ring, start), (j + 1) % ring, j])
    cap1 = np.column_stack([np.full(ring, end), (n - 1) * ring + j, (n - 1) * ring + (j + 1) % ring])
    return np.vstack([side, cap0, cap1])


def _check_volume(mesh: trimesh.Trimesh, what: str) -> None:
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError(
            f"{what}: expected a watertight, outward-wound solid, found watertight={mesh.is_watertight}, "
            f"winding_consistent={mesh.is_winding_consistent}, volume={mesh.volume:.3g}"
        )


def _centred(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A float64 copy with the origin moved to the centre of the axis-aligned bounding box."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    vertices = vertices - vertices.min(0) / 2 - vertices.max(0) / 2
    out = trimesh.Trimesh(vertices, np.asarray(mesh.faces, dtype=np.int64), process=True)
    out.fix_normals()
    return out


# ------------------------------------------------------------------------------------------------ shapes


def make_cube() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(0.05, 0.05, 0.05))


def make_sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=3, radius=0.03)


def make_lego_toy() -> trimesh.Trimesh:
    """A 2x4 Duplo-style brick at 1.5x: 96 x 48 x 28.8 mm body, hollow underneath with 3 tubes, 8 studs."""
    size, wall, top, pitch = np.array([0.096, 0.048, 0.0288]), 0.0024, 0.0036, 0.024
    body = trimesh.creation.box(extents=size, transform=_translate(0, 0, size[2] / 2))
    cavity_h = size[2] - top
    cavity = trimesh.creation.box(
        extents=(size[0] - 2 * wall, size[1] - 2 * wall, cavity_h + 0.002),
        transform=_translate(0, 0, cavity_h / 2 - 0.001),
    )
    tubes = [_annulus(0.0075, 0.0099, cavity_h + 0.001, (x, 0.0, cavity_h / 2)) for x in (-pitch, 0.0, pitch)]
    studs = [
        trimesh.creation.cylinder(
            radius=0.007, height=0.0078, sections=28, transform=_translate(x, y, size[2] + 0.0024)
        )
        for x in (-1.5 * pitch, -0.5 * pitch, 0.5 * pitch, 1.5 * pitch)
        for y in (-0.5 * pitch, 0.5 * pitch)
    ]  # 6.3 mm above the body, 1.5 mm sunk into it
    return _union(_difference(body, cavity), *tubes, *studs)


def _annulus(r_in: float, r_out: float, height: float, centre) -> trimesh.Trimesh:
    return trimesh.creation.annulus(
        r_min=r_in, r_max=r_out, height=height, sections=28, transform=_translate(*centre)
    )


def _translate(x: float, y: float, z: float) -> np.ndarray:
    return trimesh.transformations.translation_matrix((x, y, z))


def make_teapot() -> trimesh.Trimesh:
    """Bulbous body, a lid with a rim and a round knob (one revolve), a curved tapered spout, a handle."""
    body = CubicSpline(
        [0.002, 0.010, 0.022, 0.035, 0.050, 0.062, 0.070],
        [0.034, 0.041, 0.046, 0.047, 0.045, 0.039, 0.031],
    )
    z = np.linspace(0.002, 0.070, 12)
    profile = np.vstack(
        [
            [[0.0, 0.0015], [0.030, 0.0015], [0.0315, 0.0]],
            np.column_stack([body(z), z]),
            [[0.0335, 0.0712], [0.0335, 0.0730], [0.0300, 0.0745]],  # lid rim: a step that shows the lid
            [[0.024, 0.0790], [0.016, 0.0830], [0.008, 0.0850], [0.0048, 0.0862], [0.0048, 0.0880]],
            _arc((0.0, 0.0945), 0.0080, np.deg2rad(-35), np.deg2rad(90), 7),  # knob
        ]
    )
    profile[-1, 0] = 0.0
    pot = _revolve(profile)
    spout_path = _bezier([(0.024, 0.022), (0.062, 0.020), (0.075, 0.066)], 18)
    spout = _tube(spout_path, np.linspace(0.0115, 0.0055, len(spout_path)))
    handle = _tube(_bezier([(-0.030, 0.062), (-0.076, 0.070), (-0.074, 0.018), (-0.034, 0.020)], 20), 0.0055)
    return _union(pot, spout, handle)


def make_cup() -> trimesh.Trimesh:
    """A mug: 75 mm across, 82 mm tall, 4 mm wall, 7 mm floor, rounded rim, a C handle on -x."""
    radius, height, wall = 0.0375, 0.082, 0.004
    profile = np.vstack(
        [
            [[0.0, 0.0015], [0.030, 0.0015], [0.031, 0.0]],
            _arc((radius - 0.003, 0.003), 0.003, -np.pi / 2, 0.0, 4),
            [[radius, 0.030], [radius, 0.060]],
            _arc((radius - wall / 2, height - wall / 2), wall / 2, 0.0, np.pi, 6),  # rim
            [[radius - wall, 0.050], [radius - wall, 0.020]],
            _arc((radius - wall - 0.004, 0.011), 0.004, 0.0, -np.pi / 2, 4),
            [[0.0, 0.007]],
        ]
    )
    mug = _revolve(profile)
    handle = _tube(_bezier([(-0.030, 0.066), (-0.070, 0.072), (-0.070, 0.014), (-0.030, 0.020)], 20), 0.0055)
    inside_wall = trimesh.creation.cylinder(radius=radius - wall / 2, height=1.0, sections=VESSEL_SECTIONS)
    return _union(mug, _difference(handle, inside_wall))


def make_jug() -> trimesh.Trimesh:
    """A pitcher, 135 mm tall: bellied body, narrower neck, flared rim pulled into a pouring lip on +x."""
    height, wall = 0.135, 0.0035
    outer = CubicSpline(
        [0.003, 0.030, 0.060, 0.090, 0.113, 0.133],  # z, m
        [0.034, 0.042, 0.043, 0.038, 0.034, 0.038],  # outer radius, m
    )
    z_out = np.linspace(0.003, height - wall / 2, 14)
    z_in = np.linspace(height - wall / 2, 0.014, 12)
    profile = np.vstack(
        [
            [[0.0, 0.0015], [0.028, 0.0015], [0.029, 0.0], [0.032, 0.0]],
            np.column_stack([outer(z_out), z_out]),
            _arc((outer(z_out[-1]) - wall / 2, z_out[-1]), wall / 2, 0.0, np.pi, 6)[1:-1],
            np.column_stack([outer(z_in) - wall, z_in]),
            [[outer(0.010) - wall - 0.004, 0.0085], [0.0, 0.0085]],
        ]
    )
    body = _pour_lip(_revolve(profile), z0=0.088, top=height)
    handle = _tube(_bezier([(-0.033, 0.116), (-0.080, 0.124), (-0.076, 0.036), (-0.038, 0.036)], 22), 0.0062)
    z_mid = np.linspace(0.0, height, 12)
    mid_wall = _revolve(
        np.vstack([[[0.0, 0.0]], np.column_stack([outer(z_mid) - wall / 2, z_mid]), [[0.0, height]]])
    )
    return _union(body, _difference(handle, mid_wall))


def _pour_lip(mesh: trimesh.Trimesh, z0: float, top: float) -> trimesh.Trimesh:
    """Pull the wall above ``z0`` outwards and a little up around +x into a pouring lip.

    Inner and outer wall move alike, so the wall keeps its thickness; the topology is unchanged.
    """
    v = mesh.vertices.copy()
    phi = np.arctan2(v[:, 1], v[:, 0])
    s = np.clip((v[:, 2] - z0) / (top - z0), 0.0, None) ** 2 * np.exp(-((phi / 0.42) ** 2))
    r = np.hypot(v[:, 0], v[:, 1])
    scale = np.where(r > 0, (r + 0.013 * s) / np.maximum(r, 1e-12), 1.0)
    v[:, :2] *= scale[:, None]
    v[:, 2] += 0.005 * s
    out = trimesh.Trimesh(v, mesh.faces, process=True)
    _check_volume(out, "jug with lip")
    return out


def make_bowl() -> trimesh.Trimesh:
    """An open bowl, 130 mm across and 62 mm tall, elliptical 4 mm wall on a foot ring."""
    centre_z, a, b, wall = 0.060, 0.065, 0.057, 0.004
    theta0 = np.arcsin(0.037 / a)
    theta = np.linspace(theta0, np.pi / 2, 13)
    profile = np.vstack(
        [
            [[0.0, 0.004], [0.029, 0.004], [0.030, 0.0], [0.034, 0.0], [0.036, 0.004]],
            np.column_stack([a * np.sin(theta), centre_z - b * np.cos(theta)]),
            _arc((a - wall / 2, centre_z), wall / 2, 0.0, np.pi, 6)[1:-1],
            np.column_stack([(a - wall) * np.sin(theta[::-1]), centre_z - (b - wall) * np.cos(theta[::-1])]),
            [
                [0.018, centre_z - (b - wall) * np.cos(np.arcsin(0.018 / (a - wall)))],
                [0.0, centre_z - b + wall],
            ],
        ]
    )
    return _revolve(profile)


def make_box() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(0.08, 0.05, 0.12))


def make_cylinder() -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=0.03, height=0.10, sections=64)


def make_box_small() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(0.05, 0.035, 0.07))


# -------------------------------------------------------------------------------------------- symmetries


def _rot(axis, degrees: float) -> np.ndarray:
    return Rotation.from_rotvec(np.deg2rad(degrees) * np.asarray(axis, dtype=np.float64)).as_matrix()


def _half_turns(*axes) -> list[np.ndarray]:
    return [_rot(axis, 180.0) for axis in axes]


def _cube_rotations() -> list[np.ndarray]:
    """The 23 non-identity rotations of the cube (the importer's detection candidates)."""
    return cube_rotations()


Z = (0.0, 0.0, 1.0)
X = (1.0, 0.0, 0.0)
Y = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class Spec:
    """One class to generate: ``discrete`` non-identity rotations, ``continuous`` axes through the origin."""

    name: str
    build: Callable[[], trimesh.Trimesh]
    sets: tuple[str, ...]
    discrete: list = field(default_factory=list)
    continuous: list = field(default_factory=list)


SPECS = [
    Spec("cube", make_cube, ("thesis",), _cube_rotations()),
    # All of SO(3). BOP's format cannot say that; two continuous axes (z and x) generate the group.
    Spec("sphere", make_sphere, ("thesis",), [], [Z, X]),
    Spec("lego_toy", make_lego_toy, ("thesis",), _half_turns(Z)),  # the studs break the flips
    Spec("teapot", make_teapot, ("thesis",)),
    Spec("cup", make_cup, ("thesis", "grasp")),
    Spec("jug", make_jug, ("thesis",)),
    Spec("bowl", make_bowl, ("thesis",), [], [Z]),
    Spec("box", make_box, ("grasp",), _half_turns(X, Y, Z)),
    Spec("cylinder", make_cylinder, ("grasp",), _half_turns(X), [Z]),
    Spec("box_small", make_box_small, ("grasp",), _half_turns(X, Y, Z)),
]


# ------------------------------------------------------------------------------------------------ output


def build_all() -> list[tuple[Spec, trimesh.Trimesh]]:
    """Every class's mesh, centred on its bounding box, checked to be a watertight outward-wound solid."""
    built = [(spec, _centred(spec.build())) for spec in SPECS]
    for spec, mesh in built:
        _check_volume(mesh, spec.name)
    return built


def prepared_classes(built: list[tuple[Spec, trimesh.Trimesh]]) -> list[Prepared]:
    """The built-in classes as the importer prepares them (``tablesim.objects.importer.prepare``): category ids
    1..10 in ``SPECS`` order, the declared symmetries and sets, metres, the centred meshes' own origin, hull
    collision. Stable poses, models_info and the stored OBJ text all come from the importer."""
    return [prepare(mesh, spec.name, cid, units="m", sets=spec.sets, declared=_declared(spec), collision=HULL,
                    origin="keep") for cid, (spec, mesh) in enumerate(built, start=1)]


def _declared(spec: Spec) -> tuple[list, list]:
    """The spec's symmetries as the importer takes declared ones: (4, 4) rotations, (axis, offset) pairs (m)."""
    discrete = []
    for rotation in spec.discrete:
        pose = np.eye(4)
        pose[:3, :3] = rotation
        discrete.append(pose)
    return discrete, [(np.asarray(axis, dtype=np.float64), np.zeros(3)) for axis in spec.continuous]


def write_assets(built: list[tuple[Spec, trimesh.Trimesh]], assets: Path = ASSETS) -> None:
    """Build the catalog with the importer in a fresh folder beside ``assets`` and move its files in:
    ``catalog.json``, ``models_info.json`` and ``meshes/<name>.obj`` (nothing else under ``assets`` changes)."""
    assets.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".catalog.", dir=assets.parent) as tmp:
        catalog = write_catalog(Path(tmp) / "catalog", prepared_classes(built), [s.name for s, _ in built])
        (assets / "meshes").mkdir(exist_ok=True)
        for spec, _ in built:
            os.replace(catalog / "meshes" / f"{spec.name}.obj", assets / "meshes" / f"{spec.name}.obj")
        for name in ("models_info.json", "catalog.json"):
            os.replace(catalog / name, assets / name)
    clear_catalog_cache()


def report(built: list[tuple[Spec, trimesh.Trimesh]], prepared: list[Prepared]) -> None:
    for cid, ((spec, mesh), p) in enumerate(zip(built, prepared), start=1):
        probs = np.asarray(p.entry["stable_probs"])
        size = mesh.extents * 1000
        print(
            f"{cid:2d} {spec.name:10s} faces {len(mesh.faces):5d}  size {size[0]:5.1f} x {size[1]:5.1f} x "
            f"{size[2]:5.1f} mm  volume {mesh.volume * 1e6:6.1f} cm3  stable {np.round(probs, 3).tolist()}"
        )


def render_preview(path: Path = PREVIEW, assets: Path = ASSETS, tile: int = 320) -> None:
    """Render every mesh alone from the side, from above and from below with MuJoCo into one PNG grid."""
    importlib.import_module("tablesim")  # picks a headless GL backend before mujoco is imported
    import mujoco
    from PIL import Image

    model, names = _preview_model(assets, tile)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    views = (("side", 30.0, -20.0), ("above", 60.0, -65.0), ("below", 30.0, 40.0))
    rows = []
    with mujoco.Renderer(model, height=tile, width=tile) as renderer:
        for group in (names[:5], names[5:]):
            for _, azimuth, elevation in views:
                tiles = [_render_one(renderer, data, model, name, azimuth, elevation) for name in group]
                rows.append(np.hstack(tiles))
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.vstack(rows)).save(path)


def _preview_model(assets: Path, tile: int):
    import mujoco

    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = spec.visual.global_.offheight = tile
    spec.stat.extent = 1.0  # near clip 1 cm, whatever the spacing of the objects
    names = [s.name for s in SPECS]
    for i, name in enumerate(names):
        spec.add_mesh(name=name, file=str(assets / "meshes" / f"{name}.obj"))
        body = spec.worldbody.add_body(name=name, pos=[5.0 * i, 0.0, 0.0])
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, rgba=_hue(i, len(names)))
        body.add_light(pos=[0.3, -0.5, 0.8], dir=[-0.3, 0.5, -0.8], diffuse=[0.7, 0.7, 0.7])
        body.add_light(pos=[-0.4, 0.3, -0.5], dir=[0.4, -0.3, 0.5], diffuse=[0.3, 0.3, 0.3])
    return spec.compile(), names


def _render_one(renderer, data, model, name: str, azimuth: float, elevation: float) -> np.ndarray:
    import mujoco

    camera = mujoco.MjvCamera()
    camera.lookat[:] = data.body(name).xpos
    camera.distance, camera.azimuth, camera.elevation = 0.27, azimuth, elevation
    renderer.update_scene(data, camera)
    return renderer.render()


def _hue(i: int, n: int) -> list[float]:
    import colorsys

    return [*colorsys.hsv_to_rgb(i / n, 0.55, 0.85), 1.0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-preview", action="store_true", help="do not render data/meshes_preview.png")
    args = parser.parse_args(argv)
    built = build_all()
    report(built, prepared_classes(built))
    write_assets(built)
    if not args.no_preview:
        render_preview()
        print(f"wrote {PREVIEW}")
    print(f"wrote {len(built)} meshes, models_info.json and catalog.json under {ASSETS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
