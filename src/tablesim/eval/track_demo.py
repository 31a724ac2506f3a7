"""``tablesim track-demo``: track a scene's objects and draw the tracked model outlines over the RGB stream (GIF).

One scene is sampled from a preset (seeded), replayed with the static or moving protocol of
:mod:`tablesim.eval.replay` at ``hz``, and run through one :class:`~tablesim.perception.pipeline.Pipeline` per
tracker (ground-truth or learned segmentation, mesh pose, then tracking with re-detection). Each GIF frame
shows one panel per tracker: the outline of every tracked object's model at its estimated pose (grey and thin
while the track is lost) with its class and score, and the time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tablesim.catalog import load_catalog
from tablesim.errors import ConfigError
from tablesim.perception import stages
from tablesim.perception.pipeline import Pipeline
from tablesim.presets import load_preset
from tablesim.ros.sources import frame_of_render
from tablesim.seeding import sample_rng
from tablesim.viz import check_video_path, draw_outlines, model_silhouette, palette, tile, write_video


def run_track_demo(out: str | Path = "track.gif", trackers=("particle", "gaussian"), preset: str = "thesis",
                   seed: int = 0, motion: str = "moving", seconds: float = 3.0, hz: float = 10.0,
                   segmenter: str = "gt", width: int = 640, height: int = 480, on_frame=None,
                   record: str | Path | None = None, record_points: bool = False) -> dict:
    """Write the GIF or MP4 (by the suffix of ``out``; MP4 needs imageio-ffmpeg); with ``record`` also an MCAP
    file of ROS 2 messages (:mod:`tablesim.ros.mcap`: images, camera info, joints, tf of the true poses and of
    each tracker's estimates as ``estimate/<tracker>/...``, markers; ``record_points``: with point clouds),
    stamped with the replay time. ``on_frame(t, frame, estimates)``, when given, sees every frame (seconds, the
    rendered :class:`~tablesim.frame.Frame`, tracker -> its :class:`~tablesim.perception.types.Estimate` list).
    Returns {"path", "frames", "reinitialized": {tracker: count}, "record": path or None}."""
    from tablesim.eval.replay import moving_frames, static_frames
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene

    out = check_video_path(out)  # .gif or .mp4
    if motion not in ("static", "moving"):
        raise ConfigError(f"unknown tracking protocol {motion!r}; expected static or moving")
    catalog = load_catalog()
    fy = load_preset(preset).camera.scaled(width, height).fy
    scene = sample_scene(load_preset(preset, camera={"width": width, "height": height, "fy": fy}),
                         sample_rng(seed, 0))
    mesh = stages.build("pose", "mesh", catalog=catalog)
    pipes = {t: Pipeline(segmenter, None, mesh, t, catalog=catalog, seed=seed) for t in trackers}
    recorder = None
    if record is not None:
        from tablesim.ros.mcap import McapRecorder

        recorder = McapRecorder(record, points=record_points, catalog=catalog)
    renderer = Renderer(width, height)
    rng = np.random.default_rng(seed)
    frames_iter = (static_frames(scene, renderer, hz, seconds) if motion == "static"
                   else moving_frames(scene, renderer, rng, hz, seconds))
    colours = palette(16)[1:]
    images, reinit = [], dict.fromkeys(trackers, 0)
    try:
        for k, (t, frame) in enumerate(frames_iter):
            panels, estimates = [], {}
            for name, pipe in pipes.items():
                est = estimates[name] = pipe.initialize(frame) if k == 0 else pipe.update(frame, 1.0 / hz)
                reinit[name] += int(pipe.last_info.get("reinitialized", 0)) if k else 0
                sil = [model_silhouette(catalog.get(e.label).model_points, e.T_cam_obj, frame.camera.K, frame.shape,
                                        frame.camera.intrinsics.dist) for e in est]
                panels.append(draw_outlines(frame.rgb, sil, [f"{e.label} {e.score:.2f}" for e in est],
                                            [colours[e.track_id % len(colours)] for e in est],
                                            [e.status == "lost" for e in est], f"{name}  t = {t:.1f} s"))
            images.append(tile(panels, len(panels)))
            if on_frame is not None:
                on_frame(t, frame, estimates)
            if recorder is not None:
                recorder.write(frame_of_render(t, frame, scene, estimates))
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    finally:
        renderer.close()
    write_video(out, images, hz)
    if recorder is not None:
        recorder.close()
    return {"path": str(out), "frames": len(images), "reinitialized": reinit,
            "record": None if record is None else str(record)}
