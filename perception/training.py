"""Training the FCGN detector on Cornell-layout data (seeded, resumable, time-boxed).

Each image is prepared once (label-free crop, RG-D) into an *extended* square (``EXTEND``
times the input side) so that a random view (rotation 0..360 deg, crop offset, zoom; see
``perception.network.augment``) never shows empty corners; the rectangles are mapped along.
Several sources (real and synthetic) train together, each drawn with its own weight; the
validation sets are scored every ``val_every`` steps (each set's top-1, their mean selects)
and the best weights are kept (model selection only: nothing trains on them).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from core.errors import InputError
from perception.cornell import CornellSample, split
from perception.grasp import Grasp
from perception.network.augment import EXTEND, NO_AUGMENT, AugmentConfig, augmented
from perception.network.fcgn import config_for, to_tensor
from perception.network.grasp_net import GraspNet
from perception.network.sources import Source, has_selection, open_source
from perception.preprocess import CropTransform, Region, object_region, rgd_image


@dataclass
class TrainItem:
    """A prepared image (extended square) and its positive rectangles in that frame."""

    image: np.ndarray
    grasps: list[Grasp]


def prepare_item(sample: CornellSample, size: int, rgb_only: bool = False) -> TrainItem:
    """Crop (from image/depth only), RG-D and extend one sample for augmentation."""
    depth = None if rgb_only else sample.depth
    region = object_region(sample.rgb, depth)
    ext = int(math.ceil(size * EXTEND))
    big = Region(region.cx, region.cy, region.side * ext / size)
    tf = CropTransform(big, ext)
    image = tf.warp(rgd_image(sample.rgb, depth, region))
    return TrainItem(image, [tf.to_input(g) for g in sample.positives])


def make_batch(items: list[TrainItem], size: int, rng: np.random.Generator,
               augment: bool | AugmentConfig = True) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Input tensor and per-image ground truth ``(cx, cy, w, h, theta)`` of random views
    (``augment=True``: the default ``AugmentConfig``; ``False``: the central crop)."""
    cfg = AugmentConfig() if augment is True else (augment or NO_AUGMENT)
    images, gts = [], []
    for item in items:
        image, grasps = augmented(item.image, item.grasps, size, rng, cfg)
        images.append(image)
        rows = [[g.x, g.y, g.w, g.h, g.theta] for g in grasps]
        gts.append(torch.tensor(rows, dtype=torch.float32).reshape(-1, 5))
    return to_tensor(np.stack(images)), gts


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch's global RNG; returns a generator for sampling inside the losses."""
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def _draw(pools: Sequence[Sequence[TrainItem]], weights: Sequence[float], n: int,
          rng: np.random.Generator) -> list[TrainItem]:
    p = np.asarray(weights, dtype=float)
    which = rng.choice(len(pools), size=n, p=p / p.sum())
    return [pools[k][int(rng.integers(len(pools[k])))] for k in which]


def fit(net: GraspNet, items: list[TrainItem] | Sequence[list[TrainItem]], steps: int,
        batch_size: int = 8, lr: float = 1e-3, seed: int = 0, start_step: int = 0,
        optimizer=None, progress: bool = True, checkpoint: Callable | None = None,
        checkpoint_every: int = 0, augment: bool | AugmentConfig = True,
        source_weights: Sequence[float] | None = None, time_budget: float | None = None,
        elapsed: float = 0.0) -> list[float]:
    """Train ``net`` for ``steps`` optimiser steps (AdamW, cosine decay); returns losses.

    ``items`` is one list or one list per source (drawn with ``source_weights``, default
    equal). ``checkpoint(step, optimizer)`` is called every ``checkpoint_every`` steps and at
    the end. ``time_budget`` (seconds, of which ``elapsed`` were spent before a resume)
    time-boxes the run: it stops early with a checkpoint, and the cosine schedule runs over
    the time or the steps, whichever is further along.
    """
    from tqdm import tqdm

    pools = [items] if items and isinstance(items[0], TrainItem) else list(items)
    weights = source_weights or [1.0] * len(pools)
    model = net.model
    model.train()
    opt = optimizer or torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    gen = seed_everything(seed + start_step)
    rng = np.random.default_rng(seed + start_step)
    losses = []
    bar = tqdm(range(start_step, steps), disable=not progress, desc="train", unit="step")
    t_start = time.time() - elapsed
    for step in bar:
        frac = step / max(steps, 1)
        if time_budget:  # the schedule also follows the time box
            frac = max(frac, min(1.0, (time.time() - t_start) / time_budget))
        for group in opt.param_groups:
            group["lr"] = lr * 0.5 * (1 + math.cos(math.pi * frac))
        batch = _draw(pools, weights, batch_size, rng)
        x, gts = make_batch(batch, net.config.input_size, rng, augment)
        terms = model.loss(x, gts, gen)
        opt.zero_grad()
        terms["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
        t = {k: float(v.detach()) for k, v in terms.items()}
        losses.append(t["total"])
        bar.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}", gp=f"{t['gp_c'] + t['gp_r']:.3f}",
                        gc=f"{t['gc_c'] + t['gc_r']:.3f}")
        done = step + 1
        late = bool(time_budget) and time.time() - t_start > time_budget
        if checkpoint and (done == steps or late
                           or (checkpoint_every and done % checkpoint_every == 0)):
            checkpoint(done, opt)
        if late:
            break
    model.eval()
    return losses


