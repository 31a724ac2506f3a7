"""File IO with atomic writes and clear errors: PNG (8/16-bit) and JSON.

Every writer writes a temporary file beside the target and renames it, so a crash never leaves a file that
looks complete. Written files get the permissions a plain ``open(path, "w")`` gives (``0o666`` less the umask).
Every reader raises ``DatasetError`` naming the file when it is missing, truncated or corrupt.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import threading
from pathlib import Path

import cv2
import numpy as np

from tablesim.errors import DatasetError

_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process's umask (permission bits), read without changing it where ``/proc`` tells it (Linux);
    elsewhere set and restored at once under a lock."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``; the file gets mode
    ``0o666 & ~umask``, as ``open(path, "w")`` would give it (``mkstemp`` alone gives 0o600)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def file_digest(path: str | Path) -> dict:
    """``{"bytes": size, "sha256": hex digest}`` of the file at ``path`` (raises OSError when it is missing)."""
    data = Path(path).read_bytes()
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an (H, W) uint8/uint16 or (H, W, 3) uint8 RGB image (deterministic)."""
    if image.dtype == bool:
        image = image.astype(np.uint8) * 255
    if image.ndim == 3:
        image = np.ascontiguousarray(image[..., ::-1])  # OpenCV stores BGR
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise DatasetError(f"could not encode a PNG of shape {image.shape} and dtype {image.dtype}")
    return buf.tobytes()


def write_png(path: str | Path, image: np.ndarray) -> Path:
    return atomic_write_bytes(path, encode_png(image))


def read_png(path: str | Path, expect: str = "any") -> np.ndarray:
    """Read a PNG: ``expect`` 'rgb' -> (H, W, 3) uint8 RGB, 'gray' -> (H, W) uint8, 'depth' -> (H, W) uint16."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"expected an image file at {path}, found none")
    data = np.frombuffer(path.read_bytes(), np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise DatasetError(f"{path}: expected a readable PNG, found a corrupt or truncated file ({data.size} bytes)")
    wanted = {"rgb": (3, np.uint8), "gray": (2, np.uint8), "depth": (2, np.uint16)}.get(expect)
    if wanted and (image.ndim != wanted[0] or image.dtype != wanted[1]):
        raise DatasetError(
            f"{path}: expected a {expect} PNG ({wanted[0]}-d {np.dtype(wanted[1]).name}), "
            f"found shape {image.shape} {image.dtype}"
        )
    return np.ascontiguousarray(image[..., ::-1]) if image.ndim == 3 else image


def write_json(path: str | Path, obj, indent: int | None = None) -> Path:
    text = json.dumps(obj, indent=indent, sort_keys=False, separators=None if indent else (",", ":"))
    return atomic_write_bytes(path, text.encode())


def read_json(path: str | Path, error: type[Exception] = DatasetError, hint: str = ""):
    """Parsed JSON of ``path``; ``error`` (with ``hint`` appended) names the file when it is missing or corrupt."""
    path = Path(path)
    if not path.is_file():
        raise error(f"expected the file {path}, found none{hint}")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"expected valid JSON in {path}, found a corrupt or truncated file ({exc}){hint}") from exc


def json_ready(x):
    """``x`` made JSON-ready, recursively: NaN -> None, numpy scalars -> Python numbers, tuples -> lists."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return None if math.isnan(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x
