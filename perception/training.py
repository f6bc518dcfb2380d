"""Training the FCGN detector on Cornell-layout data (seeded, resumable, tqdm progress).

Each image is prepared once (label-free crop, RG-D) into an *extended* square of side
ceil(sqrt(2) * S) so that a random rotation (0..360 deg) followed by the central S x S crop
never shows empty corners; the rectangles are mapped along.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from perception.cornell import CornellDataset, CornellSample, split
from perception.errors import InputError
from perception.grasp import Grasp
from perception.network.fcgn import config_for, to_tensor
from perception.network.grasp_net import GraspNet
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
    ext = int(math.ceil(size * math.sqrt(2)))
    big = Region(region.cx, region.cy, region.side * ext / size)
    tf = CropTransform(big, ext)
    image = tf.warp(rgd_image(sample.rgb, depth, region))
    return TrainItem(image, [tf.to_input(g) for g in sample.positives])


def make_batch(items: list[TrainItem], size: int, rng: np.random.Generator,
               augment: bool = True) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Input tensor and per-image ground truth ``(cx, cy, w, h, theta)`` after rotation."""
    images, gts = [], []
    for item in items:
        ext = item.image.shape[0]
        angle = float(rng.uniform(0, 2 * math.pi)) if augment else 0.0
        tf = CropTransform(Region(ext / 2, ext / 2, float(size)), size, angle)
        images.append(tf.warp(item.image))
        rows = [[g.x, g.y, g.w, g.h, g.theta] for g in map(tf.to_input, item.grasps)
                if 0 <= g.x < size and 0 <= g.y < size]
        gts.append(torch.tensor(rows, dtype=torch.float32).reshape(-1, 5))
    return to_tensor(np.stack(images)), gts


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch's global RNG; returns a generator for sampling inside the losses."""
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def fit(net: GraspNet, items: list[TrainItem], steps: int, batch_size: int = 8,
        lr: float = 1e-3, seed: int = 0, start_step: int = 0, optimizer=None,
        progress: bool = True, checkpoint=None, checkpoint_every: int = 0,
        augment: bool = True) -> list[float]:
    """Train ``net`` for ``steps`` optimiser steps (AdamW, cosine decay); returns losses.

    ``augment``: random rotation 0..360 deg of every image (the paper's augmentation).
    ``checkpoint(step, optimizer)`` is called every ``checkpoint_every`` steps and at the end.
    """
    from tqdm import tqdm

    model = net.model
    model.train()
    opt = optimizer or torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    gen = seed_everything(seed + start_step)
    rng = np.random.default_rng(seed + start_step)
    losses = []
    bar = tqdm(range(start_step, steps), disable=not progress, desc="train", unit="step")
    for step in bar:
        for group in opt.param_groups:
            group["lr"] = lr * 0.5 * (1 + math.cos(math.pi * step / max(steps, 1)))
        idx = rng.choice(len(items), size=min(batch_size, len(items)), replace=False)
        x, gts = make_batch([items[i] for i in idx], net.config.input_size, rng, augment)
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
        if checkpoint and (done == steps or (checkpoint_every and done % checkpoint_every == 0)):
            checkpoint(done, opt)
    model.eval()
    return losses


def train(data: Path | str, out: Path | str, split_mode: str = "image", fold: int = 0,
          backbone: str = "small", epochs: int = 30, batch_size: int = 8, lr: float = 1e-3,
          seed: int = 0, resume: bool = False, rgb_only: bool = False, n_folds: int = 5,
          use_all: bool = False, checkpoint_every: int = 200, progress: bool = True) -> dict:
    """Train on the training part of a fold (or every image with ``use_all``); returns a
    summary. The checkpoint at ``out`` holds weights, optimiser state and the step, so
    ``resume=True`` continues where it stopped."""
    dataset = CornellDataset(data)
    train_ids = dataset.ids if use_all else split(dataset, split_mode, fold, n_folds, seed)[0]
    out = Path(out)
    start, opt_state = 0, None
    if resume and out.exists():
        net = GraspNet.load_weights(out)
        ckpt = torch.load(out, map_location="cpu", weights_only=False)
        start, opt_state = int(ckpt.get("step", 0)), ckpt.get("optimizer")
    else:
        try:
            net = GraspNet(config_for(backbone))
        except ValueError as err:
            raise InputError(str(err)) from err
    t0 = time.time()
    items = [prepare_item(dataset.load(i), net.config.input_size, rgb_only) for i in train_ids]
    steps = int(math.ceil(epochs * len(items) / batch_size))
    net.meta.update({"data": str(data), "split": split_mode, "fold": fold, "seed": seed,
                     "n_folds": n_folds, "epochs": epochs, "batch_size": batch_size, "lr": lr,
                     "rgb_only": rgb_only, "train_images": len(items), "all": use_all})
    opt = torch.optim.AdamW(net.model.parameters(), lr=lr, weight_decay=1e-4)
    if opt_state:
        opt.load_state_dict(opt_state)

    def checkpoint(step: int, optimizer) -> None:
        net.meta["steps_done"] = step
        net.save(out, step=step, optimizer=optimizer.state_dict())

    losses = fit(net, items, steps, batch_size, lr, seed, start, opt, progress, checkpoint,
                 checkpoint_every)
    return {"weights": str(out), "train_images": len(items), "steps": steps,
            "final_loss": float(np.mean(losses[-20:])) if losses else None,
            "seconds": round(time.time() - t0, 1)}