def train_sources(data: Sequence[str], split_mode: str, fold: int, n_folds: int, seed: int,
                  use_all: bool) -> list[Source]:
    """Open each ``DIR[@IDS]`` spec; a spec without ids keeps the training part of the fold
    (every image with ``use_all``)."""
    sources = []
    for spec in data:
        src = open_source(spec)
        if not (use_all or has_selection(spec)):
            train_ids = set(split(src.dataset, split_mode, fold, n_folds, seed)[0])
            src.ids = [i for i in src.ids if i in train_ids]
        sources.append(src)
    return sources


def best_path(out: Path | str) -> Path:
    """Where the best validated weights of a run writing ``out`` go (``OUT.best.pt``)."""
    out = Path(out)
    return out.with_name(out.stem + ".best.pt")


def _initial_net(out: Path, backbone: str | None, init: str | Path | None, resume: bool):
    """(network, start step, checkpoint): ``backbone`` None takes the checkpoint's (``small``
    for a new network); one that differs from the checkpoint's is refused."""
    loaded = None
    if resume and out.exists():
        net, ckpt = GraspNet.load_checkpoint(out)  # InputError for a corrupt checkpoint
        loaded = (net, int(ckpt.get("step", 0)), ckpt, f"the --resume checkpoint {out}")
    elif init:
        loaded = (GraspNet.load_weights(init), 0, {}, f"the --init weights {init}")
    if loaded is not None:
        net, start, ckpt, what = loaded
        if backbone is not None and net.config.backbone != backbone:
            raise InputError(f"--backbone {backbone} but {what} is a {net.config.backbone} "
                             f"network: drop --backbone or give {backbone} weights")
        return net, start, ckpt
    try:
        return GraspNet(config_for(backbone or "small")), 0, {}
    except ValueError as err:
        raise InputError(str(err)) from err


def check_settings(epochs: float, batch_size: int, lr: float, checkpoint_every: int,
                   val_every: int, minutes: float | None, n_folds: int, fold: int,
                   use_all: bool) -> None:
    """InputError naming the first flag whose value cannot train (nan, inf, <= 0, a fold
    out of range): checked before any data is read."""
    for flag, value in (("--epochs", epochs), ("--lr", lr)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"{flag} must be a finite number > 0, got {value}")
    for flag, value in (("--batch-size", batch_size), ("--checkpoint-every", checkpoint_every),
                        ("--val-every", val_every)):
        if value < 1:
            raise InputError(f"{flag} must be >= 1 step, got {value}")
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise InputError(f"--minutes must be a finite number > 0, got {minutes}")
    if not use_all:
        check_fold(fold, n_folds)


def check_fold(fold: int, n_folds: int) -> None:
    """InputError unless ``--folds`` >= 2 and ``--fold`` in 0..folds-1."""
    if n_folds < 2:
        raise InputError(f"--folds must be >= 2 (one fold tests, the others train), got "
                         f"{n_folds}; use --all for every image")
    if not 0 <= fold < n_folds:
        raise InputError(f"--fold must be in 0..{n_folds - 1} for --folds {n_folds}, got {fold}")


