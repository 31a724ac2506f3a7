"""The perception pipeline: segment -> (refine) -> pose -> track on RGB-D frames, with re-detection.

``Pipeline(segmenter, refiner, pose, tracker)`` takes each stage as a name of :mod:`tablesim.perception.stages`
or an object (built or checked by :func:`tablesim.perception.stages.build`):

- ``segmenter``: ``gt``, ``degraded``, ``color``, ``learned`` or a callable
  ``seg(rgb, depth, camera, truth=None, rng=None) -> list[Detection]``;
- ``refiner``: None / ``"none"``, ``"don"`` (:class:`~tablesim.perception.refine.DonRefiner`), ``"grabcut"``
  (:class:`~tablesim.perception.refine.GrabCutRefiner`) or a callable ``(detections, depth, camera) ->
  detections``; a refiner with ``needs_rgb`` is also given ``rgb=frame.rgb`` (None when the frame has none);
- ``pose``: ``"mesh"`` (:class:`~tablesim.perception.pose.MeshPose`), ``"mask"`` / ``"mask_ray"`` (position
  only, so only without a tracker), a callable ``(detections, depth, camera) -> list[PoseEstimate]``, or None
  (no pose stage: detections only, no estimates; only without a tracker);
- ``tracker``: ``"particle"``, ``"gaussian"``, None or an object with the trackers' ``initialize`` / ``update``
  / ``add`` / ``score`` interface.

``initialize(frame)`` detects and starts one track per posed detection; ``update(frame, dt)`` advances the tracks,
then, when some track is lost or scores under ``reinit_score`` (and ``reinit`` is on), detects once on that frame
and restarts those tracks from the new poses (same label, nearest to the track's last position within
``REINIT_RADIUS``; a lost track may take any same-label detection that no other track covers), under their old
ids; detections no track covers start new tracks, up to ``max_objects``. Without a tracker every ``update``
detects afresh. A frame without usable depth (None, wrong shape, nothing > 0) never raises: every estimate is
marked lost, and the next good frame re-detects. Depth in the wrong units (integer millimetres, or values mostly
beyond the camera's far plane) and a frame without a camera raise a ``ConfigError``. ``run_stages(frame)`` is one
detection step on its own (segment -> refine -> pose, with per-stage times), as the evaluation harness runs it.

A frame is anything with ``.rgb`` (H, W, 3) uint8, ``.depth`` (H, W) float32 m and ``.camera``
(:class:`~tablesim.geometry.Camera`): a :class:`~tablesim.frame.Frame` or an
:class:`~tablesim.perception.types.Observation`. Segmenters that need the ground truth (``needs_truth``) get
``frame.truth`` (:class:`~tablesim.frame.Truth` per object).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from tablesim.catalog import load_catalog
from tablesim.depth import check_depth
from tablesim.errors import ConfigError, DepthUnitsError
from tablesim.perception import stages
from tablesim.perception.pose import MaskPose
from tablesim.perception.types import Detected, Estimate, StageTimes

REINIT_RADIUS = 0.15  # m: a low-scoring track is restarted from a same-label detection at most this far away
STAGES = ("segment", "refine", "pose", "track")


def truth_of(frame) -> tuple | None:
    """``frame.truth`` (a ``Frame``'s or an ``Observation``'s ``Truth`` records) as a tuple, or None."""
    truth = getattr(frame, "truth", None)
    return tuple(truth) if truth is not None else None


def camera_of(frame):
    """``frame.camera``, refused with a ``ConfigError`` when the frame has none (every stage needs it)."""
    camera = getattr(frame, "camera", None)
    if camera is None or getattr(camera, "intrinsics", None) is None:
        raise ConfigError(f"expected a frame with a camera (tablesim.geometry.Camera: intrinsics, T_world_cam, "
                          f"near, far), found {type(camera).__name__}")
    return camera


def usable_depth(frame) -> np.ndarray | None:
    """The frame's depth as (H, W) float32 m (non-finite values set to 0 = no measurement), or None when it has
    none usable: no depth, one that ``check_depth`` rejects (not the camera's shape, negative) or no measurement
    at all; such a frame gives lost estimates. Depth in the wrong units (an integer millimetre image, or float
    values mostly beyond the camera's far plane) raises :class:`~tablesim.errors.DepthUnitsError`, and a frame
    without a camera a ``ConfigError``: those are the caller's mistakes, never a sensor dropout."""
    camera = camera_of(frame)
    depth = getattr(frame, "depth", None)
    if depth is None:
        return None
    try:
        depth = check_depth(depth, camera.intrinsics.shape, nonfinite="zero", far=getattr(camera, "far", None))
    except DepthUnitsError:
        raise
    except ConfigError:
        return None
    return depth if (depth > 0).any() else None


# ------------------------------------------------------------------------------------------------ pipeline


class Pipeline:
    """segment -> refine -> pose -> track with re-detection (see the module docstring).

    ``last_info`` after each call: ``timings`` (:class:`StageTimes`: ``segment``, ``refine``, ``pose``, ``track``,
    ``total`` in s; stages not run this call are 0), ``detected`` (bool), ``frame_ok`` (usable depth),
    ``reinitialized`` / ``new_tracks`` (counts this call), ``reinitialized_total`` (since ``initialize``).
    """

    def __init__(self, segmenter="gt", refiner=None, pose="mesh", tracker="particle", reinit_score: float = 0.3,
                 max_objects: int = 10, reinit: bool = True, catalog=None, seed: int = 0):

        if max_objects < 1:
            raise ConfigError(f"expected max_objects >= 1, found {max_objects}")
        if not 0.0 <= reinit_score <= 1.0:
            raise ConfigError(f"expected reinit_score in [0, 1], found {reinit_score}")
        self.catalog = catalog or load_catalog()
        self.segmenter = stages.build("segmenter", segmenter)
        self.refiner = stages.build("refiner", refiner)
        self.pose = None if pose is None else stages.build("pose", pose, catalog=self.catalog)
        self.tracker = stages.build("tracker", tracker, catalog=self.catalog, seed=seed)
        if self.tracker is not None and (self.pose is None or isinstance(self.pose, MaskPose)):
            raise ConfigError(f"a tracker needs full 6D poses; found pose {pose!r} (the mask pose gives positions "
                              f"only): use pose='mesh' or tracker=None")
        self.reinit_score, self.max_objects, self.reinit = float(reinit_score), int(max_objects), bool(reinit)
        self.rng = np.random.default_rng(seed)
        self.estimates: list[Estimate] = []
        self.last_info: dict = {}
        self._started = False
        self._reinit_total = 0
        self._next_id = 1

    # --------------------------------------------------------------------------------------------- public
    def initialize(self, frame, rng: np.random.Generator | None = None) -> list[Estimate]:
        """Detect on ``frame`` and start the tracks (replacing any); ``rng`` reseeds the segmenter and tracker."""
        t0 = time.perf_counter()
        if rng is not None:
            self.rng = rng
            if self.tracker is not None and hasattr(self.tracker, "rng"):
                self.tracker.rng = rng
        self._started, self._reinit_total = True, 0
        times = dict.fromkeys(STAGES, 0.0)
        depth = usable_depth(frame)
        poses = self._detect(frame, depth, times) if depth is not None else []
        if self.tracker is None:
            self.estimates = self._from_poses(poses, frame.camera)
        else:
            t1 = time.perf_counter()
            self.tracker.initialize([], frame.camera)
            self._next_id, scores = 1, {}
            for p in [p for p in poses if _posed(p)][: self.max_objects]:
                track = self._add(p, frame.camera)
                if track is not None:
                    scores[track.track_id] = self.tracker.score(track.T_world_obj, p.label, depth, frame.camera)
            times["track"] = time.perf_counter() - t1
            self.estimates = [self._estimate(t, t.status, scores.get(t.track_id)) for t in self.tracker.tracks]
        self._info(times, t0, depth is not None, depth is not None, 0, len(self.estimates))
        return list(self.estimates)

    def update(self, frame, dt: float = 0.1) -> list[Estimate]:
        """Advance by ``dt`` s to ``frame``; re-detect where tracks need it (see the module docstring)."""
        if not dt > 0:
            raise ConfigError(f"expected a positive time step dt, found {dt}")
        if not self._started:
            return self.initialize(frame)
        t0 = time.perf_counter()
        times = dict.fromkeys(STAGES, 0.0)
        depth = usable_depth(frame)
        if self.tracker is None:
            if depth is None:
                self.estimates = [replace(e, status="lost", score=0.0) for e in self.estimates]
            else:
                self.estimates = self._from_poses(self._detect(frame, depth, times), frame.camera)
            self._info(times, t0, depth is not None, depth is not None, 0, 0)
            return list(self.estimates)
        t1 = time.perf_counter()
        tracks = self.tracker.update(depth, frame.camera, dt)
        times["track"] = time.perf_counter() - t1
        need = [t for t in tracks if t.status == "lost" or t.score < self.reinit_score] if self.reinit else []
        restarted, new, scores, detected = set(), set(), {}, False
        if depth is not None and (need or not tracks):
            poses = [p for p in self._detect(frame, depth, times) if _posed(p)]
            detected = True
            restarted, new, scores = self._restart(tracks, need, poses, frame.camera, depth)
        self._reinit_total += len(restarted)
        self.estimates = [self._estimate(t, "reinitialized" if t.track_id in restarted else t.status,
                                         scores.get(t.track_id)) for t in self.tracker.tracks]
        self._info(times, t0, depth is not None, detected, len(restarted), len(new))
        return list(self.estimates)

    def detect(self, frame) -> list:
        """segment -> refine -> pose on one frame: ``PoseEstimate``s in the camera frame ([] without depth)."""
        depth = usable_depth(frame)
        return self._detect(frame, depth, dict.fromkeys(STAGES, 0.0)) if depth is not None else []

    def run_stages(self, frame, rng: np.random.Generator | None = None, poses: dict | None = None) -> Detected:
        """segment -> refine -> pose on one frame whose ``depth`` (H, W) m of the camera's shape is used as
        given (checked by ``check_depth``: a bad one raises, non-finite values read as 0); ``rng`` (default: the
        pipeline's) goes to segmenters that need the truth. ``poses`` (name -> estimator) replaces the pipeline's
        own pose stage (named ``"pose"``), e.g. to run several estimators on the same detections.
        Returns :class:`~tablesim.perception.types.Detected`."""
        camera = camera_of(frame)
        if getattr(frame, "depth", None) is None:
            raise ConfigError("expected a frame with a depth image, found depth None")
        depth = check_depth(frame.depth, camera.intrinsics.shape, nonfinite="zero", far=getattr(camera, "far", None))
        return self._stages(frame, depth, self.rng if rng is None else rng, poses)

    # --------------------------------------------------------------------------------------------- stages
    def _detect(self, frame, depth, times: dict) -> list:
        found = self._stages(frame, depth, self.rng, None)
        times.update(found.times)
        return found.poses.get("pose", [])

    def _stages(self, frame, depth, rng, poses) -> Detected:
        if poses is None:
            poses = {} if self.pose is None else {"pose": self.pose}
        times = {}
        t = time.perf_counter()
        dets = self._segment(frame, depth, rng)
        times["segment"] = time.perf_counter() - t
        t = time.perf_counter()
        if self.refiner is not None and dets:
            if getattr(self.refiner, "needs_rgb", False):  # a colour refiner (GrabCut) also gets the image
                dets = self.refiner(dets, depth, frame.camera, rgb=getattr(frame, "rgb", None))
            else:
                dets = self.refiner(dets, depth, frame.camera)
        times["refine"] = time.perf_counter() - t
        out = {}
        for name, estimator in poses.items():
            t = time.perf_counter()
            out[name] = estimator(list(dets), depth, frame.camera) if dets else []
            times[name] = time.perf_counter() - t
        return Detected(list(dets), out, StageTimes(times))

    def _segment(self, frame, depth, rng) -> list:
        if getattr(self.segmenter, "needs_truth", False):
            truth = truth_of(frame)
            if truth is None:
                raise ConfigError("this segmenter needs the ground truth: give a Frame (instances, objects) or an "
                                  "Observation with truth=...")
            return self.segmenter(getattr(frame, "rgb", None), depth, frame.camera, truth=truth, rng=rng)
        if getattr(frame, "rgb", None) is None:
            return []  # an image segmenter without an image finds nothing
        return self.segmenter(frame.rgb, depth, frame.camera)

    def _restart(self, tracks, need, poses, camera, depth):
        """Match pose estimates to the tracks that need them; restart those and start new tracks.
        Returns (restarted ids, new ids, {id: support score of the restarted pose})."""
        T_w = [camera.T_world_cam @ np.asarray(p.T_cam_obj, float) for p in poses]
        need_ids = {t.track_id for t in need}
        claimed, done = set(), set()
        # healthy tracks keep the detections of their own objects (one each)
        healthy = [t for t in tracks if t.track_id not in need_ids]
        for _, t, k in self._pairs(healthy, poses, T_w, lambda t, d: d <= self._cover(t.label)):
            if k not in claimed and t.track_id not in done:
                claimed.add(k)
                done.add(t.track_id)
        restarted, scores = set(), {}
        for _, t, k in self._pairs(need, poses, T_w, lambda t, d: d <= REINIT_RADIUS or t.status == "lost"):
            if k in claimed or t.track_id in done:
                continue
            claimed.add(k)
            done.add(t.track_id)
            s = float(self.tracker.score(T_w[k], t.label, depth, camera))
            if t.status == "lost" or s > t.score:  # a low-scoring track is replaced only by a better pose
                self.tracker.add(poses[k], camera, track_id=t.track_id)
                restarted.add(t.track_id)
                scores[t.track_id] = s
        new = set()
        for k, p in enumerate(poses):
            if k in claimed or len(self.tracker.tracks) >= self.max_objects:
                continue
            near = [t for t in self.tracker.tracks if t.label == p.label
                    and np.linalg.norm(t.T_world_obj[:3, 3] - T_w[k][:3, 3]) <= self._cover(p.label)]
            if not near:
                track = self._add(p, camera)
                if track is not None:
                    new.add(track.track_id)
                    scores[track.track_id] = float(self.tracker.score(T_w[k], p.label, depth, camera))
        return restarted, new, scores

    def _add(self, pose, camera):
        """Start a track under the pipeline's next id (ids 1, 2, ... from each ``initialize``)."""
        track = self.tracker.add(pose, camera, track_id=self._next_id)
        if track is not None:
            self._next_id += 1
        return track

    @staticmethod
    def _pairs(tracks, poses, T_w, allowed):
        """(distance m, track, pose index) of same-label pairs that ``allowed(track, distance)``, nearest first."""
        out = []
        for t in tracks:
            for k, p in enumerate(poses):
                if p.label == t.label:
                    d = float(np.linalg.norm(t.T_world_obj[:3, 3] - T_w[k][:3, 3]))
                    if allowed(t, d):
                        out.append((d, t.track_id, t, k))
        return [(d, t, k) for d, _, t, k in sorted(out, key=lambda x: (x[0], x[1], x[3]))]

    def _cover(self, label: str) -> float:
        """m: a detection this close to a track of its class is that track's object (half the class diameter)."""
        return 0.5 * self.catalog.get(label).diameter

    # --------------------------------------------------------------------------------------------- output
    @staticmethod
    def _estimate(track, status: str, score: float | None = None) -> Estimate:
        return Estimate(track.track_id, track.label, int(track.category_id), np.array(track.T_cam_obj, float),
                        np.array(track.T_world_obj, float), float(track.score if score is None else score), status)

    def _from_poses(self, poses, camera) -> list[Estimate]:
        """Estimates straight from pose estimates (no tracker): ids 1..n in detection order, this frame only."""
        out = []
        for p in poses[: self.max_objects]:
            T = np.asarray(p.T_cam_obj, float)
            ok = getattr(p, "status", "ok") != "too_few_points"
            out.append(Estimate(len(out) + 1, p.label, int(p.category_id), T.copy(), camera.T_world_cam @ T,
                                float(p.score) if ok else 0.0, "tracking" if ok else "lost",
                                bool(getattr(p, "has_rotation", True))))
        return out

    def _info(self, times: dict, t0: float, frame_ok: bool, detected: bool, restarted: int, new: int) -> None:
        times["total"] = time.perf_counter() - t0
        self.last_info = {"timings": StageTimes(times), "frame_ok": frame_ok, "detected": detected,
                          "reinitialized": restarted, "new_tracks": new, "reinitialized_total": self._reinit_total}


def _posed(p) -> bool:
    """A pose estimate a tracker can start from: a full pose, not "too_few_points"."""
    return getattr(p, "has_rotation", True) and getattr(p, "status", "ok") != "too_few_points"
