"""Training loop of the learned segmenter (``tablesim train``).

Losses (Panoptic-DeepLab's, weights in :class:`TrainConfig`): semantic cross-entropy with small-instance
weights and hard-pixel mining (the ``ohem`` share of the worst pixels of the batch), an object-class cross-
entropy on the object pixels alone, centre heatmap MSE, offset L1 on instance pixels. AdamW with linear warm-
up and cosine decay per step (a function of the step alone, so a resumed run follows the same schedule). Every
epoch appends a row to ``<out stem>_losses.csv``, redraws ``<out stem>_losses.png`` and writes the checkpoint
``out`` (model, optimizer, epoch, configs, class names, history); ``resume=True`` continues from it. Seeded:
model init, shuffling (per epoch) and augmentation (per epoch and image) all come from ``seed``.

After the network's last epoch, :func:`calibrate_grouping` picks the grouping's NMS kernel, centre threshold and
vote radius on the validation split (stored in the model config, ``extra["calibration"]`` records the choice and
the grouping version, so resuming a checkpoint calibrated for an older grouping calibrates again), then the
second-stage instance classifier (:mod:`tablesim.learn.classify`) is fit on the training images' ground-truth
instances and the network's own imperfect instances there for ``classifier_epochs`` and stored in the same
checkpoint. ``init`` (``--init``) starts the network, and the classifier when the classes are the same, from
another checkpoint's weights (fine-tuning: thesis Table 4.6's transfer; the classifier keeps its input layout,
a legacy one without the context channel included); with ``epochs`` 0 that network and its grouping calibration
are kept as they are and a new classifier (today's inputs) is fit on it. Resuming a finished network whose
checkpoint lacks either step does just that step (a classifier fit for another number of epochs than asked for,
or before the grouping was calibrated again, or of another window or widths than ``classifier`` asks for, is fit
again).
"""

from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from tablesim.augment import AUGMENT_PRESETS
from tablesim.catalog import Catalog
from tablesim.dataset.files import dataset_catalog
from tablesim.errors import ConfigError
from tablesim.learn.checkpoint import build_classifier, load_checkpoint, save_checkpoint
from tablesim.learn.classify import SIZE_MODES, ClassifierConfig, train_classifier
from tablesim.learn.data import SegmentationDataset
from tablesim.learn.model import (
    GROUPING_VERSION,
    ModelConfig,
    PanopticNet,
    count_parameters,
    group_instances,
    image_heads,
)
from tablesim.metrics import match_detections

LOSS_KEYS = ("loss", "semantic", "class", "centre", "offset")


