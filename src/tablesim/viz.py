"""Pictures for people: depth colour maps, instance overlays, pose axes and contact sheets (PNG), videos (GIF, MP4)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from tablesim.errors import ConfigError
from tablesim.frame import Frame
from tablesim.geometry import mask_bbox, project, transform
from tablesim.io import current_umask
from tablesim.lens import project_K

AXIS_COLOURS = ((255, 40, 40), (40, 220, 40), (60, 110, 255))  # x red, y green, z blue (RGB)


def colorize_depth(depth: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8 turbo colour map of a depth image in metres; 0 (no measurement) is black."""
    valid = depth > 0
    if not valid.any():
        return np.zeros(depth.shape + (3,), np.uint8)
    lo = float(depth[valid].min()) if lo is None else lo
    hi = float(depth[valid].max()) if hi is None else hi
    scaled = np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)
    img = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    img[~valid] = 0
    return np.ascontiguousarray(img)


def palette(n: int) -> np.ndarray:
    """N distinct RGB colours (golden-angle hues)."""
    hsv = np.stack([(np.arange(n) * 137.508 / 2) % 180, np.full(n, 200), np.full(n, 255)], 1).astype(np.uint8)
    return cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0]


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.4) -> None:
    """White text on a dark box, bottom-left corner at ``org`` (in place)."""
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 2, y - h - 3), (x + w + 2, y + base), (20, 20, 20), -1)
    cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)


