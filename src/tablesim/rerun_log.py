"""Log tablesim data to `rerun <https://rerun.io>`_: RGB-D images, segmentation, camera, object poses, tracks, errors.

Optional: ``pip install 'tablesim[viewer]'`` (the ``rerun-sdk`` package). Functions take plain data (arrays, a
:class:`~tablesim.geometry.Camera`, :class:`~tablesim.frame.Truth` records, pose estimates) and a recording
stream from :func:`open_stream`, which writes an ``.rrd`` file (headless: no viewer, no display) or spawns the
viewer. Nothing here draws or renders: the viewer does.

Entity paths (one recording holds every image or frame, on a timeline)::

    world                                     ViewCoordinates RIGHT_HAND_Z_UP (MuJoCo's world: z up), static
    world/camera                              Transform3D T_world_cam
    world/camera/image                        Pinhole K, resolution (W, H), camera_xyz RDF
    world/camera/image/rgb                    Image (H, W, 3) uint8
    world/camera/image/depth                  DepthImage (H, W) float32, metres (meter = 1), 0 = none
    world/camera/image/segmentation           SegmentationImage: category id of every visible pixel, 0 background
                                              (AnnotationContext on ``world``: class names and colours)
    world/camera/truth/<id>_<label>           Transform3D T_cam_obj + Mesh3D (model frame, m) in the object's hue
    world/camera/estimates/<stage>/<k>_<label>  Transform3D T_cam_obj + Boxes3D (the class' bounding box, wire)
                                              or Points3D (a position-only estimate)
    world/camera/tracks/<tracker>/<track_id>_<label>  the same for a tracked estimate (grey while lost)
    world/camera/trails/<tracker>/<track_id>_<label>  LineStrips3D of the track's positions so far (camera frame)
    errors/<stage>/<id>_<label>               Scalars: the object's ADD-S in m (t error for a position-only stage)
    world/grips, reward                       environment episodes: grip-site positions (world frame), reward

Frames. tablesim's camera frame is OpenCV's: x right, y down, z forward; rerun calls that ``RDF``
(``rr.ViewCoordinates.RDF``, its default for a Pinhole), and every ``T_cam_obj`` is logged as it is under
``world/camera``. ``world`` is MuJoCo's world frame (right-handed, z up: ``RIGHT_HAND_Z_UP``) and
``world/camera`` carries ``T_world_cam`` (the parent-from-child transform rerun expects), so the camera stands
where the robot's head camera is. Pixels: rerun's image coordinates put (0, 0) at the top-left *corner* of the
image (its default principal point is (W/2, H/2)), tablesim's at the *centre* of the top-left pixel
(``cx = (W-1)/2`` for a centred camera), so the pinhole gets :func:`rerun_K`: tablesim's K with the principal
point moved by (+0.5, +0.5) px, and a 3D point lands in the viewer on the pixel tablesim projects it to.

``<stage>`` is the report's stage name as one path part (:func:`entity_part`: ``particle@1s`` ->
``particle_at_1s``). Timelines: ``image`` (sequence: the COCO image id) for datasets and evaluations, ``time``
(seconds) for tracking runs, ``step`` (sequence) for environment episodes. An entity an image or frame no longer
has is cleared on it.
"""

from __future__ import annotations

import csv
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from tablesim.errors import ConfigError, DatasetError
from tablesim.eval.report import BOP_DATASET, results_filename
from tablesim.io import read_json
from tablesim.metrics import pose_errors
from tablesim.perception.types import PoseEstimate
from tablesim.viz import palette

INSTALL = "pip install 'tablesim[viewer]'  (or: pip install rerun-sdk)"
WORLD = "world"
CAMERA = "world/camera"
IMAGE = "world/camera/image"
TRUTH = "world/camera/truth"
ESTIMATES = "world/camera/estimates"
TRACKS = "world/camera/tracks"
TRAILS = "world/camera/trails"
ERRORS = "errors"
GRIPS = "world/grips"
REWARD = "reward"
IMAGE_PLANE_M = 0.15  # how far in front of the camera the viewer draws the image plane
TRUTH_ALPHA = 180  # opacity (0..255) of the ground-truth meshes, so the estimate boxes show through
LOST_COLOUR = (150, 150, 150)
DEPTH_PNG_UNITS_PER_M = 1000.0  # compressed depth: uint16 millimetres (rerun's ``meter``: units per metre)


