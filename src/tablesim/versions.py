"""The software stack that decides the bytes of what tablesim writes: library versions, the GL backend and the GL
renderer.

The same seed gives the same bytes only with the same stack, so ``dataset.json`` (and ``report.json``) record
:func:`stack`, and ``tablesim generate --resume`` compares it with the run it continues. A bottom-level module:
it imports no other tablesim module but ``tablesim._gl`` (which imports ``tablesim.errors``) (MuJoCo and PyOpenGL
only inside :func:`gl_renderer`).
"""

from __future__ import annotations

import functools
import importlib
import os
import platform
from importlib import metadata

from tablesim._gl import check_not_forked, note_gl_context, select_backend

#: key -> distribution names (the first one installed gives the version): the libraries whose versions decide the
#: bytes of a dataset (rendering, noise, PNG coding, meshes, COCO RLE).
DECIDING = {
    "mujoco": ("mujoco",),
    "numpy": ("numpy",),
    "opencv": ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless", "opencv-contrib-python"),
    "trimesh": ("trimesh",),
    "scipy": ("scipy",),
    "albumentations": ("albumentations",),
    "pycocotools": ("pycocotools",),
    "pillow": ("pillow",),
}


def version_of(distributions: tuple[str, ...]) -> str | None:
    """The installed version of the first of ``distributions`` that is installed; None when none is."""
    for dist in distributions:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return None


def versions(extra: tuple[str, ...] = ()) -> dict[str, str | None]:
    """key -> installed version (None: not installed) of the deciding libraries, Python, and the distributions
    named in ``extra`` (e.g. ``("torch",)`` for learned stages)."""
    out = {key: version_of(dists) for key, dists in DECIDING.items()}
    out.update({dist: version_of((dist,)) for dist in extra})
    out["python"] = platform.python_version()
    return out


@functools.cache
def gl_renderer() -> str | None:
    """The ``GL_RENDERER`` string (e.g. ``"llvmpipe (LLVM 15.0.7, 256 bits)"``) of a tiny offscreen context of the
    backend in force, read once per process; None when no GL context starts (the renderer reports why)."""
    check_not_forked()
    backend = select_backend()
    try:
        module = importlib.import_module(f"mujoco.{backend}")
        ctx = module.GLContext(8, 8)
    except Exception:  # noqa: BLE001 - no GL here: nothing rendered, nothing to record
        return None
    note_gl_context()
    try:
        ctx.make_current()
        from OpenGL import GL

        name = GL.glGetString(GL.GL_RENDERER)
        return name.decode() if isinstance(name, bytes) else None
    except Exception:  # noqa: BLE001
        return None
    finally:
        ctx.free()


def stack(extra: tuple[str, ...] = ()) -> dict:
    """JSON-ready ``{"versions": {key: version or None}, "gl_backend": MUJOCO_GL, "gl_renderer": str or None}``:
    what decides the bytes. ``extra`` adds distributions (e.g. ``("torch",)``). Renderers make their own context
    current before each draw, so reading the renderer string here never disturbs one."""
    backend = select_backend()
    return {"versions": versions(extra), "gl_backend": os.environ.get("MUJOCO_GL", backend),
            "gl_renderer": gl_renderer()}


def differences(old: dict, new: dict) -> list[str]:
    """``"name: old -> new"`` for each version, the GL backend and the GL renderer that differ between two
    :func:`stack` dicts (empty: the same stack)."""
    old_v, new_v = old.get("versions", {}), new.get("versions", {})
    out = [f"{k}: {old_v.get(k)} -> {new_v.get(k)}" for k in sorted(set(old_v) | set(new_v))
           if old_v.get(k) != new_v.get(k)]
    out += [f"{k}: {old.get(k)} -> {new.get(k)}" for k in ("gl_backend", "gl_renderer") if old.get(k) != new.get(k)]
    return out