def overlay_masks(rgb: np.ndarray, masks, labels, outlines=None, alpha: float = 0.55, title: str | None = None):
    """RGB (H, W, 3) uint8 with each mask tinted, an optional outline per mask (e.g. its amodal mask) and its
    label at the top-left of the mask (or of its outline when nothing is visible)."""
    img = rgb.astype(np.float32)
    colours = palette(len(masks) + 1)[1:]
    for m, c in zip(masks, colours):
        img[m] = (1 - alpha) * img[m] + alpha * c
    img = img.astype(np.uint8)
    for k, (m, c, label) in enumerate(zip(masks, colours, labels)):
        box_mask = m
        if outlines is not None:
            contours, _ = cv2.findContours(outlines[k].astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(img, contours, -1, tuple(int(x) for x in c), 1)
            box_mask = m if m.any() else outlines[k]
        x, y, _, _ = mask_bbox(box_mask)
        _text(img, label, (x, max(12, y - 3)))
    if title:
        _text(img, title, (8, 20), 0.55)
    return img


def draw_instances(frame: Frame, alpha: float = 0.55) -> np.ndarray:
    """RGB with each visible instance tinted, its amodal outline and its label with visible fraction."""
    ids = [o.instance_id for o in frame.objects]
    masks = [frame.instances == i for i in ids]
    outlines = [frame.amodal[i - 1] for i in ids] if frame.amodal is not None else None
    labels = [f"{o.instance_id} {o.label} {o.visib_fract:.2f}" for o in frame.objects]
    return overlay_masks(frame.rgb, masks, labels, outlines, alpha)


def tile(images, columns: int) -> np.ndarray:
    """Grid of equally sized RGB images, row by row; empty cells are black."""
    if not images:
        raise ValueError("expected at least one image to tile, found none")
    rows = -(-len(images) // columns)
    blank = np.zeros_like(images[0])
    cells = list(images) + [blank] * (rows * columns - len(images))
    return np.vstack([np.hstack(cells[r * columns : (r + 1) * columns]) for r in range(rows)])


def draw_axes(rgb: np.ndarray, K: np.ndarray, T_cam_obj_list, lengths, thickness: int = 2) -> np.ndarray:
    """Project each pose's x, y, z axes (``lengths`` in m) onto a copy of ``rgb``."""
    img = rgb.copy()
    for T, length in zip(T_cam_obj_list, lengths):
        pts = transform(T, np.vstack([np.zeros(3), np.eye(3) * length]))
        if np.any(pts[:, 2] <= 0.01):
            continue
        uv = np.round(project(K, pts)).astype(int)
        for k, colour in enumerate(AXIS_COLOURS):
            cv2.line(img, tuple(uv[0]), tuple(uv[k + 1]), colour, thickness, cv2.LINE_AA)
    return img


def contact_sheet(frame: Frame, axis_lengths) -> np.ndarray:
    """2x2 sheet: RGB | colour-mapped depth / instance overlay | GT pose axes, each titled."""
    K = frame.camera.K
    tiles = [
        ("rgb", frame.rgb),
        ("depth (m, black = none)", colorize_depth(frame.depth)),
        ("instances (visible, amodal outline, visib fract)", draw_instances(frame)),
        (
            "GT poses (x red, y green, z blue)",
            draw_axes(frame.rgb, K, [o.T_cam_obj for o in frame.objects], axis_lengths),
        ),
    ]
    valid = frame.depth[frame.depth > 0]
    if valid.size:
        tiles[1] = (f"depth {valid.min():.2f}-{valid.max():.2f} m (black = none)", tiles[1][1])
    out = []
    for title, img in tiles:
        img = img.copy()  # never draw on the frame's own arrays
        _text(img, title, (8, 20), 0.55)
        out.append(img)
    return np.vstack([np.hstack(out[:2]), np.hstack(out[2:])])


def write_gif(path, frames: list[np.ndarray], fps: float):
    """Write ``frames`` ((H, W, 3) uint8) as a looping GIF at ``fps`` frames per second; returns ``path``."""

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return path


VIDEO_SUFFIXES = (".gif", ".mp4")
MP4_INSTALL = "pip install 'tablesim[video]' (imageio-ffmpeg, which ships an ffmpeg binary)"


def check_video_path(path) -> Path:
    """``path`` as a Path if it ends in ``.gif`` or ``.mp4`` (and, for MP4, imageio-ffmpeg is installed), else
    ConfigError; called before long work, so a bad output path fails first."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ConfigError(f"expected an output path ending in .gif or .mp4, found {path.name!r}")
    if path.suffix.lower() == ".mp4":
        _ffmpeg()
    return path


def _ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise ConfigError(f"writing MP4 needs imageio-ffmpeg, found it missing ({exc}); {MP4_INSTALL}") from exc
    return imageio_ffmpeg


def write_mp4(path, frames: list[np.ndarray], fps: float, quality: int = 23):
    """Write ``frames`` ((H, W, 3) uint8, all one size) as an H.264 MP4 (yuv420p, so any player shows it; odd
    sizes are padded with black to even ones) at ``fps``; ``quality`` is x264's CRF (lower = better). Written
    beside ``path`` and renamed, like every tablesim file. Returns ``path``."""
    ffmpeg = _ffmpeg()
    path = Path(path)
    if not frames:
        raise ConfigError(f"expected at least one frame for {path.name!r}, found none")
    H, W = frames[0].shape[:2]
    pad = ((0, H % 2), (0, W % 2), (0, 0))
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.mp4")
    writer = ffmpeg.write_frames(str(tmp), (W + W % 2, H + H % 2), fps=float(fps), codec="libx264",
                                 pix_fmt_out="yuv420p", macro_block_size=1, quality=None,
                                 output_params=["-crf", str(int(quality))], ffmpeg_log_level="error")
    try:
        writer.send(None)
        for f in frames:
            if f.shape[:2] != (H, W):
                raise ConfigError(f"expected every frame of {path.name!r} to be {H}x{W}, found {f.shape[:2]}")
            writer.send(np.ascontiguousarray(np.pad(f, pad)))
        writer.close()
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_video(path, frames: list[np.ndarray], fps: float):
    """``write_gif`` or ``write_mp4`` by the suffix of ``path`` (``check_video_path``); returns ``path``."""
    path = check_video_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4":
        return write_mp4(path, frames, fps)
    return write_gif(path, frames, fps)


def model_silhouette(points: np.ndarray, T_cam_obj: np.ndarray, K: np.ndarray, shape: tuple[int, int],
                     dist=()) -> np.ndarray:
    """(H, W) bool silhouette of model points (n, 3) (m, model frame) at ``T_cam_obj``: the points splatted
    (through the lens ``dist``, ``lens.project_K``) and closed (a dense model point set fills the outline at
    table distances)."""
    P = transform(T_cam_obj, points)
    mask = np.zeros(shape, np.uint8)
    P = P[P[:, 2] > 1e-3]
    if len(P):
        uv = np.rint(project_K(K, P, dist)).astype(np.int64)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < shape[0])
        mask[uv[ok, 1], uv[ok, 0]] = 1
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    return mask.astype(bool)


def draw_outlines(rgb: np.ndarray, silhouettes, labels, colours=None, dashed=None, title: str | None = None):
    """RGB (H, W, 3) uint8 with the outline of every (H, W) bool silhouette in its colour and its label beside
    it; ``dashed[i]`` draws outline i thin and grey (e.g. a lost track)."""
    img = np.ascontiguousarray(rgb.copy())
    colours = colours if colours is not None else palette(len(silhouettes) + 1)[1:]
    for k, (m, label) in enumerate(zip(silhouettes, labels)):
        if not m.any():
            continue
        lost = bool(dashed[k]) if dashed is not None else False
        c = (150, 150, 150) if lost else tuple(int(x) for x in colours[k])
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, contours, -1, c, 1 if lost else 2, cv2.LINE_AA)
        x, y, _, _ = mask_bbox(m)
        _text(img, label, (x, max(12, y - 3)), 0.35)
    if title:
        _text(img, title, (6, 16), 0.45)
    return img


SILHOUETTE_SUPERSAMPLE = 4  # mesh silhouettes are filled at this many samples per pixel and side


def mesh_silhouette(vertices: np.ndarray, faces: np.ndarray, T_cam_obj: np.ndarray, K: np.ndarray,
                    shape: tuple[int, int], dist=()) -> np.ndarray:
    """(H, W) bool silhouette of a triangle mesh (``vertices`` (n, 3) m in the model frame, ``faces`` (m, 3)
    int) at ``T_cam_obj`` (4x4, OpenCV camera frame) seen by ``K`` (pixel centres at integers): every face in
    front of the camera filled on a ``SILHOUETTE_SUPERSAMPLE``-times finer grid over the model's box, and a pixel
    in the silhouette when at least half of it is covered (OpenCV's polygon fill alone takes every pixel an edge
    touches, half a pixel too wide all round). With a lens ``dist`` the vertices go through it
    (``lens.project_K``) and each face is filled between them (straight edges: exact for the small faces of a
    model at table distances, to well under a pixel)."""
    P = transform(np.asarray(T_cam_obj, np.float64), np.asarray(vertices, np.float64))
    faces = np.asarray(faces)
    H, W = shape
    out = np.zeros((H, W), bool)
    tri = faces[(P[faces][:, :, 2] > 1e-3).all(axis=1)]
    if len(tri) == 0:
        return out
    uv = project_K(np.asarray(K, np.float64), np.where(P[:, 2:3] > 1e-3, P, 1.0), dist)[tri]  # (m, 3, 2)
    lo = np.maximum(np.floor(uv.reshape(-1, 2).min(axis=0)).astype(int) - 1, 0)
    hi = np.minimum(np.ceil(uv.reshape(-1, 2).max(axis=0)).astype(int) + 2, (W, H))
    if np.any(hi <= lo):
        return out
    s = SILHOUETTE_SUPERSAMPLE
    canvas = np.zeros(((hi[1] - lo[1]) * s, (hi[0] - lo[0]) * s), np.uint8)
    fine = ((uv - lo + 0.5) * s - 0.5) * 16  # canvas pixel units (centres at integers), 4 fractional bits
    limit = 16 * 4 * canvas.shape[1] + 16 * 4 * canvas.shape[0]  # far outside: clipped (OpenCV needs int32)
    for t in np.clip(np.rint(fine), -limit, limit).astype(np.int32):
        cv2.fillConvexPoly(canvas, t, 1, cv2.LINE_8, 4)
    cover = cv2.resize(canvas.astype(np.float32), (hi[0] - lo[0], hi[1] - lo[1]), interpolation=cv2.INTER_AREA)
    out[lo[1]:hi[1], lo[0]:hi[0]] = cover >= 0.5
    return out