def rerun():
    """The ``rerun`` module; a ConfigError with the install command when it is not installed."""
    try:
        import rerun as rr
    except ImportError as exc:
        raise ConfigError(f"logging to rerun needs the rerun SDK: {INSTALL}") from exc
    return rr


def open_stream(application: str, rrd: str | Path | None = None, spawn: bool = False):
    """A ``rerun.RecordingStream`` named ``application`` writing to the file ``rrd`` (headless), sending to a
    viewer it spawns (``spawn``: needs a display), or both. A ConfigError when neither is asked for, when ``rrd``
    does not end in ``.rrd`` or cannot be written, or when no viewer can start."""
    if rrd is None and not spawn:
        raise ConfigError("expected an .rrd file to write or spawn=True (a viewer), found neither")
    rr = rerun()
    stream = rr.RecordingStream(application)
    sinks = []
    if rrd is not None:
        sinks.append(rr.FileSink(_writable(Path(rrd))))
    if spawn:
        _spawn(rr, stream)
        sinks.append(rr.GrpcSink())  # the spawned viewer's default address
    stream.set_sinks(*sinks, default_blueprint=blueprint())
    return stream


def _writable(rrd: Path) -> str:
    if rrd.suffix != ".rrd":
        raise ConfigError(f"expected a rerun recording path ending in .rrd, found {rrd.name!r}")
    try:
        rrd.parent.mkdir(parents=True, exist_ok=True)
        rrd.touch()
    except OSError as exc:
        raise ConfigError(f"expected --rrd {rrd} to be a file tablesim can write, found "
                          f"{exc.strerror or type(exc).__name__}") from exc
    return str(rrd)


def _spawn(rr, stream) -> None:
    """Start the rerun viewer (not yet connected); a ConfigError saying to write a file instead when there is no
    display or no viewer executable."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ConfigError("expected a display (DISPLAY or WAYLAND_DISPLAY) for the rerun viewer, found none: write "
                          "a recording with --rrd FILE.rrd and open it with `rerun FILE.rrd` where there is one")
    try:
        rr.spawn(connect=False, recording=stream)
    except RuntimeError as exc:
        raise ConfigError(f"expected the rerun viewer executable `rerun` on PATH (it comes with {INSTALL}), "
                          f"found: {str(exc).splitlines()[0]}; or write a recording with --rrd FILE.rrd") from exc


def blueprint():
    """The default layout: the 3D scene beside the RGB, depth and segmentation images, errors below."""
    rrb = rerun().blueprint
    images = rrb.Vertical(rrb.Spatial2DView(origin=IMAGE, contents=["$origin/rgb"], name="rgb"),
                          rrb.Spatial2DView(origin=IMAGE, contents=["$origin/depth"], name="depth"),
                          rrb.Spatial2DView(origin=IMAGE, contents=["$origin/rgb", "$origin/segmentation"],
                                            name="segmentation"))
    top = rrb.Horizontal(rrb.Spatial3DView(origin=WORLD, name="scene"), images, column_shares=[2, 1])
    return rrb.Blueprint(rrb.Vertical(top, rrb.TimeSeriesView(origin=ERRORS, name="error (m)"), row_shares=[3, 1]))


def hue_colour(hue: float | None, fallback) -> tuple[int, int, int]:
    """RGB of a hue in degrees (saturated, bright); ``fallback`` when the hue is unknown (None)."""
    if hue is None:
        return tuple(int(c) for c in fallback)
    hsv = np.array([[[round(hue / 2) % 180, 200, 255]]], np.uint8)
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def class_image(shape: tuple[int, int], truths) -> np.ndarray:
    """(H, W) uint8 category id of every visible pixel (``Truth.mask_visib``), 0 where no object is."""
    img = np.zeros(shape, np.uint8)
    for g in truths:
        img[g.mask_visib] = g.category_id
    return img


def _png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ConfigError(f"expected an image OpenCV can write as PNG, found {image.dtype} {image.shape}")
    return buf.tobytes()


def rerun_K(K: np.ndarray) -> np.ndarray:
    """(3, 3) tablesim's camera matrix in rerun's pixel coordinates: the principal point + (0.5, 0.5) px."""
    out = np.array(K, dtype=np.float64)
    out[:2, 2] += 0.5
    return out


def _pose(rr, T: np.ndarray):
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


def entity_part(name: str) -> str:
    """``name`` (a stage, tracker or class) as one entity path part: ``particle@1s`` -> ``particle_at_1s``,
    ``mesh_pose+0.020`` -> ``mesh_pose_plus0.020``; any other character but letters, digits, ``_``, ``-`` and
    ``.`` becomes ``_`` (rerun would escape it)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name.replace("@", "_at_").replace("+", "_plus"))


