"""Deterministic, sharded, resumable dataset generation on local processes or a Ray cluster.

Sample ``i`` depends only on ``(seed, i)``: its scene is drawn from ``sample_rng(seed, i)`` and its sensor
noise from ``noise_rng(seed, i)``, so the files are byte-identical whatever the number of workers and the
backend. Indices are cut into shards of ``shard_size``; a worker renders a shard's samples and writes each
sample's files, then its record (atomically, last). The merge then reads the records in index order and
writes the COCO and BOP annotation files, the preview and ``dataset.json``.

Resume: a run writes its config to ``records/config.json`` and its software stack (``tablesim.versions.stack``)
to ``records/stack.json`` first; ``resume=True`` checks the config is the same and the stack too (unless
``allow_other_versions``), verifies each recorded sample's files against the sizes and sha256 digests in its
record, and renders only the samples without an intact record, so an interrupted or damaged run finishes into
the same bytes. A run that fails before any sample is done leaves ``--out`` as it found it (new or empty).
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import shutil
import time
import warnings
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from tablesim.dataset import bop, coco
from tablesim.dataset.files import (
    APPEARANCE_KEY,
    BOP_DIR,
    CATALOG_KEY,
    COCO_DIR,
    RECORDS_DIR,
    parse_split,
    sample_paths,
    split_ranges,
)
from tablesim.dataset.sample import record_in_file_frame, sample_intact, write_sample
from tablesim.errors import ConfigError, DatasetError
from tablesim.io import atomic_write_bytes, read_json, read_png, write_json, write_png
from tablesim.presets import load_preset
from tablesim.seeding import stream
from tablesim.sensors import DEPTH_NOISE_MODELS, DepthSensor
from tablesim.version import __version__
from tablesim.versions import differences, stack
from tablesim.viz import overlay_masks, tile
from tablesim.workers import exit_with_parent

FORMATS = ("coco", "bop")
BACKENDS = ("process", "ray")
CONFIG_FILE = f"{RECORDS_DIR}/config.json"
STACK_FILE = f"{RECORDS_DIR}/stack.json"
MANIFEST = "dataset.json"
PREVIEW = "preview.png"
VISIB_BINS = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0000001)


@dataclass(frozen=True)
class GenerateConfig:
    """Everything that decides a dataset's bytes (workers and backend do not)."""

    num: int = 100
    preset: str = "thesis"
    seed: int = 0
    split: str = "train=0.85,val=0.15"
    formats: tuple[str, ...] = FORMATS
    noise: str = "none"
    keep_clean_depth: bool = False
    polygons: bool = False
    shard_size: int = 10
    camera: dict = field(default_factory=dict)  # keys replacing the preset's camera block (CameraConfig fields)

    def __post_init__(self):
        if not isinstance(self.num, int) or self.num < 1:
            raise ConfigError(f"expected --num >= 1, found {self.num!r}")
        if not isinstance(self.preset, str) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"expected a preset name and a seed >= 0, found {self.preset!r}, {self.seed!r}")
        if not isinstance(self.polygons, bool) or not isinstance(self.keep_clean_depth, bool):
            raise ConfigError("expected polygons and keep_clean_depth to be true or false")
        if self.shard_size < 1:
            raise ConfigError(f"expected a shard size >= 1, found {self.shard_size}")
        bad = [f for f in self.formats if f not in FORMATS]
        if bad or not self.formats:
            raise ConfigError(f"expected formats from {', '.join(FORMATS)}, found {', '.join(self.formats) or 'none'}")
        self._check_split()
        if self.noise not in DEPTH_NOISE_MODELS:
            raise ConfigError(f"unknown noise model {self.noise!r}; expected one of: {', '.join(DEPTH_NOISE_MODELS)}")

    def _check_split(self) -> None:
        """Every split must get at least one sample of ``num``."""
        sizes = {name: len(r) for name, r in split_ranges(self.num, parse_split(self.split)).items()}
        empty = [name for name, n in sizes.items() if n == 0]
        if empty:
            counts = ", ".join(f"{name} {n}" for name, n in sizes.items())
            raise ConfigError(f"expected at least one sample in every split, found --split {self.split!r} with --num "
                              f"{self.num} gives {counts} sample(s) ({', '.join(empty)} empty): raise --num or change "
                              "the fractions")

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["formats"] = list(self.formats)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> GenerateConfig:
        d = dict(d)
        d["formats"] = tuple(d.get("formats", FORMATS))
        return cls(**d)

    def ranges(self) -> dict[str, range]:
        return split_ranges(self.num, parse_split(self.split))

    def shards(self) -> list[range]:
        return [range(s, min(s + self.shard_size, self.num)) for s in range(0, self.num, self.shard_size)]


