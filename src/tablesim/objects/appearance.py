"""An imported object's own appearance: its texture image and UVs, or its vertex colours baked into a texture.

What import keeps (``tablesim.objects.importer``), per class, in the catalog folder:

- ``textures/<name>.png``: the texture image, RGB (alpha dropped), re-encoded as PNG (an OBJ's ``map_Kd``, a GLB's
  embedded base-colour texture, a PLY's ``TextureFile``; any format trimesh reads), at most ``MAX_TEXTURE_PX`` a
  side (larger ones are shrunk; UVs are relative and unaffected);
- ``textures/<name>.uv.npy``: (m, 3, 2) float32 texture coordinates of each corner of each face of the catalog
  mesh (``meshes/<name>.obj``, in its face order), OBJ's convention: (0, 0) the image's bottom-left corner, v up.
  They live beside the mesh, not in it, so the catalog mesh stays what geometry, physics and metrics use (an OBJ
  with ``vt`` would be split at UV seams and stop being watertight).

UVs are carried over from the file's faces to the catalog mesh's by face: each catalog face takes the file face
whose centroid is nearest (the same face when the mesh was only scaled and re-centred) and each corner's UV is
interpolated on it in barycentric coordinates, so a face turned over by import keeps its UVs.

Vertex colours (a PLY's ``red green blue``, or face colours): MuJoCo meshes take texture coordinates but no
colours, so they are **baked**: each face becomes one texel of a square texture holding the mean colour of its
three corners, and all three corners of the face point at that texel's centre. Colours are flat per face (no
interpolation across a face); for a scan, whose faces are small, that is close to the original. A material colour
(``Kd``, ``baseColorFactor``) is not applied to a texture: the image is used as given.

A file that names a texture image that is not there (a missing ``map_Kd`` PNG, a missing ``.mtl``) imports with a
``tablesim.errors.AppearanceWarning`` naming the file, and without appearance: the class is drawn in its hue.
"""

from __future__ import annotations

import io
import json
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from tablesim.errors import AppearanceWarning
from tablesim.io import encode_png

MAX_TEXTURE_PX = 2048  # longest side of a stored texture image
TEXTURES_DIR = "textures"


@dataclass(frozen=True, eq=False)
class Look:
    """An object's own appearance: ``image`` (H, W, 3) uint8 RGB, ``face_uv`` (m, 3, 2) float32 per catalog face
    corner (OBJ convention, v up) and ``source`` (what it came from, e.g. ``"texture material_0.png"``)."""

    image: np.ndarray = field(repr=False)
    face_uv: np.ndarray = field(repr=False)
    source: str

    def files(self, name: str) -> dict[str, bytes]:
        """The catalog files of class ``name``: relative path -> bytes (a PNG and an .npy, deterministic)."""
        buffer = io.BytesIO()
        np.lib.format.write_array(buffer, np.ascontiguousarray(self.face_uv, dtype="<f4"), allow_pickle=False)
        return {image_path(name): encode_png(self.image), uv_path(name): buffer.getvalue()}

    def entry(self, name: str) -> dict:
        """The ``"texture"`` entry of the class in ``catalog.json``."""
        return {"image": image_path(name), "uv": uv_path(name), "from": self.source}


def image_path(name: str) -> str:
    return f"{TEXTURES_DIR}/{name}.png"


def uv_path(name: str) -> str:
    return f"{TEXTURES_DIR}/{name}.uv.npy"


# ---------------------------------------------------------------------------------------------------- reading


def read_look(path: str | Path, scale: float, centre: np.ndarray, target: trimesh.Trimesh) -> Look | None:
    """The appearance of the mesh file ``path`` carried onto ``target`` (the catalog mesh: the file's points times
    ``scale`` minus ``centre``, in metres), or None when the file has none (an AppearanceWarning when it names a
    texture file that is missing)."""
    path = Path(path)
    missing = missing_texture_files(path)
    if missing:
        warnings.warn(f"{path}: expected the texture file {missing[0]} it names, found none; importing the mesh "
                      "without its texture (it is drawn in its hue)", AppearanceWarning, stacklevel=3)
        return None
    try:
        source = trimesh.load(path, force="mesh", process=False)
    except Exception:  # noqa: BLE001 - read_mesh has read this file already; a second reader's failure: no look
        return None
    if not isinstance(source, trimesh.Trimesh) or len(source.faces) == 0:
        return None
    corners = (np.asarray(source.vertices, np.float64) * scale - centre)[np.asarray(source.faces)]
    images = [f.name for f in named_texture_files(path) if f.suffix.lower() != ".mtl"]
    # an OBJ or PLY with UVs but no image named gets a placeholder image from trimesh: not the object's look
    found = _texture(source) if images or path.suffix.lower() not in (".obj", ".ply") else None
    if found is not None:
        image, uv = found
        what = f"texture {images[0]}" if images else "embedded texture"
        return Look(_bounded(image), carry_uv(corners, uv[np.asarray(source.faces)], target), what)
    colours = _face_colours(source)
    if colours is None:
        return None
    image, uv = bake_face_colours(colours)
    return Look(image, carry_uv(corners, uv, target), "vertex colours, baked one texel per face")