@dataclass
class TrainConfig:
    data: str | list[str]  # one dataset folder or several, used together
    out: str = "model.pt"
    epochs: int = 10
    augment: str = "flip"
    width: int = 320
    height: int = 240
    batch_size: int = 8
    lr: float = 3e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    seed: int = 0
    device: str = "auto"  # auto, cpu, cuda
    workers: int = 1
    threads: int = 0  # torch CPU threads; 0 = every core
    cache: bool = True
    train_split: str = "train"
    val_split: str | None = "val"
    limit: int | None = None  # use only the first N training images (low-data experiments)
    val_limit: int | None = None
    max_steps: int | None = None  # stop each epoch after this many steps (smoke tests)
    semantic_weight: float = 1.0
    class_weight: float = 1.0
    centre_weight: float = 200.0
    offset_weight: float = 0.02
    ohem: float = 0.2  # share of the hardest pixels the semantic loss averages over (1 = all)
    classifier_epochs: int = 12  # the second-stage instance classifier, fit after the network (0 = none)
    classifier: dict = field(default_factory=dict)  # overrides of its ClassifierConfig shape: crop, widths, sizes
    model: dict = field(default_factory=dict)  # overrides of ModelConfig fields
    init: str | None = None  # start from this checkpoint's weights (fine-tuning, e.g. the shipped segmenter)

    def __post_init__(self):
        if self.epochs < (0 if self.init else 1) or self.batch_size < 1:
            raise ConfigError(f"expected --epochs >= 1 (0 only with --init: keep that network and fit the classifier "
                              f"anew) and --batch-size >= 1, found {self.epochs}, {self.batch_size}")
        if self.epochs == 0 and not self.classifier_epochs:
            raise ConfigError("expected --classifier-epochs >= 1 with --epochs 0 (nothing would be trained), found 0")
        if self.augment not in AUGMENT_PRESETS:
            raise ConfigError(f"unknown augmentation preset {self.augment!r}; expected one of: "
                              f"{', '.join(AUGMENT_PRESETS)}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ConfigError(f"expected --device auto, cpu or cuda, found {self.device!r}")
        if self.classifier_epochs < 0:
            raise ConfigError(f"expected --classifier-epochs >= 0, found {self.classifier_epochs}")
        if not 0 < self.ohem <= 1:
            raise ConfigError(f"expected ohem in (0, 1], found {self.ohem}")
        classifier_shape(self.classifier)  # raises on a bad --classifier-crop / --classifier-widths

    def classifier_config(self, num_classes: int) -> ClassifierConfig:
        """The shape of a classifier fit from scratch by this run."""
        return ClassifierConfig(num_classes=num_classes, **classifier_shape(self.classifier))


def classifier_shape(overrides: dict) -> dict:
    """``overrides`` ({"crop": px, "widths": (c, ...), "sizes": "concat" | "branch"}, any may be missing) checked
    -> {"crop", "widths", "sizes"} (the defaults filled in); raises :class:`ConfigError` naming the bad value."""
    unknown = set(overrides) - {"crop", "widths", "sizes"}
    if unknown:
        raise ConfigError(f"expected classifier overrides crop, widths and sizes only, found {sorted(unknown)}")
    base = ClassifierConfig()
    sizes = str(overrides.get("sizes", base.sizes))
    if sizes not in SIZE_MODES:
        raise ConfigError(f"expected --classifier-sizes {' or '.join(SIZE_MODES)}, found {sizes!r}")
    widths = tuple(int(w) for w in overrides.get("widths", base.widths))
    crop = int(overrides.get("crop", base.crop))
    if not widths or min(widths) < 1:
        raise ConfigError(f"expected --classifier-widths of positive channel counts (e.g. 16,32,64), found {widths}")
    if crop < 2 ** len(widths):
        raise ConfigError(f"expected --classifier-crop >= {2 ** len(widths)} px for {len(widths)} pooling stages, "
                          f"found {crop}")
    return {"crop": crop, "widths": widths, "sizes": sizes}


def config_shape(config: ClassifierConfig) -> dict:
    """The {"crop", "widths", "sizes"} of a classifier of ``config``, as :func:`classifier_shape` gives them."""
    return {"crop": config.crop, "widths": tuple(config.widths), "sizes": config.sizes}


def same_shape(config: ClassifierConfig, shape: dict) -> bool:
    """Whether a classifier of ``config`` has the window, widths and size input of ``shape``."""
    return config_shape(config) == shape


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda was asked for, but torch finds no CUDA GPU here; use --device cpu")
    return torch.device(name)


def lr_at(step: int, total: int, cfg: TrainConfig) -> float:
    """Linear warm-up over ``warmup_steps``, then cosine decay to 1 % of ``lr`` at ``total`` steps."""
    warm = min(1.0, (step + 1) / max(1, cfg.warmup_steps))
    t = min(1.0, step / max(1, total))
    return cfg.lr * warm * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * t)))


def compute_losses(out: dict, batch: dict, cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """The weighted total and its three parts for one batch (tensors on the model's device)."""
    ce = F.cross_entropy(out["semantic"], batch["semantic"], reduction="none") * batch["semantic_weight"]
    ce = ce.flatten()
    if cfg.ohem < 1:
        ce = torch.topk(ce, max(1, int(cfg.ohem * ce.numel())), sorted=False).values
    semantic = ce.mean()
    # object class on the object pixels alone (background excluded), each pixel weighted as above: the class
    # signal is otherwise a small share of the semantic loss, and an untrained head says one class everywhere
    fg = batch["semantic"] > 0
    if cfg.class_weight > 0 and bool(fg.any()):
        logits = out["semantic"][:, 1:].permute(0, 2, 3, 1)[fg]  # (P, K)
        w = batch["semantic_weight"][fg]
        klass = (F.cross_entropy(logits, batch["semantic"][fg] - 1, reduction="none") * w).sum() / w.sum()
    else:
        klass = semantic.new_zeros(())
    centre = F.mse_loss(out["centre"], batch["centre"])
    w = batch["offset_weight"][:, None]
    offset = ((out["offset"] - batch["offset"]).abs() * w).sum() / (2 * w.sum()).clamp_min(1.0)
    total = (cfg.semantic_weight * semantic + cfg.class_weight * klass + cfg.centre_weight * centre
             + cfg.offset_weight * offset)
    return {"loss": total, "semantic": semantic, "class": klass, "centre": centre, "offset": offset}


def _to(batch: dict, device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def _worker_init(_):

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def _loader(ds: SegmentationDataset, cfg: TrainConfig, epoch: int, shuffle: bool, device) -> DataLoader:
    ds.set_epoch(epoch)
    gen = torch.Generator().manual_seed(cfg.seed * 100003 + epoch)
    return DataLoader(ds, batch_size=cfg.batch_size, shuffle=shuffle, generator=gen, num_workers=cfg.workers,
                      worker_init_fn=_worker_init if cfg.workers else None, drop_last=False,
                      pin_memory=device.type == "cuda")


@torch.no_grad()
def evaluate_loss(model, ds: SegmentationDataset, cfg: TrainConfig, device) -> dict[str, float]:
    """Mean losses over a split (no augmentation, eval-mode batch norm)."""
    model.eval()
    sums, n = dict.fromkeys(LOSS_KEYS, 0.0), 0
    for batch in _loader(ds, cfg, 0, False, device):
        batch = _to(batch, device)
        losses = compute_losses(model(batch["input"]), batch, cfg)
        b = batch["input"].shape[0]
        for k in LOSS_KEYS:
            sums[k] += float(losses[k]) * b
        n += b
    return {k: v / max(1, n) for k, v in sums.items()}


def log_paths(out) -> tuple[Path, Path]:
    out = Path(out)
    return out.with_name(out.stem + "_losses.csv"), out.with_name(out.stem + "_losses.png")


CSV_FIELDS = ("epoch", *(f"train_{k}" for k in LOSS_KEYS), *(f"val_{k}" for k in LOSS_KEYS), "lr", "seconds",
              "samples_per_s")


def write_csv(path: Path, history: list[dict]) -> None:
    write_rows(path, history, CSV_FIELDS)


def write_rows(path: Path, history: list[dict], fields) -> None:
    """Per-epoch rows to a CSV file, atomically (missing values left empty)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for row in history:
            w.writerow({k: row.get(k, "") for k in fields})
    os.replace(tmp, path)


def plot_losses(path: Path, history: list[dict]) -> None:
    """Train and validation loss per epoch (total and parts), as in the thesis' loss plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [r["epoch"] for r in history]
    fig, axes = plt.subplots(1, len(LOSS_KEYS), figsize=(4 * len(LOSS_KEYS), 3.6))
    for ax, k in zip(axes, LOSS_KEYS):
        ax.plot(epochs, [r[f"train_{k}"] for r in history], "o-", label="train")
        val = [r.get(f"val_{k}") for r in history]
        if all(v not in (None, "") for v in val):
            ax.plot(epochs, val, "s--", label="val")
        ax.set_title({"loss": "total loss"}.get(k, f"{k} loss"))
        ax.set_xlabel("epoch")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


GROUPING_GRID = {"nms_kernel": (5, 9, 13, 17), "centre_threshold": (0.1, 0.2)}
VOTE_RADII = (12.0, 16.0, 20.0, 24.0)  # network px: the vote radii tried after the grid (0 = off, the grid's own)
MIN_GT_PIXELS = 12  # ground-truth instances smaller than this (network resolution) are not counted


@torch.no_grad()
def calibrate_grouping(model: PanopticNet, ds: SegmentationDataset, device, limit: int = 100) -> dict:
    """Choose the grouping's NMS kernel and centre threshold on a validation split: the pair of
    ``GROUPING_GRID`` with the best F1 of class-agnostic IoU >= 0.5 matches (``2 m / (ground truth +
    detections)``: a split object costs a miss and a false positive, two merged objects a miss), on the first
    ``limit`` images at the network resolution; then, with that pair, the ``vote_radius`` of ``VOTE_RADII`` with
    the best F1 among those that find more objects at no lower F1, or as many at a higher F1, than without (else
    none: 0). Sets them in ``model.config`` and returns {"nms_kernel", "centre_threshold", "vote_radius", "f1",
    "detection_rate", "images", "grid": [rows]}."""

    model.eval()
    frames = []
    for k in range(min(limit, len(ds))):
        rgb, depth, inst, classes = ds.load(k)
        gts = [m for m in (inst == j + 1 for j in range(len(classes))) if m.sum() >= MIN_GT_PIXELS]
        frames.append((*image_heads(model, rgb, depth, device, ds.intrinsics(k)), depth, gts))
    rows = [_grouping_scores(frames, replace(model.config, nms_kernel=kernel, centre_threshold=thr, vote_radius=0.0))
            for kernel in GROUPING_GRID["nms_kernel"] for thr in GROUPING_GRID["centre_threshold"]]
    best = max(rows, key=lambda r: (round(r["f1"], 6), r["detection_rate"]))
    pair = {k: best[k] for k in ("nms_kernel", "centre_threshold")}
    voted = [_grouping_scores(frames, replace(model.config, **pair, vote_radius=r)) for r in VOTE_RADII]
    better = [r for r in voted if r["detection_rate"] >= best["detection_rate"] and r["f1"] >= best["f1"]
              and (r["detection_rate"], r["f1"]) != (best["detection_rate"], best["f1"])]
    if better:
        best = max(better, key=lambda r: (round(r["f1"], 6), r["detection_rate"]))
    model.config.nms_kernel, model.config.centre_threshold = best["nms_kernel"], best["centre_threshold"]
    model.config.vote_radius = best["vote_radius"]
    return {**best, "images": len(frames), "grid": rows + voted}


def _grouping_scores(frames, config: ModelConfig) -> dict:
    """Class-agnostic IoU >= 0.5 matching of ``group_instances`` under ``config`` over cached heads
    ``frames`` [(sem, centre, offset, depth, ground-truth masks)] -> the grouping's row of the calibration."""
    n_gt = n_det = n_match = 0
    for sem, centre, offset, depth, gts in frames:
        found = group_instances(sem, centre, offset, config, depth=depth)
        m = match_detections(gts, [0] * len(gts), [f.mask for f in found], [0] * len(found), [f.score for f in found])
        n_gt, n_det, n_match = n_gt + len(gts), n_det + len(found), n_match + m.n_matched
    return {"nms_kernel": config.nms_kernel, "centre_threshold": config.centre_threshold,
            "vote_radius": config.vote_radius, "f1": 2 * n_match / max(1, n_gt + n_det),
            "detection_rate": n_match / max(1, n_gt), "detections": n_det, "ground_truth": n_gt}


def training_catalog(data) -> Catalog:
    """The object catalog of one dataset folder or several (``TrainConfig.data``); several must share one
    (a ConfigError naming the two that differ)."""
    roots = [data] if isinstance(data, (str, Path)) else list(data)
    catalogs = [dataset_catalog(r) for r in roots]
    for root, cat in zip(roots[1:], catalogs[1:]):
        if cat.root != catalogs[0].root:
            raise ConfigError(f"expected the training datasets to share one object catalog, found {roots[0]} made "
                              f"with {catalogs[0].root} and {root} with {cat.root}")
    return catalogs[0]


def init_config(init: dict, cfg: TrainConfig, num_classes: int) -> ModelConfig:
    """The network config of a run started from checkpoint ``init`` (``--init``): its architecture and input
    resolution, this run's class count; its grouping calibration is dropped (this run calibrates its own), unless
    the run trains the network for no epoch (``--epochs 0``: that network as it is, a new classifier on it)."""
    base = ModelConfig.from_dict(init["model_config"])
    if (base.width, base.height) != (cfg.width, cfg.height):
        raise ConfigError(f"--init {cfg.init}: expected a checkpoint trained at the run's --resolution "
                          f"{cfg.width}x{cfg.height}, found one trained at {base.width}x{base.height}")
    extra = {k: v for k, v in base.extra.items() if k != "calibration" or cfg.epochs == 0}
    return replace(base, num_classes=num_classes, **cfg.model, extra={**extra, "init": str(cfg.init)})


def init_weights(model: PanopticNet, init: dict, names: list[str], path) -> str:
    """Copy checkpoint ``init``'s weights into ``model``: all of them when its classes are ``names`` (in
    order), else every tensor whose shape fits (the class-sized output layers start afresh). Returns a log line."""
    state = model.state_dict()
    same = list(init["class_names"]) == list(names)
    taken = {k: v for k, v in init["model"].items() if k in state and state[k].shape == v.shape}
    if same and len(taken) != len(state):
        raise ConfigError(f"--init {path}: expected weights that fit the network, found "
                          f"{len(state) - len(taken)} of {len(state)} tensors missing or of another shape")
    model.load_state_dict({**state, **taken})
    fresh = sorted(set(state) - set(taken))
    how = "its classes are this dataset's" if same else (
        f"its classes ({', '.join(init['class_names'])}) are not this dataset's: {len(fresh)} class-sized "
        f"tensors start afresh ({', '.join(fresh)})")
    return f"initialised {len(taken)} of {len(state)} tensors from {path} ({how})"


def init_classifier(init: dict | None, names: list[str], path, fresh: bool = False, shape: dict | None = None):
    """The instance classifier of the loaded checkpoint ``init`` (``--init`` ``path``) to fine-tune, as it is
    (its input layout kept, a legacy one included), when it has one for the classes ``names`` (and, given a
    ``shape`` asked for, of that window and widths); else, or with ``fresh`` (``--epochs 0``: a new classifier
    on that network, today's inputs), None: a fresh one is fit."""
    if init is None or fresh or list(init["class_names"]) != list(names):
        return None
    start = build_classifier(init, path)
    return None if start is not None and shape is not None and not same_shape(start.config, shape) else start


def train(cfg: TrainConfig, resume: bool = False, log=print, refit_classifier: bool = False) -> dict:
    """Train (or continue) a segmenter; returns {"out", "epoch", "history", "params", ...}. ``refit_classifier``
    (with ``resume``): fit the classifier again even when the run's one is finished."""

    out = Path(cfg.out)
    ckpt = None
    if refit_classifier and not (resume and cfg.classifier_epochs):
        raise ConfigError("expected --refit-classifier with --resume and --classifier-epochs >= 1 (a new run fits "
                          f"its classifier anyway), found resume={resume}, --classifier-epochs {cfg.classifier_epochs}")
    if out.exists() and not resume:
        raise ConfigError(f"{out} exists; pass --resume to continue that run, or choose another --out")
    if resume and out.exists():
        ckpt = load_checkpoint(out)
        if cfg.classifier and "classifier_config" in ckpt:  # what is not asked for again stays as the run had it
            had = config_shape(ClassifierConfig.from_dict(ckpt["classifier_config"]))
            cfg = replace(cfg, classifier={**had, **cfg.classifier})
    elif resume:
        log(f"no checkpoint at {out} yet: starting a new run")

    device = resolve_device(cfg.device)
    if device.type == "cpu":
        torch.set_num_threads(cfg.threads or os.cpu_count() or 1)
    torch.manual_seed(cfg.seed)
    catalog = training_catalog(cfg.data)  # the classes the datasets were made with (their manifests' catalog)
    names, ids = list(catalog.names), list(catalog.category_ids)

    model_cfg = ModelConfig(**{"num_classes": len(names), "width": cfg.width, "height": cfg.height, **cfg.model})
    if ckpt is not None:
        model_cfg = ModelConfig.from_dict(ckpt["model_config"])
        if (model_cfg.width, model_cfg.height) != (cfg.width, cfg.height):
            raise ConfigError(f"{out} was trained at {model_cfg.width}x{model_cfg.height}, not at "
                              f"{cfg.width}x{cfg.height}; resume with the same --resolution")
    init = load_checkpoint(cfg.init, check_classes=False) if cfg.init else None  # read once: network, classifier
    if ckpt is None and init is not None:
        model_cfg = init_config(init, cfg, len(names))
    model = PanopticNet(model_cfg).to(device)
    if ckpt is None and init is not None:
        log(init_weights(model, init, names, cfg.init))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start_epoch, step, history = 0, 0, []
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        if "optimizer" in ckpt:
            opt.load_state_dict(ckpt["optimizer"])
        start_epoch, step, history = int(ckpt["epoch"]), int(ckpt.get("step", 0)), list(ckpt.get("history", []))
        log(f"resuming {out} after epoch {start_epoch} (step {step})")

    res = (model_cfg.width, model_cfg.height)
    train_ds = SegmentationDataset(cfg.data, cfg.train_split, res, cfg.augment, cfg.seed, names,
                                   model_cfg.centre_sigma, cfg.limit, cfg.cache, zoom=model_cfg)
    val_ds = None
    if cfg.val_split and any(cfg.val_split in r.splits for r in train_ds.readers):
        val_ds = SegmentationDataset(cfg.data, cfg.val_split, res, "none", cfg.seed, names, model_cfg.centre_sigma,
                                     cfg.val_limit, cfg.cache, zoom=model_cfg)
    t0 = time.perf_counter()
    train_ds.preload()
    if val_ds is not None:
        val_ds.preload()
    if cfg.cache:
        log(f"loaded {len(train_ds)} train and {len(val_ds) if val_ds else 0} val images "
            f"in {time.perf_counter() - t0:.1f} s")
    steps_per_epoch = math.ceil(len(train_ds) / cfg.batch_size)
    if cfg.max_steps:
        steps_per_epoch = min(steps_per_epoch, cfg.max_steps)
    total = steps_per_epoch * cfg.epochs
    csv_path, png_path = log_paths(out)
    log(f"training {count_parameters(model):,} parameters on {device} ({torch.get_num_threads()} threads): "
        f"{len(train_ds)} images, {steps_per_epoch} steps x {cfg.epochs} epochs, augment {cfg.augment}")
    step_losses: list[dict] = []
    for epoch in range(start_epoch, cfg.epochs):
        model.train()
        sums, n, t_epoch = dict.fromkeys(LOSS_KEYS, 0.0), 0, time.perf_counter()
        for i, batch in enumerate(_loader(train_ds, cfg, epoch, True, device)):
            if i >= steps_per_epoch:
                break
            for g in opt.param_groups:
                g["lr"] = lr_at(step, total, cfg)
            batch = _to(batch, device)
            losses = compute_losses(model(batch["input"]), batch, cfg)
            opt.zero_grad(set_to_none=True)
            losses["loss"].backward()
            opt.step()
            step += 1
            b = batch["input"].shape[0]
            vals = {k: float(losses[k].detach()) for k in LOSS_KEYS}
            step_losses.append(vals)
            for k in LOSS_KEYS:
                sums[k] += vals[k] * b
            n += b
        seconds = time.perf_counter() - t_epoch
        row = {"epoch": epoch + 1, **{f"train_{k}": sums[k] / max(1, n) for k in LOSS_KEYS},
               "lr": opt.param_groups[0]["lr"], "seconds": round(seconds, 2),
               "samples_per_s": round(n / max(seconds, 1e-9), 2)}
        if val_ds is not None:
            row.update({f"val_{k}": v for k, v in evaluate_loss(model, val_ds, cfg, device).items()})
        history.append(row)
        save_checkpoint(out, model, names, ids, epoch + 1, step, opt, train_config=asdict(cfg), history=history)
        write_csv(csv_path, history)
        plot_losses(png_path, history)
        val_txt = f", val {row['val_loss']:.4f}" if val_ds is not None else ""
        log(f"epoch {epoch + 1}/{cfg.epochs}: train {row['train_loss']:.4f}{val_txt} "
            f"({seconds:.0f} s, {row['samples_per_s']:.1f} samples/s)")
    classifier_history = []
    ran = start_epoch < cfg.epochs  # the network changed: an earlier classifier no longer applies

    def save(classifier, classifier_history) -> None:  # the finished network, with this classifier (or none)
        save_checkpoint(out, model, names, ids, max(start_epoch, cfg.epochs), step, opt, train_config=asdict(cfg),
                        history=history, classifier=classifier, classifier_history=classifier_history)

    calibrated = model.config.extra.get("calibration", {}).get("grouping")
    regrouped = val_ds is not None and calibrated != GROUPING_VERSION  # the classifier learns from its masks
    if val_ds is not None and (ran or regrouped):
        cal = calibrate_grouping(model, val_ds, device)
        record = {**{k: v for k, v in cal.items() if k != "grid"}, "grouping": GROUPING_VERSION}
        model.config.extra = {**model.config.extra, "calibration": record}
        log(f"grouping calibrated on {cal['images']} {cfg.val_split} images: NMS kernel {cal['nms_kernel']}, centre "
            f"threshold {cal['centre_threshold']}, vote radius {cal['vote_radius']:g} (F1 {cal['f1']:.3f}, "
            f"detection rate {cal['detection_rate']:.3f})")
        # an earlier classifier still fits an unchanged network, unless it is to be fit again on the new grouping
        refit = regrouped and cfg.classifier_epochs
        kept = build_classifier(ckpt, out) if ckpt is not None and not ran and not refit else None
        save(kept, ckpt.get("classifier_history") if kept is not None else None)
    fitted = len(ckpt.get("classifier_history", [])) if ckpt is not None and "classifier" in ckpt else None
    shape = classifier_shape(cfg.classifier) if cfg.classifier else None  # asked for: a classifier of another is fit
    reshaped = (shape is not None and fitted is not None
                and not same_shape(ClassifierConfig.from_dict(ckpt["classifier_config"]), shape))
    if cfg.classifier_epochs and (ran or regrouped or refit_classifier or reshaped or fitted != cfg.classifier_epochs):
        start = init_classifier(init, names, cfg.init, fresh=cfg.epochs == 0, shape=shape)
        classifier, classifier_history = train_classifier(train_ds, val_ds, len(names), cfg.classifier_epochs,
                                                          cfg.seed, device, net=model, log=log, start=start,
                                                          config=cfg.classifier_config(len(names)))
        write_rows(out.with_name(out.stem + "_classifier.csv"), classifier_history,
                   ("epoch", "train_loss", "train_acc", "val_acc", "instances", "network_instances", "seconds"))
        save(classifier, classifier_history)
    elif ckpt is not None and not ran:
        classifier_history = list(ckpt.get("classifier_history", []))
    return {"out": str(out), "epoch": max(start_epoch, cfg.epochs), "step": step, "history": history,
            "step_losses": step_losses, "params": count_parameters(model), "csv": str(csv_path), "png": str(png_path),
            "classifier_history": classifier_history}
