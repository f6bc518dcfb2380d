"""Quick training smoke run of the FCGN grasp network: train a few steps, report accuracy/timing.

    python tools/train_smoke.py --data out/datasets/synth --steps 300 --max-images 200
    python tools/train_smoke.py --toy 32 --steps 200        # no dataset: toy scenes, no Drake

Trains ``--backbone`` (default small) on the training part of an image-wise (or object-wise)
fold, with rotation augmentation, then evaluates the Cornell metric (top-1..5) on the held-out
part and on the first training images. Prints one JSON line; ``--out`` keeps the weights.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception.cornell import (  # noqa: E402
    CornellDataset,
    CornellSample,
    split,
)
from perception.labeler import write_toy_dataset  # noqa: E402
from perception.metric import evaluate  # noqa: E402
from perception.network import GraspNet, config_for  # noqa: E402
from perception.training import fit, prepare_item  # noqa: E402


def _score(net: GraspNet, samples: list[CornellSample], rgb_only: bool) -> dict:
    t = time.time()
    preds = [net.predict(s.rgb, None if rgb_only else s.depth) for s in samples]
    r = evaluate(preds, [s.positives for s in samples])
    r["ms_per_image"] = round(1000 * (time.time() - t) / max(len(samples), 1), 1)
    return r


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", help="Cornell-layout folder (default: toy scenes in a temp dir)")
    p.add_argument("--toy", type=int, default=32, help="toy images when --data is not given")
    p.add_argument("--split", choices=("image", "object"), default="image")
    p.add_argument("--fold", type=int, default=0)
    p.add_argument("--max-images", type=int, default=0, help="cap on images used (0: all)")
    p.add_argument("--backbone", default="small")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--rgb-only", action="store_true")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 is best on a "
                   "shared 2-core machine)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="write the trained weights here")
    p.add_argument("--progress", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.data) if args.data else Path(tmp)
        if not args.data:
            write_toy_dataset(root, args.toy, args.seed, first_id=0, prefix="toy")
        ds = CornellDataset(root)
        train_ids, test_ids = split(ds, args.split, args.fold, seed=args.seed)
        if args.max_images:
            n_test = max(1, args.max_images // 5)
            train_ids, test_ids = train_ids[:args.max_images - n_test], test_ids[:n_test]
        t0 = time.time()
        train_samples = [ds.load(i) for i in train_ids]
        test_samples = [ds.load(i) for i in test_ids]
        net = GraspNet(config_for(args.backbone))
        items = [prepare_item(s, net.config.input_size, args.rgb_only) for s in train_samples]
        t_prep = time.time() - t0
        t1 = time.time()
        losses = fit(net, items, args.steps, args.batch_size, args.lr, args.seed,
                     progress=args.progress, augment=not args.no_augment)
        t_train = time.time() - t1
        window = max(1, min(20, len(losses) // 4))
        if args.out:
            net.meta.update({"smoke": vars(args), "train_ids": len(train_ids)})
            net.save(args.out)
        report = {
            "data": str(args.data or f"toy:{args.toy}"), "backbone": args.backbone,
            "input_size": net.config.input_size, "params": net.parameter_count(),
            "train_images": len(items), "test_images": len(test_samples),
            "steps": args.steps, "batch_size": args.batch_size,
            "prep_s": round(t_prep, 1), "train_s": round(t_train, 1),
            "s_per_step": round(t_train / max(args.steps, 1), 3),
            "loss_first": round(float(np.mean(losses[:window])), 3),
            "loss_last": round(float(np.mean(losses[-window:])), 3),
            "train_eval": _score(net, train_samples[:len(test_samples) or 16], args.rgb_only),
            "test_eval": _score(net, test_samples, args.rgb_only),
        }
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