def _name(number: int, label: str) -> str:
    return entity_part(f"{number}_{label}")


class RerunLog:
    """Logs to one recording ``stream`` with the object classes of ``catalog``; remembers what each group of
    entities held (to clear what a later image no longer has), the meshes already sent and the track trails.
    ``compress``: images as PNG (``EncodedImage``; depth as 16-bit millimetres, ``DEPTH_PNG_UNITS_PER_M``) instead
    of raw arrays: smaller files, slower logging, depth rounded to 1 mm."""

    def __init__(self, stream, catalog, compress: bool = False):
        self.rr, self.stream, self.catalog, self.compress = rerun(), stream, catalog, compress
        self.colours = palette(max(c.category_id for c in catalog) + 1)
        self._live: dict[str, set[str]] = {}
        self._mesh_at: dict[str, str] = {}
        self._trails: dict[str, list[np.ndarray]] = {}
        rr = self.rr
        stream.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        stream.log(WORLD, rr.AnnotationContext(
            [rr.ClassDescription(info=rr.AnnotationInfo(0, "background", (0, 0, 0)))]
            + [rr.ClassDescription(info=rr.AnnotationInfo(c.category_id, c.name, self.colour(c.category_id)))
               for c in catalog]), static=True)

    def close(self) -> None:
        """Send everything logged and close the file (writing its footer) and the viewer connection; a ConfigError
        when the spawned viewer did not take the data (it could not open a window, say)."""
        try:
            self.stream.flush()
        except RuntimeError as exc:
            raise ConfigError(f"expected the rerun viewer to receive the recording, found: "
                              f"{str(exc).splitlines()[0]}") from exc
        finally:
            self.stream.disconnect()

    def colour(self, category_id: int) -> tuple[int, int, int]:
        return tuple(int(x) for x in self.colours[category_id])

    def set_time(self, timeline: str, value) -> None:
        """Place what follows at ``value`` on ``timeline``: an int (a sequence: ``image``, ``step``) or seconds
        (a float: ``time``)."""
        if isinstance(value, int | np.integer):
            self.stream.set_time(timeline, sequence=int(value))
        else:
            self.stream.set_time(timeline, duration=float(value))

    def _group(self, group: str, paths: set[str]) -> None:
        """Clear the entities ``group`` held before and holds no more (an object a later image lacks)."""
        for gone in sorted(self._live.get(group, set()) - paths):
            self.stream.log(gone, self.rr.Clear(recursive=False))
            self._mesh_at.pop(gone, None)
            self._trails.pop(gone, None)
        self._live[group] = paths

    def camera(self, camera) -> None:
        """The camera: ``T_world_cam`` (4, 4, OpenCV frame) and its pinhole (:func:`rerun_K`, W x H)."""
        rr, intr = self.rr, camera.intrinsics
        self.stream.log(CAMERA, _pose(rr, camera.T_world_cam))
        self.stream.log(IMAGE, rr.Pinhole(image_from_camera=rerun_K(camera.K), resolution=[intr.width, intr.height],
                                          camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=IMAGE_PLANE_M))

    def rgbd(self, rgb: np.ndarray, depth: np.ndarray, camera, truths: Sequence) -> None:
        """One RGB-D image: camera, ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 m (0 = none), the
        segmentation of ``truths`` (:class:`~tablesim.frame.Truth`: visible masks) as a class image and every
        object's mesh at its true ``T_cam_obj``."""
        rr = self.rr
        self.camera(camera)
        if rgb is not None:
            self.stream.log(f"{IMAGE}/rgb", rr.EncodedImage(contents=_png(rgb[..., ::-1]), media_type="image/png")
                            if self.compress else rr.Image(rgb))
        if depth is not None:
            self.stream.log(f"{IMAGE}/depth", self._depth(np.asarray(depth, np.float32)))
        shape = (depth if depth is not None else rgb).shape[:2]
        self.stream.log(f"{IMAGE}/segmentation", rr.SegmentationImage(class_image(shape, truths)))
        paths = set()
        for g in truths:
            path = f"{TRUTH}/{_name(g.instance_id, g.label)}"
            paths.add(path)
            self.stream.log(path, _pose(rr, g.T_cam_obj))
            if self._mesh_at.get(path) != g.label:
                cls = self.catalog.get(g.label)
                self.stream.log(path, rr.Mesh3D(vertex_positions=cls.vertices, triangle_indices=cls.faces,
                                                albedo_factor=(*hue_colour(g.hue, self.colour(g.category_id)),
                                                               TRUTH_ALPHA)))
                self._mesh_at[path] = g.label
        self._group(TRUTH, paths)

    def _depth(self, depth: np.ndarray):
        if not self.compress:
            return self.rr.DepthImage(depth, meter=1.0)
        units = np.clip(np.rint(depth * DEPTH_PNG_UNITS_PER_M), 0, np.iinfo(np.uint16).max).astype(np.uint16)
        return self.rr.EncodedDepthImage(_png(units), media_type="image/png", meter=DEPTH_PNG_UNITS_PER_M)

    def sample(self, sample) -> None:
        """A dataset :class:`~tablesim.dataset.reader.Sample`: its RGB-D image, camera and ground truth."""
        self.rgbd(sample.rgb, sample.depth, sample.camera, sample.gts)

    def frame(self, frame) -> None:
        """A rendered :class:`~tablesim.frame.Frame`: its RGB-D image, camera and ground truth."""
        self.rgbd(frame.rgb, frame.depth, frame.camera, frame.truth)

    def _object(self, path: str, label: str, category_id: int, T: np.ndarray, has_rotation: bool, text: str,
                colour) -> None:
        rr, cls = self.rr, self.catalog.get(label)
        self.stream.log(path, _pose(rr, T))
        if has_rotation:
            self.stream.log(path, rr.Boxes3D(half_sizes=[cls.extents / 2], colors=[colour], labels=[text],
                                             fill_mode=rr.components.FillMode.MajorWireframe))
        else:
            self.stream.log(path, rr.Points3D([[0.0, 0.0, 0.0]], radii=[0.1 * cls.diameter], colors=[colour],
                                              labels=[text]))

    def estimates(self, stage: str, estimates: Sequence) -> None:
        """One stage's pose estimates on the current image: each has ``label``, ``category_id``, ``T_cam_obj``
        (4, 4, m, camera frame), ``score`` and ``has_rotation`` (a ``PoseEstimate``, an ``Estimate``); a box of
        the class' size at the pose (a point for a position-only estimate), labelled with class and score."""
        group, paths = f"{ESTIMATES}/{entity_part(stage)}", set()
        for k, e in enumerate(estimates):
            path = f"{group}/{_name(k, e.label)}"
            paths.add(path)
            self._object(path, e.label, e.category_id, e.T_cam_obj, e.has_rotation, f"{e.label} {e.score:.2f}",
                         self.colour(e.category_id))
        self._group(group, paths)

    def errors(self, stage: str, errors: dict) -> None:
        """Per-object errors (``(instance_id, label) -> metres``, NaN or None = no estimate) of one stage."""
        group, paths = f"{ERRORS}/{entity_part(stage)}", set()
        for (instance_id, label), err in errors.items():
            path = f"{group}/{_name(instance_id, label)}"
            paths.add(path)
            if err is not None and np.isfinite(err):
                self.stream.log(path, self.rr.Scalars(float(err)))
        self._group(group, paths)

    def tracks(self, tracker: str, estimates: Sequence) -> None:
        """One tracker's estimates (:class:`~tablesim.perception.types.Estimate`: ``track_id``, ``status``) on
        the current frame: a box per track in its track colour (grey while lost) and its trail so far."""
        part = entity_part(tracker)
        group, trails, paths = f"{TRACKS}/{part}", f"{TRAILS}/{part}", set()
        colours = palette(16)[1:]
        for e in estimates:
            name = _name(e.track_id, e.label)
            path = f"{group}/{name}"
            paths.add(path)
            lost = e.status == "lost"
            colour = LOST_COLOUR if lost else tuple(int(c) for c in colours[e.track_id % len(colours)])
            self._object(path, e.label, e.category_id, e.T_cam_obj, e.has_rotation,
                         f"{e.track_id} {e.label} {e.score:.2f}{' lost' if lost else ''}", colour)
            trail = self._trails.setdefault(path, [])
            trail.append(e.T_cam_obj[:3, 3].copy())
            self.stream.log(f"{trails}/{name}", self.rr.LineStrips3D([np.array(trail)], colors=[colour]))
        self._group(group, paths)
        self._group(trails, {f"{trails}/{p.rsplit('/', 1)[1]}" for p in paths})


