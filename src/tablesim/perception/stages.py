"""The one registry of perception stage kinds: name -> factory, for segmenters, refiners, pose estimators and trackers.

- ``segmenter``: ``gt``, ``degraded``, ``color``, ``learned`` (context: ``checkpoint``, a path, learned only),
  ``results`` (another detector's COCO results; context: ``results``, the file or list, ``images`` {image id:
  (H, W)}, ``categories`` {category id: name}, optional ``score_threshold`` and ``other_images``; see
  :class:`~tablesim.perception.segment.ResultsSegmenter`); a segmenter is
  ``seg(rgb, depth, camera, truth=None, rng=None) -> list[Detection]``;
- ``refiner``: ``none`` (built as None), ``don``, ``grabcut``; a refiner is ``(detections, depth, camera) ->
  detections`` (one with ``needs_rgb``, GrabCut, also takes ``rgb=``);
- ``pose``: ``mask``, ``mask_ray``, ``mesh`` (context: ``catalog``); an estimator is
  ``(detections, depth, camera) -> list[PoseEstimate]``;
- ``tracker``: ``particle``, ``gaussian`` (context: ``catalog``, ``seed``); None and ``"none"`` build None; a tracker
  has ``initialize`` / ``update`` / ``add`` / ``score``.

``names(kind)`` lists a kind's names, ``validate(kind, name)`` checks one without building anything (no
checkpoint is loaded), ``build(kind, name_or_instance, **ctx)`` builds a stage by name or checks and returns a
given object, and ``report_name(kind, name)`` is the stage's name in evaluation reports (pose ``mesh`` ->
``mesh_pose``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tablesim.errors import AssetError, ConfigError, unknown
from tablesim.perception import learned
from tablesim.perception.pose import MaskPose, MeshPose
from tablesim.perception.refine import DonRefiner, GrabCutRefiner
from tablesim.perception.segment import ColorSegmenter, DegradedSegmenter, GroundTruthSegmenter, ResultsSegmenter
from tablesim.perception.track import GaussianTracker, ParticleTracker

TRACKER_METHODS = ("initialize", "update", "add", "score")


@dataclass(frozen=True)
class StageKind:
    """One registered stage: ``factory(**ctx)`` builds it; ``report`` is its stage name in evaluation reports."""

    name: str
    factory: Callable
    report: str


def _learned(checkpoint=None, catalog=None, **_):
    return learned.LearnedSegmenter(checkpoint, catalog=catalog)


def _results(results=None, images=None, categories=None, score_threshold=0.0, other_images=None, **_):
    if results is None or images is None or categories is None:
        raise ConfigError("the results segmenter serves a COCO results file: give results= (the file, e.g. "
                          "`tablesim evaluate --segmenter results --results FILE`), images= and categories= (the "
                          "split's image sizes and class names)")
    return ResultsSegmenter(results, images, categories, score_threshold, other_images)


def _mesh(catalog=None, **_):
    pose = MeshPose(catalog=catalog)
    pose.warmup()
    return pose


def _entries(table: dict[str, tuple[Callable, str | None]]) -> dict[str, StageKind]:
    return {name: StageKind(name, factory, report or name) for name, (factory, report) in table.items()}


REGISTRY: dict[str, dict[str, StageKind]] = {
    "segmenter": _entries({
        "gt": (lambda **_: GroundTruthSegmenter(), None),
        "degraded": (lambda **_: DegradedSegmenter(), None),
        "color": (lambda **_: ColorSegmenter(), None),
        "learned": (_learned, None),
        "results": (_results, None),
    }),
    "refiner": _entries({
        "none": (lambda **_: None, None),
        "don": (lambda **_: DonRefiner(), None),
        "grabcut": (lambda **_: GrabCutRefiner(), None),
    }),
    "pose": _entries({
        "mask": (lambda catalog=None, **_: MaskPose(catalog=catalog), "mask_pose"),
        "mask_ray": (lambda catalog=None, **_: MaskPose(bias="ray_class", catalog=catalog), "mask_pose_ray"),
        "mesh": (_mesh, "mesh_pose"),
    }),
    "tracker": _entries({
        "particle": (lambda catalog=None, seed=0, **_: ParticleTracker(catalog=catalog, seed=seed), None),
        "gaussian": (lambda catalog=None, seed=0, **_: GaussianTracker(catalog=catalog, seed=seed), None),
    }),
}
KIND_WORDS = {"segmenter": "segmenter", "refiner": "refiner", "pose": "pose estimator", "tracker": "tracker"}


def _table(kind: str) -> dict[str, StageKind]:
    if kind not in REGISTRY:
        raise unknown("stage kind", kind, REGISTRY)
    return REGISTRY[kind]


def names(kind: str) -> tuple[str, ...]:
    """The registered names of ``kind`` (``segmenter``, ``refiner``, ``pose``, ``tracker``), in registry order."""
    return tuple(_table(kind))


def validate(kind: str, name: str, checkpoint=None) -> None:
    """Raise a ConfigError unless ``name`` is a registered ``kind``; ``checkpoint`` (a path, the learned
    segmenter's only) must name a file (AssetError otherwise). Builds nothing and loads no network."""
    table = _table(kind)
    if name not in table:
        raise ConfigError(f"unknown {KIND_WORDS[kind]} {name!r}; expected one of: {', '.join(table)}")
    if checkpoint is not None and (kind, name) != ("segmenter", "learned"):
        raise ConfigError(f"a checkpoint is for the learned segmenter; found {KIND_WORDS[kind]} {name!r} with "
                          f"checkpoint {checkpoint}")
    if (kind, name) == ("segmenter", "learned"):
        _check_checkpoint(checkpoint)


def _check_checkpoint(checkpoint) -> None:
    """The learned segmenter's weights exist: ``checkpoint`` if given, else the shipped file."""
    if checkpoint is not None:
        if not Path(checkpoint).is_file():
            raise AssetError(f"expected a segmenter checkpoint at {checkpoint}, found no file")
        return
    path = learned.default_checkpoint()
    if not path.is_file():
        raise ConfigError(f"the learned segmenter needs a trained checkpoint; expected the shipped one at {path}, "
                          f"found none. Train one with: {learned.TRAIN_HINT} (then pass its path, or copy it to "
                          f"{path})")


def report_name(kind: str, name: str) -> str:
    """The stage's name in evaluation reports: pose ``mask`` -> ``mask_pose``, ``mask_ray`` -> ``mask_pose_ray``,
    ``mesh`` -> ``mesh_pose``; other kinds' names are their own."""
    validate(kind, name)
    return _table(kind)[name].report


def build(kind: str, stage, **ctx):
    """The ``kind`` stage ``stage``: a registered name built with ``ctx`` (``checkpoint``, ``catalog``, ``seed``,
    whichever the factory takes), or an object checked for the kind's interface and returned as is. For refiners
    and trackers None (and ``"none"``) is None."""
    if kind in ("refiner", "tracker") and (stage is None or stage == "none"):
        return None
    if isinstance(stage, str):
        validate(kind, stage, ctx.get("checkpoint"))
        return _table(kind)[stage].factory(**ctx)
    return _checked(kind, stage)


def _checked(kind: str, stage):
    """``stage`` if it has the interface of ``kind`` (see the module docstring), else a ConfigError."""
    _table(kind)
    if kind == "tracker":
        missing = [m for m in TRACKER_METHODS if not hasattr(stage, m)]
        if missing:
            raise ConfigError(f"expected a tracker with initialize/update/add/score, found {stage!r} without "
                              f"{missing}")
        return stage
    if not callable(stage):
        raise ConfigError(f"expected a {KIND_WORDS[kind]} name ({', '.join(names(kind))}) or a callable "
                          f"{KIND_WORDS[kind]}, found {stage!r}")
    return stage
