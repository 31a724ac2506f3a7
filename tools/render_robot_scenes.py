"""Render the base scenes at the robot's ``home`` keyframe, for a visual check.

Writes, for each of ``scenes/table.xml`` and ``scenes/shelf.xml``:
  data/scene_<name>.png          640x480 RGB from ``head_camera``
  data/scene_<name>_front.png    640x480 RGB from a free camera in front-left of the robot
  data/scene_<name>_back.png     640x480 RGB from a free camera behind-right of the robot
With ``--robot baxter_mesh`` (robosuite's meshes, tablesim.robots) the names end in ``_baxter_mesh``.

Usage: MUJOCO_GL=egl python tools/render_robot_scenes.py [--out data] [--robot baxter_mesh]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT = 640, 480


def _save_png(path: Path, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image as PNG without extra dependencies beyond what is installed."""
    try:
        import cv2

        cv2.imwrite(str(path), rgb[:, :, ::-1])
    except ImportError:  # pragma: no cover - fallback
        from PIL import Image

        Image.fromarray(rgb).save(path)


def _free_camera(lookat, distance, azimuth, elevation) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance = distance
    cam.azimuth = azimuth
    cam.elevation = elevation
    return cam


def render_scene(name: str, out: Path, robot: str = "baxter") -> list[Path]:
    from tablesim.scene import base_model

    model = base_model(name, robot)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    written = []
    with mujoco.Renderer(model, HEIGHT, WIDTH) as renderer:
        tail = "" if robot == "baxter" else f"_{robot}"
        views = {
            f"scene_{name}{tail}.png": "head_camera",
            f"scene_{name}_front{tail}.png": _free_camera([0.4, 0.0, 1.0], 3.0, 220.0, -25.0),
            f"scene_{name}_back{tail}.png": _free_camera([0.3, 0.0, 1.1], 3.2, 20.0, -15.0),
        }
        for fname, cam in views.items():
            renderer.update_scene(data, camera=cam)
            path = out / fname
            _save_png(path, renderer.render())
            written.append(path)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "data")
    parser.add_argument("--scenes", nargs="*", default=["table", "shelf"])
    parser.add_argument("--robot", default="baxter", help="baxter (primitives) | baxter_mesh (robosuite's meshes)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.scenes:
        for path in render_scene(name, args.out, args.robot):
            print(path)


if __name__ == "__main__":
    main()
