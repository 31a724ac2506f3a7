"""Checkpoint files of the learned segmenter.

A checkpoint is a ``torch.save`` dict of plain data (loaded with ``weights_only=True``)::

    {"format": "tablesim-segmenter", "version": 1, "model": state_dict, "model_config": {...},
     "class_names": [...], "category_ids": [...], "epoch": completed epochs, "step": optimizer steps,
     "train_config": {...}, "history": [per-epoch loss rows], "optimizer": state_dict (absent once exported),
     "classifier": state_dict, "classifier_config": {...}, "classifier_history": [...]}  # the second stage

The second stage (:mod:`tablesim.learn.classify`) is optional: a checkpoint without it classifies instances by
the panoptic network's per-pixel class votes.

Errors: a missing or unreadable file, or one that is not a tablesim checkpoint, raises :class:`AssetError`; a
checkpoint whose classes differ from the catalog's raises :class:`ConfigError`. Both say what was expected.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import torch

from tablesim.catalog import load_catalog
from tablesim.errors import AssetError, ConfigError
from tablesim.learn.model import ModelConfig, PanopticNet

FORMAT = "tablesim-segmenter"
VERSION = 1
REQUIRED = ("model", "model_config", "class_names", "category_ids", "epoch")


def save_checkpoint(path, model: torch.nn.Module, class_names, category_ids, epoch: int, step: int = 0,
                    optimizer: torch.optim.Optimizer | None = None, train_config: dict | None = None,
                    history: list | None = None, classifier: torch.nn.Module | None = None,
                    classifier_history: list | None = None) -> Path:
    """Write a checkpoint atomically (a crash mid-write leaves the previous file intact)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    data = {
        "format": FORMAT, "version": VERSION, "model": state, "model_config": model.config.as_dict(),
        "class_names": list(class_names), "category_ids": [int(c) for c in category_ids],
        "epoch": int(epoch), "step": int(step), "train_config": dict(train_config or {}),
        "history": list(history or []),
    }
    if optimizer is not None:
        data["optimizer"] = optimizer.state_dict()
    if classifier is not None:
        data["classifier"] = {k: v.detach().cpu() for k, v in classifier.state_dict().items()}
        data["classifier_config"] = classifier.config.as_dict()
        data["classifier_history"] = list(classifier_history or [])
    tmp = path.with_name(path.name + ".tmp")
    torch.save(data, tmp)
    os.replace(tmp, path)
    return path


def _load_reason(exc: Exception) -> str:
    """torch's reason for refusing a file, without its advice to load with ``weights_only=False`` (tablesim never
    loads pickles: a checkpoint is plain data)."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
    if "weights_only" in text:
        found = re.search(r"Unsupported global: GLOBAL (\S+)", text)
        return (f"it needs the Python object {found.group(1)}, not plain data" if found
                else "it holds Python objects, not plain data")
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return (lines[0] if lines else "no reason given")[:200]


def load_checkpoint(path, map_location="cpu", catalog=None, check_classes: bool = True) -> dict:
    """Read and validate a checkpoint; with ``check_classes`` its classes must equal the catalog's."""
    path = Path(path)
    if not path.is_file():
        raise AssetError(f"expected a segmenter checkpoint at {path}, found no file")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many kinds (pickle, zip, EOF, runtime) for a broken file
        raise AssetError(f"{path}: expected a tablesim segmenter checkpoint (torch.save file of plain data), found "
                         f"an unreadable or corrupt file ({type(exc).__name__}: {_load_reason(exc)})") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else None
        raise AssetError(f"{path}: expected a tablesim segmenter checkpoint (format {FORMAT!r}), found "
                         f"{type(data).__name__} with format {found!r}")
    if data.get("version") != VERSION:
        raise AssetError(f"{path}: expected checkpoint version {VERSION}, found {data.get('version')!r}")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise AssetError(f"{path}: checkpoint is missing {missing}")
    if check_classes:
        if catalog is None:

            catalog = load_catalog()
        want = (list(catalog.names), [int(c) for c in catalog.category_ids])
        have = (list(data["class_names"]), [int(c) for c in data["category_ids"]])
        if want != have:
            raise ConfigError(f"{path}: the checkpoint was trained for classes {have[0]} (ids {have[1]}), but the "
                              f"catalog has {want[0]} (ids {want[1]}); retrain it with tablesim train")
    return data


def build_model(data: dict, path="checkpoint") -> PanopticNet:
    """The network of a loaded checkpoint, weights in place, in eval mode."""
    try:
        config = ModelConfig.from_dict(data["model_config"])
        model = PanopticNet(config)
        model.load_state_dict(data["model"])
    except (TypeError, KeyError, RuntimeError, ConfigError) as exc:
        raise AssetError(f"{path}: the checkpoint's weights do not fit its model config ({exc})") from exc
    if config.num_classes != len(data["class_names"]):
        raise AssetError(f"{path}: model has {config.num_classes} classes but the checkpoint names "
                         f"{len(data['class_names'])}")
    return model.eval()


def build_classifier(data: dict, path="checkpoint"):
    """The second-stage :class:`tablesim.learn.classify.InstanceClassifier` of a loaded checkpoint (eval mode),
    or None when the checkpoint has none."""
    from tablesim.learn.classify import ClassifierConfig, InstanceClassifier

    if "classifier" not in data:
        return None
    try:
        model = InstanceClassifier(ClassifierConfig.from_dict(data["classifier_config"]))
        model.load_state_dict(data["classifier"])
    except (TypeError, KeyError, RuntimeError, ValueError) as exc:
        raise AssetError(f"{path}: the checkpoint's classifier weights do not fit its config ({exc})") from exc
    if model.config.num_classes != len(data["class_names"]):
        raise AssetError(f"{path}: classifier has {model.config.num_classes} classes but the checkpoint names "
                         f"{len(data['class_names'])}")
    return model.eval()


def export_checkpoint(src, dst) -> Path:
    """Copy a training checkpoint without the optimizer state (the file to ship: about a third of the size)."""
    data = load_checkpoint(src, check_classes=False)
    model = build_model(data, src)
    return save_checkpoint(dst, model, data["class_names"], data["category_ids"], data["epoch"], data.get("step", 0),
                           train_config=data.get("train_config"), history=data.get("history"),
                           classifier=build_classifier(data, src), classifier_history=data.get("classifier_history"))
