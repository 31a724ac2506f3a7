"""Pick an OpenGL backend for MuJoCo before it is imported.

With no display (``DISPLAY``/``WAYLAND_DISPLAY`` unset) and no ``MUJOCO_GL`` chosen by the user, tablesim
selects EGL, which renders headless (on Mesa's llvmpipe when there is no GPU).
"""

from __future__ import annotations

import os
import sys

GL_HELP = (
    "MuJoCo could not start an OpenGL context (MUJOCO_GL={backend!r}): {error}. "
    "For headless rendering install EGL and Mesa, e.g. on Debian/Ubuntu "
    "`apt-get install libegl1 libgl1 libgles2 libosmesa6` (or libegl-mesa0), then use MUJOCO_GL=egl; "
    "MUJOCO_GL=osmesa is a slower software fallback; with a display use MUJOCO_GL=glfw."
)


def select_backend() -> str:
    """Set ``MUJOCO_GL`` (and PyOpenGL's platform) when unset and headless; return the backend in force."""
    if "MUJOCO_GL" not in os.environ and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        if "mujoco" not in sys.modules:
            os.environ["MUJOCO_GL"] = "egl"
    backend = os.environ.get("MUJOCO_GL", "glfw")
    if backend in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend
