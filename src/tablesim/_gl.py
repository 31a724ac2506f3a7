"""Pick an OpenGL backend for MuJoCo before it is imported.

With no display (``DISPLAY``/``WAYLAND_DISPLAY`` unset) and no ``MUJOCO_GL`` chosen by the user, tablesim
selects EGL, which renders headless (on Mesa's llvmpipe when there is no GPU).

A process forked after it made a GL context inherits a context it cannot use: EGL in the child hangs (e.g.
Stable-Baselines3's ``SubprocVecEnv(start_method="fork")`` after the parent rendered waits forever in
``reset``). ``note_gl_context`` registers an ``os.register_at_fork`` hook, and ``check_not_forked`` (called
before every GL use) raises ``RenderError`` in such a child instead, saying to use spawn or forkserver.
"""

from __future__ import annotations

import os
import sys

from tablesim.errors import RenderError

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


FORK_HELP = (
    "this process (pid {pid}) was forked from process {parent} after that one had created a GL context, which "
    "cannot be used here (EGL would hang): start worker processes with 'spawn' or 'forkserver', e.g. "
    "SubprocVecEnv(env_fns, start_method='spawn'), gymnasium's AsyncVectorEnv(env_fns, context='spawn') or "
    "multiprocessing.get_context('spawn')"
)
_GL = {"pid": None, "forked_from": None, "hooked": False}


def _after_fork_in_child() -> None:
    if _GL["pid"] is not None:
        _GL["forked_from"] = _GL["pid"]
        _GL["pid"] = None


def note_gl_context() -> None:
    """Record that this process has created a GL context (children forked from now on refuse to render)."""
    if not _GL["hooked"]:
        os.register_at_fork(after_in_child=_after_fork_in_child)
        _GL["hooked"] = True
    if _GL["forked_from"] is None:
        _GL["pid"] = os.getpid()


def check_not_forked() -> None:
    """RenderError (``FORK_HELP``) in a process forked after its parent created a GL context."""
    if _GL["forked_from"] is not None:
        raise RenderError(FORK_HELP.format(pid=os.getpid(), parent=_GL["forked_from"]))
