"""FCGN losses: eq. (8) grasp proposals, eq. (9) orientation class + box refinement, (10) sum.

Ground truth per image is a (G, 5) tensor ``(cx, cy, w, h, theta)`` in network-input pixels.
The orientation is quantised into ``n_bins`` (R = 19) equal intervals of [-pi/2, pi/2); class 0
is "no grasp", classes 1..R are the bins.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from perception.network.anchors import box_iou, encode


def angle_class(theta: torch.Tensor, n_bins: int) -> torch.Tensor:
    """Class 1..n_bins of grasp angles wrapped to [-pi/2, pi/2)."""
    t = torch.remainder(theta + math.pi / 2, math.pi)
    return (t / (math.pi / n_bins)).long().clamp(0, n_bins - 1) + 1


def class_angle(cls: torch.Tensor | int, n_bins: int) -> torch.Tensor:
    """Bin-centre angle of classes 1..n_bins."""
    c = torch.as_tensor(cls, dtype=torch.float32)
    return -math.pi / 2 + (c - 0.5) * (math.pi / n_bins)


def _sample(pos: torch.Tensor, neg: torch.Tensor, total: int, pos_fraction: float,
            gen: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
    pos_idx = torch.nonzero(pos).flatten()
    neg_idx = torch.nonzero(neg).flatten()
    n_pos = min(len(pos_idx), int(total * pos_fraction))
    pos_idx = pos_idx[torch.randperm(len(pos_idx), generator=gen)[:n_pos]]
    n_neg = min(len(neg_idx), total - n_pos)
    neg_idx = neg_idx[torch.randperm(len(neg_idx), generator=gen)[:n_neg]]
    return pos_idx, neg_idx


def proposal_loss(logits: torch.Tensor, deltas: torch.Tensor, anchors: torch.Tensor,
                  gt: torch.Tensor, lam: float = 1.0, batch: int = 128,
                  pos_iou: float = 0.5, neg_iou: float = 0.3,
                  gen: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. (8) for one image: (objectness cross-entropy, lambda * smooth-L1 on positives).

    Positive anchors overlap a ground truth by >= ``pos_iou`` or are a ground truth's best
    anchor; negatives overlap every ground truth by < ``neg_iou``.
    """
    if len(gt) == 0:
        labels = torch.zeros_like(logits)
        _, neg_idx = _sample(labels == 0, labels == 0, batch, 0.0, gen)
        return F.binary_cross_entropy_with_logits(logits[neg_idx], labels[neg_idx]), \
            deltas.sum() * 0
    iou = box_iou(anchors, gt[:, :4])
    best_iou, best_gt = iou.max(dim=1)
    pos = best_iou >= pos_iou
    pos[iou.argmax(dim=0)] = True
    neg = (best_iou < neg_iou) & ~pos
    pos_idx, neg_idx = _sample(pos, neg, batch, 0.5, gen)
    idx = torch.cat([pos_idx, neg_idx])
    labels = torch.cat([torch.ones(len(pos_idx)), torch.zeros(len(neg_idx))])
    cls_loss = F.binary_cross_entropy_with_logits(logits[idx], labels)
    if len(pos_idx) == 0:
        return cls_loss, deltas.sum() * 0
    target = encode(gt[best_gt[pos_idx], :4], anchors[pos_idx])
    reg = F.smooth_l1_loss(deltas[pos_idx], target, beta=1.0 / 9, reduction="sum")
    return cls_loss, lam * reg / max(len(idx), 1)


def sample_rois(proposals: torch.Tensor, gt: torch.Tensor, n_bins: int, batch: int = 32,
                fg_fraction: float = 0.5, fg_iou: float = 0.5,
                gen: torch.Generator | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Training ROIs for one image: (rois (N, 4), classes (N,), box targets (N, 4)).

    Ground-truth boxes join the proposals; a ROI is foreground (class = its best ground
    truth's angle bin) when their IoU >= ``fg_iou``, else "no grasp" (class 0).
    """
    rois = torch.cat([proposals, gt[:, :4]]) if len(gt) else proposals
    if len(gt) == 0:
        idx = torch.randperm(len(rois), generator=gen)[:batch]
        return rois[idx], torch.zeros(len(idx), dtype=torch.long), torch.zeros(len(idx), 4)
    iou = box_iou(rois, gt[:, :4])
    best_iou, best_gt = iou.max(dim=1)
    fg = best_iou >= fg_iou
    pos_idx, neg_idx = _sample(fg, ~fg, batch, fg_fraction, gen)
    idx = torch.cat([pos_idx, neg_idx])
    cls = angle_class(gt[best_gt[idx], 4], n_bins)
    cls[len(pos_idx):] = 0
    targets = encode(gt[best_gt[idx], :4], rois[idx])
    return rois[idx], cls, targets


def head_loss(cls_logits: torch.Tensor, box_deltas: torch.Tensor, cls: torch.Tensor,
              targets: torch.Tensor, lam: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. (9): (20-way orientation cross-entropy, lambda2 * smooth-L1 of the true class's box).

    ``box_deltas`` is (N, C, 4) (class-specific refinement); only foreground ROIs regress.
    """
    ce = F.cross_entropy(cls_logits, cls)
    fg = cls > 0
    if not fg.any():
        return ce, box_deltas.sum() * 0
    pred = box_deltas[fg, cls[fg]]
    reg = F.smooth_l1_loss(pred, targets[fg], beta=1.0 / 9, reduction="sum")
    return ce, lam * reg / max(len(cls), 1)