def _texture(mesh: trimesh.Trimesh):
    """(image (H, W, 3) uint8, uv (n, 2) per vertex) of a textured mesh, else None."""
    visual = mesh.visual
    if getattr(visual, "kind", None) != "texture" or getattr(visual, "uv", None) is None:
        return None
    material = getattr(visual, "material", None)
    image = getattr(material, "image", None)
    if image is None:
        image = getattr(material, "baseColorTexture", None)
    if image is None or len(visual.uv) != len(mesh.vertices):
        return None
    rgb = np.asarray(image.convert("RGB"), dtype=np.uint8)
    return rgb, np.asarray(visual.uv, np.float64)


def _face_colours(mesh: trimesh.Trimesh) -> np.ndarray | None:
    """(m, 3) uint8 mean colour of each face of a mesh with vertex or face colours, else None."""
    visual = mesh.visual
    if getattr(visual, "kind", None) not in ("vertex", "face"):
        return None
    if visual.kind == "vertex":
        colours = np.asarray(visual.vertex_colors, np.float64)[np.asarray(mesh.faces), :3].mean(axis=1)
    else:
        colours = np.asarray(visual.face_colors, np.float64)[:, :3]
    return np.clip(np.round(colours), 0, 255).astype(np.uint8)


def _bounded(image: np.ndarray) -> np.ndarray:
    side = max(image.shape[:2])
    if side <= MAX_TEXTURE_PX:
        return np.ascontiguousarray(image)
    f = MAX_TEXTURE_PX / side
    size = (max(1, round(image.shape[1] * f)), max(1, round(image.shape[0] * f)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def bake_face_colours(colours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A square texture (s, s, 3) uint8 with one texel per face colour (``colours`` (m, 3) uint8, row-major from
    the top-left) and the (m, 3, 2) UVs that put all three corners of face k at the centre of texel k."""
    m = len(colours)
    side = max(1, int(np.ceil(np.sqrt(m))))
    image = np.zeros((side * side, 3), np.uint8)
    image[:m] = colours
    k = np.arange(m)
    u = (k % side + 0.5) / side
    v = 1.0 - (k // side + 0.5) / side  # v up: row 0 of the image is v = 1
    uv = np.repeat(np.stack([u, v], axis=1)[:, None, :], 3, axis=1)
    return image.reshape(side, side, 3), uv


def carry_uv(corners: np.ndarray, corner_uv: np.ndarray, target: trimesh.Trimesh) -> np.ndarray:
    """(m, 3, 2) float32 UVs of ``target``'s face corners: each target face takes the source face (``corners``
    (k, 3, 3) m with ``corner_uv`` (k, 3, 2)) of the nearest centroid, and each corner the barycentric
    interpolation of that face's UVs at the corner (projected onto the face's plane)."""
    tri = np.asarray(target.vertices, np.float64)[np.asarray(target.faces)]
    _, j = cKDTree(corners.mean(axis=1)).query(tri.mean(axis=1))
    a, b, c = corners[j, 0], corners[j, 1], corners[j, 2]
    e1, e2 = b - a, c - a
    d00, d01, d11 = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    det = d00 * d11 - d01**2
    det = np.where(np.abs(det) > 1e-30, det, 1.0)
    out = np.empty((len(tri), 3, 2))
    for k in range(3):
        p = tri[:, k] - a
        d20, d21 = (p * e1).sum(-1), (p * e2).sum(-1)
        w1 = (d11 * d20 - d01 * d21) / det
        w2 = (d00 * d21 - d01 * d20) / det
        w = np.stack([1 - w1 - w2, w1, w2], axis=1)
        out[:, k] = (w[:, :, None] * corner_uv[j]).sum(axis=1)
    return out.astype(np.float32)


# ----------------------------------------------------------------------------------------- texture files named


def named_texture_files(path: Path) -> list[Path]:
    """The texture (and material) files a mesh file names, there or not: an OBJ's ``mtllib`` files and their
    ``map_Kd`` images, a PLY's ``comment TextureFile``, a glTF's image URIs (a GLB embeds its images)."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".obj":
            return _obj_files(path)
        if suffix == ".ply":
            return _named(path, re.findall(rb"comment\s+TextureFile\s+(\S+)", _ply_header(path)))
        if suffix == ".gltf":
            images = json.loads(path.read_text(errors="replace")).get("images", [])
            uris = [i.get("uri", "") for i in images if isinstance(i, dict)]
            return _named(path, [u.encode() for u in uris if u and not u.startswith("data:")])
    except (OSError, ValueError, AttributeError):
        return []
    return []


def missing_texture_files(path: Path) -> list[str]:
    """The files of :func:`named_texture_files` that are not there."""
    return [str(f) for f in named_texture_files(path) if not f.is_file()]


def _named(path: Path, names) -> list[Path]:
    return [path.parent / n.decode(errors="replace") for n in names]


def _ply_header(path: Path) -> bytes:
    with open(path, "rb") as f:
        head = f.read(65536)
    return head.split(b"end_header", 1)[0]


def _obj_files(path: Path) -> list[Path]:
    libs = [name for line in path.read_bytes().splitlines() if line.startswith(b"mtllib")
            for name in line.split()[1:]]
    files = []
    for mtl in _named(path, libs):
        files.append(mtl)
        if mtl.is_file():
            files += _named(mtl, [line.split()[-1] for line in mtl.read_bytes().splitlines()
                                  if line.strip().startswith(b"map_Kd") and len(line.split()) > 1])
    return files
