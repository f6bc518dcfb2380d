"""``occgrasp train`` and ``occgrasp eval-cornell``: the FCGN grasp network."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from station.cli import seed_int

_BACKBONES = ("small", "resnet18", "resnet50")


def _data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, action="append",
                   help="Cornell-layout dataset folder, or DIR@IDS (e.g. DIR@100-154) for "
                        "those image ids (DIR@objects=a,b / DIR@except=a,b: by object); "
                        "repeat to combine datasets; 'real' = the fixed real validation set "
                        "(cornell_samples + cornell_folder01@155-169)")
    p.add_argument("--split", choices=("image", "object"), default="image",
                   help="image-wise or object-wise cross-validation (default image)")
    p.add_argument("--fold", type=int, default=0, help="fold index 0..folds-1 (default 0)")
    p.add_argument("--folds", type=int, default=5, help="number of folds (default 5)")
    p.add_argument("--all", action="store_true", help="use every image (no split)")
    p.add_argument("--seed", type=seed_int, default=None,
                   help="split (and training) seed; default 0, for eval-cornell the seed the "
                        "weights were trained with, so the fold matches")
    p.add_argument("--rgb-only", action="store_true",
                   help="ignore depth (RGB input); eval-cornell refuses images without "
                        "depth unless given")
    p.add_argument("--threads", type=int, default=2,
                   help="torch CPU threads (default 2; 1 is faster on an oversubscribed CPU)")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train`` and ``eval-cornell`` verbs."""
    p = subparsers.add_parser(
        "train", help="train the FCGN grasp detector on Cornell-layout data",
        description="Train on the training part of a fold (seeded; tqdm progress with loss; "
                    "checkpoints every --checkpoint-every steps; --resume continues).")
    _data_args(p)
    p.add_argument("--backbone", choices=_BACKBONES, default=None,
                   help="network backbone (default: the --init/--resume weights' backbone, "
                        "else small); one that differs from theirs is refused")
    p.add_argument("--epochs", type=float, default=30, help="passes over the training images")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--checkpoint-every", type=int, default=200, help="steps (default 200)")
    p.add_argument("--out", required=True, help="checkpoint / weights file to write")
    p.add_argument("--resume", action="store_true", help="continue from --out")
    p.add_argument("--init", default=None, help="fine-tune from this weights file")
    p.add_argument("--source-weights", default=None,
                   help="comma-separated draw weight per --data source (default equal)")
    p.add_argument("--val", action="append", default=[],
                   help="validation DIR[@IDS] (repeatable; 'real' = the fixed real set): each "
                        "scored every --val-every steps; the best mean top-1 of the sets "
                        "goes to OUT.best.pt")
    p.add_argument("--val-every", type=int, default=200, help="steps (default 200)")
    p.add_argument("--minutes", type=float, default=None,
                   help="time box: checkpoint and stop after this many minutes")
    p.set_defaults(func=run_train)

    e = subparsers.add_parser(
        "eval-cornell", help="Cornell rectangle metric (top-1/top-k) of trained weights",
        description="Evaluate on the test part of a fold (or --all): prints a table, writes "
                    "JSON {split, images, top1, topk}; --show N draws the best grasps.")
    _data_args(e)
    e.add_argument("--weights", required=True, help="weights file from `occgrasp train`")
    e.add_argument("--json", default=None, help="JSON result file to write")
    e.add_argument("--show", type=int, default=0, help="draw the first N images")
    e.add_argument("--show-dir", default=None, help="folder for --show (default: beside JSON)")
    e.set_defaults(func=run_eval)


def _source_weights(text: str | None, n: int) -> list[float] | None:
    from core.errors import InputError

    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--source-weights: expected numbers, got {text!r}") from None
    if len(values) != n or min(values) < 0 or sum(values) <= 0:
        raise InputError(f"--source-weights: give {n} non-negative weights, got {text!r}")
    return values


def data_dirs(specs: list[str], flag: str = "--data") -> list[tuple[str, str]]:
    """``(flag, folder)`` of each ``DIR[@IDS]`` spec ('real': the real validation set's
    folders), for ``refuse_overwriting_inputs``."""
    from perception.network.sources import REAL_VALIDATION

    out = []
    for spec in specs:
        for s in REAL_VALIDATION if spec == "real" else [spec]:
            out.append((flag, str(s).split("@")[0]))
    return out


def run_train(args: argparse.Namespace) -> int:
    """Train; exit 0 when weights were written."""
    import torch

    from core.atomic_io import check_output_file, refuse_overwriting_inputs
    from core.errors import InputError
    from perception.network.sources import REAL_VALIDATION
    from perception.training import best_path, check_settings, train

    out = Path(args.out)
    refuse_overwriting_inputs([("--out", out), ("--out's best weights", best_path(out))],
                              [("--init", args.init)],
                              data_dirs(args.data) + data_dirs(args.val, "--val"))
    check_output_file(args.out)  # before training, not at the first checkpoint
    check_settings(args.epochs, args.batch_size, args.lr, args.checkpoint_every,
                   args.val_every, args.minutes, args.folds, args.fold, args.all)
    if args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    weights = _source_weights(args.source_weights, len(args.data))
    val = [v for spec in args.val for v in (REAL_VALIDATION if spec == "real" else [spec])]
    summary = train(args.data, args.out, args.split, args.fold, args.backbone, args.epochs,
                    args.batch_size, args.lr, args.seed or 0, args.resume, args.rgb_only,
                    args.folds, args.all, args.checkpoint_every, init=args.init,
                    source_weights=weights, val=val,
                    val_every=args.val_every if val else 0, minutes=args.minutes)
    print(json.dumps(summary))
    return 0


def run_eval(args: argparse.Namespace) -> int:
    """Evaluate; exit 0 after printing/writing the result."""
    import torch

    from core.atomic_io import (
        atomic_write_json,
        check_output_file,
        refuse_overwriting_inputs,
    )
    from core.errors import InputError
    from perception.evaluation import evaluate_dataset, format_table
    from perception.network.grasp_net import GraspNet
    from perception.network.sources import REAL_VALIDATION
    from perception.training import check_fold

    show_dir = args.show_dir or (Path(args.json).parent / "show" if args.json else Path("show"))
    refuse_overwriting_inputs([("--json", args.json),
                               ("--show-dir", show_dir if args.show else None)],
                              [("--weights", args.weights)], data_dirs(args.data))
    if args.json:
        check_output_file(args.json)
    if not args.all:
        check_fold(args.fold, args.folds)
    if args.show < 0:
        raise InputError(f"--show must be >= 0, got {args.show}")
    torch.set_num_threads(max(1, args.threads))
    net = GraspNet.load_weights(args.weights)
    seed = args.seed if args.seed is not None else int(net.meta.get("seed", 0))
    data = [d for spec in args.data for d in (REAL_VALIDATION if spec == "real" else [spec])]
    result = evaluate_dataset(net, data, args.split, args.fold, args.folds, seed,
                              args.all, args.show, show_dir,
                              args.rgb_only or bool(net.meta.get("rgb_only")))
    print(format_table(result))
    if args.json:
        atomic_write_json(args.json, result)
    return 0
