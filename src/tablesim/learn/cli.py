"""``tablesim train`` wiring, free of torch imports (so building the CLI parser stays fast).

tablesim train --data data/seg_train --epochs 10 --augment flip --resolution 320x240 --out model.pt
"""

from __future__ import annotations

import argparse

from tablesim.errors import ConfigError


def add_train_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--data", required=True, nargs="+",
                   help="one or more datasets written by tablesim generate (with BOP files), used together")
    p.add_argument("--out", required=True, help="checkpoint path; <stem>_losses.csv and .png are written beside it")
    p.add_argument("--epochs", type=int, default=10,
                   help="network epochs (0 with --init: keep that network, fit a new classifier on it)")
    p.add_argument("--augment", default="flip", help="none, flip, medium, heavy (default: flip)")
    p.add_argument("--resolution", default="320x240", help="network input WIDTHxHEIGHT (default: 320x240)")
    p.add_argument("--device", default="auto", help="auto (GPU when there), cpu or cuda")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="data loader processes (0: load in the main process)")
    p.add_argument("--limit", type=int, default=None, help="train on the first N images only (low-data runs)")
    p.add_argument("--no-cache", action="store_true", help="decode images every epoch instead of keeping them")
    p.add_argument("--classifier-epochs", type=int, default=12,
                   help="epochs of the second-stage instance classifier, fit after the network (0: none)")
    p.add_argument("--classifier-crop", type=int, default=None, metavar="PX",
                   help="the classifier's square window in px (default 32; a finished run's classifier of another "
                        "window is fit again on --resume)")
    p.add_argument("--classifier-widths", default=None, metavar="C,C,...",
                   help="the classifier's channels per conv stage, one 2x pooling each (default 16,32,64)")
    p.add_argument("--classifier-sizes", choices=("concat", "branch"), default=None,
                   help="how the classifier reads the instance's metric sizes: joined to the window features "
                        "(concat, the default) or normalised through their own layers and logits (branch)")
    p.add_argument("--resume", action="store_true", help="continue the run saved in --out")
    p.add_argument("--refit-classifier", action="store_true",
                   help="with --resume: fit the classifier of the finished run again (as it would be fit after the "
                        "network's last epoch, from --init's classifier when it has one)")
    p.add_argument("--init", default=None, metavar="CHECKPOINT",
                   help="start from this checkpoint's weights (fine-tune, e.g. assets/models/segmenter.pt; "
                        "class-sized layers start afresh when its classes differ); same --resolution")
    p.add_argument("--zoom", action="store_true",
                   help="a zoom network: trained on windows at random scales (0.25-1.1 network px per frame px); "
                        "it segments in two passes, the whole frame coarsely, then the objects' window at up to 1:1")
    return p


def parse_widths(text: str) -> tuple[int, ...]:
    """``"16,32,64"`` -> (16, 32, 64); raises :class:`tablesim.errors.ConfigError` naming what it found."""
    try:
        return tuple(int(w) for w in text.split(","))
    except ValueError:
        raise ConfigError(f"expected --classifier-widths as comma-separated integers (e.g. 16,32,64), "
                          f"found {text!r}") from None


def main_train(args: argparse.Namespace) -> int:
    """Entry of ``tablesim train``: returns the exit status."""
    from tablesim.learn.model import parse_resolution
    from tablesim.learn.train import TrainConfig, train

    width, height = parse_resolution(args.resolution)
    shape = {} if args.classifier_crop is None else {"crop": args.classifier_crop}
    if args.classifier_widths is not None:
        shape["widths"] = parse_widths(args.classifier_widths)
    if args.classifier_sizes is not None:
        shape["sizes"] = args.classifier_sizes
    cfg = TrainConfig(data=args.data, out=args.out, epochs=args.epochs, augment=args.augment, width=width,
                      height=height, batch_size=args.batch_size, lr=args.lr, seed=args.seed, device=args.device,
                      workers=args.workers, limit=args.limit, cache=not args.no_cache,
                      classifier_epochs=args.classifier_epochs, classifier=shape, init=args.init,
                      model={"zoom": True} if args.zoom else {})
    result = train(cfg, resume=args.resume, refit_classifier=args.refit_classifier)
    print(f"wrote {result['out']} (epoch {result['epoch']}), {result['csv']}, {result['png']}")
    return 0
