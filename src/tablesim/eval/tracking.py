"""Tracking protocols of ``tablesim evaluate --tracker``: replay a sample's scene and track its objects.

Per image (the dataset sample's scene rebuilt exactly by :func:`tablesim.eval.replay.replay_scene`):

- ``static`` (the thesis protocol): objects at rest, frames at ``hz`` (10 Hz) for the longest of
  ``track_seconds``; ``moving``: objects slide and turn on smooth paths while an arm sweeps through the view
  (:func:`tablesim.eval.replay.moving_frames`).
- Each frame gets the configured depth noise (seeded by ``(seed, image_id, frame)``). The first frame starts a
  :class:`tablesim.perception.pipeline.Pipeline` (the configured segmenter, refinement and mesh pose, then the
  tracker); later frames update it (re-detecting low-scoring tracks when ``reinit`` is on).
- A track belongs to the visible ground-truth object of its class nearest to its first pose (within
  ``ASSOCIATE_M``); objects without one count as not detected. At every ``track_seconds`` the current
  estimate is scored against the truth of that frame (stage ``particle@1s`` etc., the same rows as the pose
  stages, so the report's per-class tables cover them, and one BOP results row per estimate of that frame in
  ``particle@1s_tablesim-SPLIT.csv``, with the frame's pipeline time on every row). Every frame also adds a
  ``curve`` entry (ADD-S per object and whether its track is lost), from which the report draws AUC and lost-track
  rate over time.
"""

from __future__ import annotations

import time

import numpy as np

from tablesim.dataset.bop import canonical_obj_ids
from tablesim.eval.report import bop_pose
from tablesim.metrics import pose_errors
from tablesim.perception.pipeline import Pipeline
from tablesim.seeding import stream
from tablesim.sensors import DepthSensor

ASSOCIATE_M = 0.05  # a track belongs to the nearest same-class object within this distance of its first pose


def stage_name(tracker: str, seconds: float) -> str:
    return f"{tracker}@{seconds:g}s"


def _frames(cfg, scene, renderer, rng):
    from tablesim.eval.replay import moving_frames, static_frames

    seconds = max(cfg.track_seconds)
    if cfg.motion == "static":
        return static_frames(scene, renderer, cfg.hz, seconds)
    return moving_frames(scene, renderer, rng, cfg.hz, seconds)


def _noisy(cfg, frame, image_id: int, k: int):
    """Frame ``k`` of image ``image_id`` as the configured depth sensor reads it (the frame itself for "none")."""
    if cfg.noise == "none":
        return frame

    sensor = DepthSensor(cfg.noise, near=frame.camera.near, far=frame.camera.far)
    return sensor.read(frame, stream(cfg.seed, image_id, k, purpose="track_depth_noise"))


def _associate(estimates, objects, taken: dict) -> None:
    """Add ``track_id -> instance_id`` pairs to ``taken`` for objects without a track: same class, nearest."""
    free = [o for o in objects if o.instance_id not in taken.values()]
    for e in sorted(estimates, key=lambda e: e.track_id):
        if e.track_id in taken:
            continue
        cands = [(np.linalg.norm(e.T_cam_obj[:3, 3] - o.T_cam_obj[:3, 3]), o) for o in free if o.label == e.label]
        if not cands:
            continue
        d, o = min(cands, key=lambda c: c[0])
        if d < ASSOCIATE_M:
            taken[e.track_id] = o.instance_id
            free.remove(o)


def track_image(cfg, sample, tracker: str, renderer, catalog, stages: dict) -> tuple[list[dict], list[dict],
                                                                                     list[float], dict]:
    """Rows (one per visible object and scoring time), curve entries (one per frame), per-frame pipeline
    seconds and BOP results rows (stage ``particle@1s`` -> one :func:`~tablesim.eval.report.bop_pose` row per
    estimate at that time) for one image and one tracker. ``stages`` holds the chunk's ``segmenter``,
    ``refiner`` (or None) and warmed-up ``mesh`` pose objects, shared by its images."""
    from tablesim.eval.replay import replay_scene

    index = sample.image_id - 1
    scene = replay_scene(cfg.data, index)
    rng = stream(cfg.seed, sample.image_id, purpose="track_motion")
    pipe = Pipeline(stages["segmenter"], stages["refiner"], stages["mesh"], tracker, reinit=cfg.reinit,
                    catalog=catalog, seed=cfg.seed)
    ids = {"image_id": sample.image_id, "scene_id": sample.scene_id, "im_id": sample.im_id}
    score_at = {int(round(s * cfg.hz)): s for s in cfg.track_seconds}
    rows, curve, seconds, taken, visible, poses = [], [], [], {}, None, {}
    for k, (t, frame) in enumerate(_frames(cfg, scene, renderer, rng)):
        frame = _noisy(cfg, frame, sample.image_id, k)
        if k == 0:
            estimates = pipe.initialize(frame, rng=stream(cfg.seed, sample.image_id, purpose="evaluation"))
            visible = [o for o in frame.objects if o.px_count_visib > 0]
        else:
            t0 = time.perf_counter()
            estimates = pipe.update(frame, 1.0 / cfg.hz)
            seconds.append(time.perf_counter() - t0)
        _associate(estimates, visible, taken)
        if k in score_at:
            frame_s = float(pipe.last_info["timings"]["total"])
            poses[stage_name(tracker, score_at[k])] = [bop_pose(sample, e, frame_s, canonical_obj_ids(catalog), catalog)
                                                       for e in estimates]
        by_obj = {taken[e.track_id]: e for e in estimates if e.track_id in taken}
        errs, lost = [], []
        for o in visible:
            e = by_obj.get(o.instance_id)
            truth = frame.object(o.instance_id)
            pts = catalog.get(o.label).model_points
            err = np.nan if e is None else pose_errors(e.T_cam_obj, truth.T_cam_obj, pts, e.has_rotation)["adds_m"]
            errs.append(err)
            lost.append(e is None or e.status == "lost")
            if k in score_at:
                row = {**ids, "instance_id": o.instance_id, "label": o.label, "stage": stage_name(tracker, score_at[k]),
                       "detected": e is not None, "iou": np.nan}
                if e is not None:
                    row.update(pose_errors(e.T_cam_obj, truth.T_cam_obj, pts, e.has_rotation))
                    row["lost"] = e.status == "lost"
                rows.append(row)
        curve.append({**ids, "tracker": tracker, "t": float(t), "adds_m": errs, "lost": lost,
                      "reinitialized": int(pipe.last_info.get("reinitialized", 0))})
    return rows, curve, seconds, poses


def renderer_for(sample):
    from tablesim.render import Renderer

    w, h = sample.camera.intrinsics.width, sample.camera.intrinsics.height
    return Renderer(w, h)