def _check_views(cfg: GenerateConfig, preset) -> None:
    """With ``preset.views`` = N, every split must start at a multiple of N: one layout's views never straddle
    two splits (a ConfigError saying which split does)."""
    for name, r in cfg.ranges().items():
        if preset.views > 1 and len(r) and r.start % preset.views:
            raise ConfigError(f"preset {preset.name!r} has {preset.views} views per layout, but split {name!r} "
                              f"starts at sample {r.start}; choose --num and --split so that every split starts at "
                              f"a multiple of {preset.views} (one layout's views must stay in one split)")


def noise_rng(seed: int, index: int) -> np.random.Generator:
    """The sensor-noise stream of sample ``index``: independent of the scene stream ``sample_rng``."""
    return stream(seed, index, purpose="depth_noise")


# ------------------------------------------------------------------------------------------- workers

_WORKER: dict = {}  # per process: the renderer and preset, reused across shards


def _worker_state(cfg: GenerateConfig):
    from tablesim.render import Renderer

    key = (cfg.preset, json.dumps(cfg.camera, sort_keys=True))
    if _WORKER.get("key") != key:
        preset = load_preset(cfg.preset, camera=dict(cfg.camera))
        intr = preset.intrinsics()
        if "renderer" in _WORKER:
            _WORKER["renderer"].close()
        _WORKER.update(key=key, preset=preset, renderer=Renderer(intr.width, intr.height))
    return _WORKER["preset"], _WORKER["renderer"]


def render_sample(root: Path, cfg: GenerateConfig, index: int) -> dict:
    """Draw, render and write sample ``index``; returns its record."""
    from tablesim.scene import sample_view

    preset, renderer = _worker_state(cfg)
    scene = sample_view(preset, cfg.seed, index, _WORKER.setdefault("layouts", {}))
    frame = renderer.render(scene)
    sensor = DepthSensor(cfg.noise, near=frame.camera.near, far=frame.camera.far)
    depth = sensor.read(frame, noise_rng(cfg.seed, index)).depth
    paths = sample_paths(index, cfg.ranges())
    tinted = scene.randomized is not None and bool(scene.randomized.lights)
    return write_sample(root, frame, paths, depth, keep_clean_depth=cfg.keep_clean_depth, tinted_light=tinted,
                        appearance=preset.appearance, looks=[o.appearance for o in scene.objects])


def run_shard(root: str, cfg_dict: dict, indices: list[int]) -> int:
    """Render the samples of one shard that have no record yet; returns how many it rendered.

    Plain arguments (str, dict, list) so the same function runs in a spawned process or as a Ray task.
    """
    cfg, root_path = GenerateConfig.from_dict(cfg_dict), Path(root)
    ranges = cfg.ranges()
    done = 0
    for i in indices:
        if not (root_path / sample_paths(i, ranges).record).is_file():
            render_sample(root_path, cfg, i)
            done += 1
    return done


def _init_process_worker(parent_pid: int | None = None) -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")  # llvmpipe threads contend across workers
    exit_with_parent(parent_pid)  # a killed parent must not leave its workers running


def _run_processes(root: Path, cfg: GenerateConfig, shards, workers: int, progress) -> None:
    if workers == 1:
        for shard in shards:
            progress(len(shard), run_shard(str(root), cfg.as_dict(), list(shard)))
        return
    ctx = get_context("spawn")  # never fork after a GL context exists
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_process_worker,
                             initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(run_shard, str(root), cfg.as_dict(), list(s)): len(s) for s in shards}
        for fut in as_completed(futures):
            progress(futures[fut], fut.result())


