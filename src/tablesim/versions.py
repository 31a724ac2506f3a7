"""The versions that decide tablesim's bytes and numbers: libraries, Python and the GL backend.

``stack()`` is recorded in ``report.json`` (and compared by the golden tests), so that a number can be traced to
the libraries that made it.
"""

from __future__ import annotations

import os
import platform
from importlib import metadata

#: the distributions whose versions decide the rendered bytes and the scores
DECIDING = ("mujoco", "numpy", "opencv-python-headless", "trimesh", "scipy", "albumentations", "torch",
            "pycocotools", "pillow")


def version_of(dist: str) -> str | None:
    """The installed version of distribution ``dist``, or None when it is not installed."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def stack() -> dict:
    """``{"versions": {dist: version or None, ..., "python": ...}, "gl_backend": MUJOCO_GL or None,
    "gl_renderer": None}`` (the renderer string needs a GL context; None here)."""
    versions = {dist: version_of(dist) for dist in DECIDING}
    versions["python"] = platform.python_version()
    return {"versions": versions, "gl_backend": os.environ.get("MUJOCO_GL"), "gl_renderer": None}