def log_sample(stream, sample, catalog) -> RerunLog:
    """Log one dataset sample (image, camera, ground truth) to ``stream``; the ``RerunLog`` for more."""
    log = RerunLog(stream, catalog)
    log.sample(sample)
    return log


def log_estimates(log: RerunLog, stage: str, estimates, truths=None) -> dict:
    """Log ``estimates`` of ``stage`` and, given ``truths``, each object's error against its truth: estimates
    carry no link to an object, so each truth takes the nearest unclaimed estimate of its class (ADD-S in m for a
    full pose, the translation error for a position-only one). Returns the errors logged."""
    log.estimates(stage, estimates)
    if truths is None:
        return {}
    errors = object_errors(estimates, truths, log.catalog)
    log.errors(stage, errors)
    return errors


def object_errors(estimates, truths, catalog) -> dict:
    """``(instance_id, label) -> error`` (m; NaN: no estimate of its class left): each truth in ``truths`` order
    takes the nearest same-class estimate not yet taken; ADD-S (``metrics.pose_errors``) with rotation, else
    ``t_err_m``."""
    free, out = list(estimates), {}
    for g in truths:
        cands = [e for e in free if e.label == g.label]
        if not cands:
            out[(g.instance_id, g.label)] = float("nan")
            continue
        e = min(cands, key=lambda e: float(np.linalg.norm(e.T_cam_obj[:3, 3] - g.T_cam_obj[:3, 3])))
        free.remove(e)
        err = pose_errors(e.T_cam_obj, g.T_cam_obj, catalog.get(g.label).model_points, e.has_rotation)
        out[(g.instance_id, g.label)] = float(err["adds_m"] if e.has_rotation else err["t_err_m"])
    return out


def log_track_step(log: RerunLog, t: float, frame, estimates: dict) -> dict:
    """One frame of a tracking run at ``t`` s: the frame (image, camera, truth), each tracker's tracks
    (``estimates``: tracker name -> its ``Estimate`` list) and per-object errors. Returns tracker -> errors."""
    log.set_time("time", float(t))
    log.frame(frame)
    visible = [g for g in frame.truth if g.mask_visib.any()]
    out = {}
    for tracker, est in estimates.items():
        log.tracks(tracker, est)
        live = [e for e in est if e.status != "lost"]
        out[tracker] = object_errors(live, visible, log.catalog)
        log.errors(tracker, out[tracker])
    return out


def log_env_step(log: RerunLog, step: int, frame, info: dict, reward: float = 0.0) -> None:
    """One environment step on the ``step`` timeline: the head camera's ``frame`` (image, camera, truth), the grip
    sites (``info["T_world_grip"]``, world frame) as points and the step's reward."""
    log.set_time("step", int(step))
    if frame is not None:
        log.frame(frame)
    grips = np.asarray(info["T_world_grip"])[:, :3, 3]
    log.stream.log(GRIPS, log.rr.Points3D(grips, radii=[0.015], colors=[(255, 255, 255)],
                                          labels=[f"grip {k}" for k in range(len(grips))]))
    log.stream.log(REWARD, log.rr.Scalars(float(reward)))


# ----------------------------------------------------------------------------------------- dataset and report


def read_bop_results(path: Path, catalog, has_rotation: bool = True) -> dict:
    """``(scene_id, im_id) -> [PoseEstimate, ...]`` (m, camera frame) of a BOP 19 results CSV (R row-major, t in
    mm): what ``tablesim evaluate`` writes per pose stage; ``has_rotation`` False for a position-only stage."""
    out: dict = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            T = np.eye(4)
            T[:3, :3] = np.array(row["R"].split(), float).reshape(3, 3)
            T[:3, 3] = np.array(row["t"].split(), float) / 1000.0
            cls = catalog.by_id(int(row["obj_id"]))
            poses = out.setdefault((int(row["scene_id"]), int(row["im_id"])), [])
            poses.append(PoseEstimate(cls.name, cls.category_id, T, float(row["score"]), len(poses), has_rotation))
    return out


def read_instance_errors(path: Path) -> dict:
    """``(scene_id, im_id) -> stage -> (instance_id, label) -> error (m)`` of a report's ``instances.csv``: ADD-S
    for full-pose stages, the translation error for position-only ones, NaN for an undetected object."""
    out: dict = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["stage"] == "segmentation":
                continue
            value = row["adds_m"] if row.get("r_err_deg") else row.get("t_err_m")
            err = float(value) if value not in (None, "") else float("nan")
            key = (int(row["scene_id"]), int(row["im_id"]))
            out.setdefault(key, {}).setdefault(row["stage"], {})[(int(row["instance_id"]), row["label"])] = err
    return out


def log_split(log: RerunLog, split, limit: int | None = None, report: str | Path | None = None,
              stage_files: dict | None = None) -> int:
    """Log the samples of ``split`` (a ``SampleSequence``; the first ``limit``) on the ``image`` timeline (COCO
    image id), with, given an evaluation ``report`` folder, each pose stage's estimates and per-object errors
    (``instances.csv``); ``stage_files`` (stage -> (results file name, has_rotation)) defaults to
    :func:`report_stages` of a tablesim dataset. Returns the images logged."""
    n = len(split) if limit is None else min(limit, len(split))
    results, errors = {}, {}
    if report is not None and n:
        report = Path(report)
        stage_files = report_stages(report, split[0].split) if stage_files is None else stage_files
        results = {s: read_bop_results(report / name, log.catalog, rot) for s, (name, rot) in stage_files.items()}
        errors = read_instance_errors(report / "instances.csv")
    for k in range(n):
        sample = split[k]
        log.set_time("image", sample.image_id)
        log.sample(sample)
        key = (sample.scene_id, sample.im_id)
        for stage, by_image in results.items():
            log.estimates(stage, by_image.get(key, []))
            log.errors(stage, errors.get(key, {}).get(stage, {}))
    return n


def report_stages(report_dir: str | Path, split: str, dataset: str = BOP_DATASET) -> dict:
    """``stage -> (results file name, has_rotation)`` of an evaluation report folder (its ``report.json``)."""
    report = read_json(Path(report_dir) / "report.json")
    return {stage: (results_filename(stage, split, dataset), sc["mean"].get("adds_auc") is not None)
            for stage, sc in report.get("pose", {}).items()}


def log_dataset(log: RerunLog, reader, splits: Sequence[str] | None = None, limit: int | None = None,
                report: str | Path | None = None) -> dict:
    """Log a generated dataset (a :class:`~tablesim.dataset.reader.DatasetReader`): every split in ``splits``
    (default: every split that has images; the first ``limit`` images of each) on the ``image`` timeline, with
    an evaluation ``report`` folder's estimates and errors where given. Returns split -> images logged."""
    out = {}
    for name in reader.splits if splits is None else splits:
        try:
            split = reader.split(name)
        except DatasetError:
            if splits is None:  # a split the config names but that got no images
                continue
            raise
        out[name] = log_split(log, split, limit, report)
    return out