def _run_ray(root: Path, cfg: GenerateConfig, shards, workers: int, address: str | None, progress) -> None:
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("the Ray backend needs Ray: pip install 'tablesim[ray]'") from exc
    started = not ray.is_initialized()
    if started:
        kwargs = {"address": address} if address else {"num_cpus": workers}
        ray.init(include_dashboard=False, log_to_driver=False, **kwargs)
    try:
        task = ray.remote(num_cpus=1, runtime_env={"env_vars": {"LP_NUM_THREADS": "1"}})(run_shard)
        pending = {task.remote(str(root), cfg.as_dict(), list(s)): len(s) for s in shards}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                progress(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------------------------- merge


def load_records(root: Path, cfg: GenerateConfig) -> list[dict]:
    ranges = cfg.ranges()
    records = []
    for i in range(cfg.num):
        path = root / sample_paths(i, ranges).record
        if not path.is_file():
            raise DatasetError(f"expected the record of sample {i} at {path}, found none (run with --resume)")
        records.append(read_json(path))
    return records


def merge(root: Path, cfg: GenerateConfig, records: list[dict], software: dict | None = None) -> dict:
    """Write the annotation files, the preview and the manifest from the records; return the manifest.
    ``software``: the stack recorded as ``"stack"`` (default: this process's ``tablesim.versions.stack()``)."""
    software = stack() if software is None else software

    preset = load_preset(cfg.preset, camera=dict(cfg.camera))
    catalog = preset.object_catalog()
    records = [record_in_file_frame(r, catalog) for r in records]  # files hold the model files' poses
    by_split: dict[str, list[dict]] = {name: [] for name in cfg.ranges()}
    for r in records:
        by_split[r["split"]].append(r)
    files: dict = {"bop_root": BOP_DIR if "bop" in cfg.formats else None, "coco": {}}
    for split, recs in by_split.items():
        if "coco" in cfg.formats and recs:
            path = f"{COCO_DIR}/{split}.json"
            info = {"description": f"tablesim {cfg.preset} {split}", "version": __version__, "seed": cfg.seed}
            coco.write_coco(root / path, coco.build_coco(recs, catalog, root, cfg.polygons, info))
            files["coco"][split] = path
        if "bop" in cfg.formats:
            for scene_id in sorted({r["scene_id"] for r in recs}):
                scene_recs = [r for r in recs if r["scene_id"] == scene_id]
                bop.write_scene(root / BOP_DIR, split, scene_id, scene_recs, coco.coco_categories(catalog),
                                bop.canonical_obj_ids(catalog))
            if recs:
                bop.write_targets(root / BOP_DIR, split, recs)
    if "bop" in cfg.formats:
        bop.write_models(root / BOP_DIR, catalog)
        preset = load_preset(cfg.preset, camera=dict(cfg.camera))
        jitter = preset.randomize.camera if preset.randomize is not None else None
        bop.write_camera(root / BOP_DIR, records[0], preset.intrinsics().K if jitter and jitter.focal else None)
    write_preview(root, records[:6])
    manifest = {
        "tablesim_version": __version__,
        "stack": software,
        "config": cfg.as_dict(),
        "seed": cfg.seed,
        "sensor_range": records[0]["depth_range"],
        "counts": summarize(records),
        "files": {**files, "preview": PREVIEW},
    }
    if preset.catalog is not None:
        manifest[CATALOG_KEY] = str(catalog.root)
    if preset.appearance != "hue":  # absent: hue (old manifests keep their bytes)
        manifest[APPEARANCE_KEY] = preset.appearance
    write_json(root / MANIFEST, manifest, indent=2)
    return manifest


def summarize(records: list[dict]) -> dict:
    """Samples per split, instances per class (all / visible), annotations, visibility histogram."""
    per_split = Counter(r["split"] for r in records)
    per_class = Counter(o["label"] for r in records for o in r["objects"])
    visible = Counter(o["label"] for r in records for o in r["objects"] if o["px_count_visib"] > 0)
    visib = [o["visib_fract"] for r in records for o in r["objects"]]
    hist, _ = np.histogram(visib, bins=VISIB_BINS)
    return {
        "samples": len(records),
        "per_split": dict(sorted(per_split.items())),
        "instances_per_class": dict(sorted(per_class.items())),
        "visible_instances_per_class": dict(sorted(visible.items())),
        "visib_fract_histogram": {
            f"{lo:.1f}-{min(hi, 1.0):.1f}": int(n) for lo, hi, n in zip(VISIB_BINS[:-1], VISIB_BINS[1:], hist)
        },
    }


def write_preview(root: Path, records: list[dict]) -> Path:
    """A grid of samples with their visible masks, labels and amodal outlines, read back from the files."""

    tiles = []
    for r in records:
        rgb = read_png(root / r["rgb"], "rgb")
        masks = [read_png(root / o["mask_visib"], "gray") > 0 for o in r["objects"]]
        outlines = [read_png(root / o["mask"], "gray") > 0 for o in r["objects"]]
        labels = [f"{o['instance_id']} {o['label']} {o['visib_fract']:.2f}" for o in r["objects"]]
        tiles.append(overlay_masks(rgb, masks, labels, outlines, title=f"#{r['index']} {r['split']}"))
    return write_png(root / PREVIEW, tile(tiles, columns=3))


# ---------------------------------------------------------------------------------------------- main


def _io_error(root: Path, exc: OSError) -> DatasetError:
    """The error of a failed write under ``root`` (read-only place, full disk, ...): what and how to go on."""
    why = "the disk is full" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else (exc.strerror or str(exc))
    return DatasetError(f"expected to write under {root}, found {why} ({exc.filename or root}); the samples already "
                        "finished are kept: free space or fix the permissions, then rerun the same command with "
                        "--resume")


def make_out(root: Path) -> None:
    """Create ``--out`` (with its parents) and check a file can be written there, before any work."""
    if root.exists() and not root.is_dir():
        raise ConfigError(f"expected --out to be a folder, found the file {root}")
    above = next((p for p in root.parents if p.exists()), None)
    if above is not None and not above.is_dir():
        raise ConfigError(f"expected --out {root} to lie in a folder, found it below the file {above}")
    try:
        root.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(root / ".tablesim-write-test", b"tablesim").unlink()
    except OSError as exc:
        raise _io_error(root, exc) from exc


def _check_stack(root: Path, software: dict, allow_other_versions: bool) -> None:
    """Refuse (or, allowed, warn) to resume a run whose recorded stack differs from ``software``."""
    path = root / STACK_FILE
    old = read_json(path) if path.is_file() else {}
    diff = differences(old, software) if old else ["the run recorded no versions (an older tablesim made it)"]
    if not diff:
        return
    what = (f"--resume under another software stack than the run in {root} (old -> new): {'; '.join(diff)}; the "
            "same seed gives the same bytes only on the same stack")
    if not allow_other_versions:
        raise ConfigError(f"{what}. Install the recorded versions, or pass --allow-other-versions to go on anyway")
    warnings.warn(f"{what}; going on (--allow-other-versions)", RuntimeWarning, stacklevel=3)


def _prepare(root: Path, cfg: GenerateConfig, resume: bool, software: dict, allow_other_versions: bool) -> bool:
    """Check ``root`` against the run asked for and record the config and stack of a new run; True when new."""
    config_path = root / CONFIG_FILE
    if config_path.is_file():
        if not resume:
            what = "a finished dataset" if (root / MANIFEST).is_file() else "an interrupted run"
            raise ConfigError(f"{root} already holds {what}; pass --resume to continue it or choose a new --out")
        old = read_json(config_path)
        if old != cfg.as_dict():
            diff = {k: (old.get(k), v) for k, v in cfg.as_dict().items() if old.get(k) != v}
            raise ConfigError(f"--resume with a different config than the run in {root}: {diff} (old, new)")
        _check_stack(root, software, allow_other_versions)
        return False
    if root.exists() and any(root.iterdir()):
        raise ConfigError(f"expected --out to be a new or empty folder, found {root} with other files")
    write_json(root / STACK_FILE, software, indent=2)
    write_json(config_path, cfg.as_dict(), indent=2)
    return True


def drop_damaged(root: Path, cfg: GenerateConfig) -> list[int]:
    """Remove the record of every sample whose files are missing or differ from the sizes and digests in its
    record (or whose record is unreadable), so that it is rendered again; returns those sample indices."""
    ranges, damaged = cfg.ranges(), []
    for i in range(cfg.num):
        path = root / sample_paths(i, ranges).record
        if not path.is_file():
            continue
        try:
            record = read_json(path)
        except DatasetError:
            record = None
        if not (isinstance(record, dict) and record.get("index") == i and sample_intact(root, record)):
            path.unlink()
            damaged.append(i)
    return damaged


def _undo_new_run(root: Path) -> None:
    """After a new run failed before any sample was done: remove what it wrote, leaving ``root`` empty."""
    if any((root / RECORDS_DIR).glob("0*.json")):
        return
    for name in (RECORDS_DIR, BOP_DIR, COCO_DIR):
        shutil.rmtree(root / name, ignore_errors=True)


def _render(root: Path, cfg: GenerateConfig, todo: list[range], workers: int, backend: str,
            ray_address: str | None, show_progress: bool) -> int:
    """Render the shards ``todo``; returns the number of samples rendered."""
    with _progress(cfg.num, sum(len(s) for s in todo), show_progress) as progress:
        if backend == "ray":
            _run_ray(root, cfg, todo, workers, ray_address, progress)
        else:
            _run_processes(root, cfg, todo, workers, progress)
    return progress.count


def generate(out: str | Path, cfg: GenerateConfig, workers: int = 1, backend: str = "process",
             ray_address: str | None = None, resume: bool = False, show_progress: bool = True,
             allow_other_versions: bool = False) -> dict:
    """Generate (or finish) the dataset ``cfg`` under ``out``; returns the manifest plus run statistics.

    ``allow_other_versions``: resume even when the recorded software stack differs (with a warning)."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; expected one of: {', '.join(BACKENDS)}")
    if workers < 1:
        raise ConfigError(f"expected --workers >= 1, found {workers}")

    _check_views(cfg, load_preset(cfg.preset, camera=dict(cfg.camera)))  # fail early on a bad preset or camera
    root = Path(out)
    make_out(root)
    software = stack()
    try:
        new = _prepare(root, cfg, resume, software, allow_other_versions)
        damaged = [] if new else drop_damaged(root, cfg)
    except OSError as exc:
        raise _io_error(root, exc) from exc
    ranges = cfg.ranges()
    todo = [s for s in cfg.shards() if not all((root / sample_paths(i, ranges).record).is_file() for i in s)]
    t0 = time.perf_counter()
    try:
        rendered = _render(root, cfg, todo, workers, backend, ray_address, show_progress)
        t_render = time.perf_counter() - t0
        manifest = merge(root, cfg, load_records(root, cfg), software)
    except OSError as exc:
        raise _io_error(root, exc) from exc
    except BaseException:
        if new:
            _undo_new_run(root)
        raise
    run = {"seconds": time.perf_counter() - t0, "render_seconds": t_render, "workers": workers,
           "backend": backend, "rendered_shards": len(todo), "rendered_samples": rendered, "damaged_samples": damaged}
    return {**manifest, "run": run}


class _progress:
    """tqdm bar over samples (samples/s and ETA), counting samples already done by an earlier run."""

    def __init__(self, total: int, todo: int, enabled: bool):
        self.total, self.todo, self.enabled, self.bar = total, todo, enabled, None
        self.count = 0  # samples rendered in this run

    def __enter__(self):
        if self.enabled:

            self.bar = tqdm(total=self.total, initial=self.total - self.todo, unit="sample", dynamic_ncols=True)
        return self

    def __call__(self, n: int, rendered: int | None = None) -> None:
        """``n`` samples of the bar handled, ``rendered`` of them rendered in this run (default: all)."""
        self.count += n if rendered is None else rendered
        if self.bar is not None:
            self.bar.update(n)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()


def format_summary(result: dict) -> str:
    """Closing summary: samples, instances per class, visibility histogram, time."""
    c, run = result["counts"], result.get("run", {})
    lines = [f"samples: {c['samples']} ({', '.join(f'{k} {v}' for k, v in c['per_split'].items())})"]
    lines.append("instances per class (visible / all):")
    for label, n in c["instances_per_class"].items():
        lines.append(f"  {label:10s} {c['visible_instances_per_class'].get(label, 0):6d} / {n}")
    lines.append("visible fraction: " + "  ".join(f"{k}: {v}" for k, v in c["visib_fract_histogram"].items()))
    if run:
        rate = run["rendered_samples"] / run["render_seconds"] if run["render_seconds"] > 0 else float("inf")
        lines.append(f"time: {run['seconds']:.1f} s ({run['rendered_samples']} sample(s) rendered in this run, "
                     f"{rate:.1f} samples/s, {run['workers']} {run['backend']} worker(s))")
        if run.get("damaged_samples"):
            lines.append(f"resume: rendered again {len(run['damaged_samples'])} sample(s) whose files were missing or "
                         f"damaged: {', '.join(map(str, run['damaged_samples']))}")
    return "\n".join(lines)
