"""Anchors (3 scales x 3 aspect ratios per feature-map cell) and the box coding.

Boxes are grasp rectangles *without* orientation, as FCGN's proposal stage uses them:
``(cx, cy, w, h)`` in network-input pixels, ``w`` along the closing axis (the orientation is
classified later). Overlaps of such boxes are axis-aligned IoUs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

STRIDE = 16
DEFAULT_SCALES = (20.0, 36.0, 64.0)   # sqrt(w * h), input pixels
DEFAULT_RATIOS = (1.0, 2.5, 5.0)      # w / h
BOX_STD = (0.1, 0.1, 0.2, 0.2)        # delta normalisation (Faster R-CNN convention)


def anchor_shapes(scales: Sequence[float], ratios: Sequence[float]) -> torch.Tensor:
    """(A, 2) anchor (w, h) for every scale x ratio."""
    return torch.tensor([[s * math.sqrt(r), s / math.sqrt(r)] for s in scales for r in ratios],
                        dtype=torch.float32)


def make_anchors(height: int, width: int, scales: Sequence[float] = DEFAULT_SCALES,
                 ratios: Sequence[float] = DEFAULT_RATIOS, stride: int = STRIDE) -> torch.Tensor:
    """(height * width * A, 4) anchors ``(cx, cy, w, h)``, cell-major (matches conv outputs)."""
    shapes = anchor_shapes(scales, ratios)
    ys, xs = torch.meshgrid(torch.arange(height, dtype=torch.float32),
                            torch.arange(width, dtype=torch.float32), indexing="ij")
    centres = torch.stack([xs, ys], dim=-1).reshape(-1, 1, 2) * stride + stride / 2.0
    a = shapes.shape[0]
    return torch.cat([centres.expand(-1, a, 2), shapes.expand(centres.shape[0], a, 2)],
                     dim=-1).reshape(-1, 4)


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(N, M) axis-aligned IoU of ``(cx, cy, w, h)`` boxes."""
    a0, a1 = a[:, None, :2] - a[:, None, 2:] / 2, a[:, None, :2] + a[:, None, 2:] / 2
    b0, b1 = b[None, :, :2] - b[None, :, 2:] / 2, b[None, :, :2] + b[None, :, 2:] / 2
    wh = (torch.minimum(a1, b1) - torch.maximum(a0, b0)).clamp(min=0)
    inter = wh[..., 0] * wh[..., 1]
    union = (a[:, None, 2] * a[:, None, 3] + b[None, :, 2] * b[None, :, 3] - inter)
    return inter / union.clamp(min=1e-9)


def encode(boxes: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Deltas of ``boxes`` w.r.t. ``ref`` (both (N, 4)); centre offsets in units of the ref's
    size sqrt(w h) because the rectangle's w need not lie along image x."""
    size = torch.sqrt(ref[:, 2] * ref[:, 3])[:, None]
    d = torch.cat([(boxes[:, :2] - ref[:, :2]) / size,
                   torch.log(boxes[:, 2:].clamp(min=1e-3) / ref[:, 2:])], dim=1)
    return d / d.new_tensor(BOX_STD)


def decode(deltas: torch.Tensor, ref: torch.Tensor, max_log: float = 4.0) -> torch.Tensor:
    """Inverse of :func:`encode`."""
    d = deltas * deltas.new_tensor(BOX_STD)
    size = torch.sqrt(ref[:, 2] * ref[:, 3])[:, None]
    return torch.cat([ref[:, :2] + d[:, :2] * size,
                      ref[:, 2:] * torch.exp(d[:, 2:].clamp(max=max_log))], dim=1)