def train(data: str | Sequence[str], out: Path | str, split_mode: str = "image",
          fold: int = 0, backbone: str | None = None, epochs: float = 30, batch_size: int = 8,
          lr: float = 1e-3, seed: int = 0, resume: bool = False, rgb_only: bool = False,
          n_folds: int = 5, use_all: bool = False, checkpoint_every: int = 200,
          progress: bool = True, init: str | Path | None = None,
          source_weights: Sequence[float] | None = None, val: Sequence[str] = (),
          val_every: int = 0, minutes: float | None = None,
          augment: AugmentConfig | None = None) -> dict:
    """Train on ``data`` (``DIR`` = the training part of a fold, or every image with
    ``use_all``; ``DIR@IDS`` = those ids) and return a summary.

    The checkpoint at ``out`` holds weights, optimiser state and the step (``resume=True``
    continues). ``init`` fine-tunes from a weights file. With ``val`` sources the weights
    are scored every ``val_every`` steps and the best ones are written to ``out``'s
    ``.best.pt`` sibling. ``minutes`` time-boxes the training (counted over resumes).
    """
    from perception.evaluation import check_depth_present, evaluate_sources

    specs = [data] if isinstance(data, str | Path) else list(data)
    out = Path(out)
    net, start, ckpt = _initial_net(out, backbone, init, resume)
    t0 = time.time()
    sources = train_sources([str(s) for s in specs], split_mode, fold, n_folds, seed, use_all)
    if not rgb_only:  # the RG-D network on a blank depth channel learns nothing of depth
        check_depth_present([(s, i) for s in sources for i in s.ids])
    size = net.config.input_size
    pools = [[prepare_item(s.dataset.load(i), size, rgb_only) for i in s.ids] for s in sources]
    n_items = sum(map(len, pools))
    steps = int(math.ceil(epochs * n_items / batch_size))
    if steps < 1 or not all(pools):
        empty = [s.spec for s, pool in zip(sources, pools, strict=True) if not pool]
        raise InputError(f"nothing to train on: {n_items} training images "
                         f"({'none from ' + ', '.join(empty) if empty else f'{steps} steps'}); "
                         "check --data, --fold/--folds or use --all")
    if start >= steps:
        raise InputError(f"{out} is already trained to step {start} of {steps}: nothing to "
                         "resume (raise --epochs, or drop --resume to start over)")
    net.meta.update({"data": [s.spec for s in sources], "split": split_mode, "fold": fold,
                     "seed": seed, "n_folds": n_folds, "epochs": epochs,
                     "batch_size": batch_size, "lr": lr, "rgb_only": rgb_only,
                     "train_images": n_items, "all": use_all, "init": str(init or ""),
                     "source_weights": list(source_weights or [1.0] * len(pools))})
    opt = torch.optim.AdamW(net.model.parameters(), lr=lr, weight_decay=1e-4)
    if ckpt.get("optimizer"):
        opt.load_state_dict(ckpt["optimizer"])
    best_file = best_path(out)
    best = {"top1": float(ckpt.get("best_top1", -1.0)), "step": ckpt.get("best_step")}
    val_sources = [open_source(v) for v in val]

    def validate(step: int) -> None:
        if not val_sources:
            return
        per = [evaluate_sources(net, [src], rgb_only, progress=False) for src in val_sources]
        score = float(np.mean([r["top1"] for r in per]))  # each --val set counts equally
        net.meta.setdefault("val_history", []).append(
            [step, score] + ([r["top1"] for r in per] if len(per) > 1 else []))
        if score > best["top1"]:
            best.update(top1=score, step=step)
            net.meta["val"] = {"specs": list(val), "step": step, "score": score,
                               "per_spec": dict(zip(val, per, strict=True)),
                               **(per[0] if len(per) == 1 else {})}
            net.save(best_file)
        each = " [" + " ".join(f"{r['top1']:.3f}" for r in per) + "]" if len(per) > 1 else ""
        print(f"step {step}: val top1 {score:.3f}{each} (best {best['top1']:.3f} "
              f"at {best['step']})", flush=True)
        net.model.train()

    def checkpoint(step: int, optimizer) -> None:
        if val_every and (step % val_every == 0 or step == steps):
            validate(step)
        net.meta["steps_done"] = step
        net.save(out, step=step, optimizer=optimizer.state_dict(), best_top1=best["top1"],
                 best_step=best["step"], train_seconds=spent())

    def spent() -> float:
        return float(ckpt.get("train_seconds", 0.0)) + time.time() - t_fit

    if start == 0 and val_sources:
        validate(0)
    every = math.gcd(checkpoint_every, val_every) if val_every else checkpoint_every
    t_fit = time.time()
    losses = fit(net, pools, steps, batch_size, lr, seed, start, opt, progress, checkpoint,
                 every, augment or AugmentConfig(), source_weights,
                 60.0 * minutes if minutes else None, float(ckpt.get("train_seconds", 0.0)))
    done = int(net.meta.get("steps_done", start))
    if val_every and net.meta.get("val_history", [[None]])[-1][0] != done:
        validate(done)
        net.save(out, step=done, optimizer=opt.state_dict(), best_top1=best["top1"],
                 best_step=best["step"], train_seconds=spent())
    return {"weights": str(out), "train_images": n_items, "steps": steps,
            "steps_done": done,
            "final_loss": float(np.mean(losses[-20:])) if losses else None,
            "best_val": best if val_sources else None,
            "seconds": round(time.time() - t0, 1)}
