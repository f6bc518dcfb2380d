"""The Cornell rectangle metric: exact rotated-rectangle Jaccard index and top-k accuracy.

A predicted grasp is *correct* when, for at least one ground-truth rectangle of its image,
its angle differs by less than 30 degrees (modulo 180) **and** the Jaccard index (intersection
over union of the two rotated rectangles, computed exactly by convex polygon clipping) exceeds
0.25. An image counts as a top-k success when any of its k best-scored predictions is correct.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import cv2
import numpy as np

from perception.grasp import Grasp, angle_difference

ANGLE_THRESHOLD = math.radians(30.0)
JACCARD_THRESHOLD = 0.25


def _polygon(g: Grasp) -> np.ndarray:
    return g.corners().astype(np.float32).reshape(-1, 1, 2)


def intersection_area(a: Grasp, b: Grasp) -> float:
    """Exact area of the intersection of two rotated rectangles (pixels^2)."""
    if a.w <= 0 or a.h <= 0 or b.w <= 0 or b.h <= 0:
        return 0.0
    # Cheap reject: centres farther apart than the sum of the half-diagonals.
    reach = 0.5 * (math.hypot(a.w, a.h) + math.hypot(b.w, b.h))
    if math.hypot(a.x - b.x, a.y - b.y) >= reach:
        return 0.0
    area, _ = cv2.intersectConvexConvex(_polygon(a), _polygon(b))
    return max(float(area), 0.0)


def jaccard(a: Grasp, b: Grasp) -> float:
    """Jaccard index (IoU) of two rotated rectangles, exact polygon intersection."""
    inter = intersection_area(a, b)
    union = a.w * a.h + b.w * b.h - inter
    return inter / union if union > 0 else 0.0


def matches(pred: Grasp, gt: Grasp, angle_threshold: float = ANGLE_THRESHOLD,
            jaccard_threshold: float = JACCARD_THRESHOLD) -> bool:
    """Cornell criterion for one pair: angle difference < 30 deg and Jaccard > 0.25."""
    return (angle_difference(pred.theta, gt.theta) < angle_threshold
            and jaccard(pred, gt) > jaccard_threshold)


def is_correct(pred: Grasp, ground_truth: Iterable[Grasp], **thresholds: float) -> bool:
    """True when ``pred`` matches ANY of the ground-truth rectangles of its image."""
    return any(matches(pred, gt, **thresholds) for gt in ground_truth)


def topk_correct(preds: Sequence[Grasp], ground_truth: Sequence[Grasp], k: int) -> bool:
    """True when one of the ``k`` best-scored predictions is correct."""
    best = sorted(preds, key=lambda g: -g.score)[:k]
    return any(is_correct(p, ground_truth) for p in best)


def evaluate(predictions: Sequence[Sequence[Grasp]], ground_truth: Sequence[Sequence[Grasp]],
             ks: Sequence[int] = (1, 2, 3, 4, 5)) -> dict:
    """Top-k accuracy over a dataset: ``{"images": N, "top1": .., "topk": {"1": .., ..}}``.

    ``predictions[i]`` and ``ground_truth[i]`` are the grasps of image ``i``; an image with no
    prediction counts as a failure.
    """
    if len(predictions) != len(ground_truth):
        raise ValueError("predictions and ground truth must list the same images")
    n = len(predictions)
    hits = {k: 0 for k in ks}
    for preds, gts in zip(predictions, ground_truth, strict=True):
        ranked = sorted(preds, key=lambda g: -g.score)[:max(ks, default=1)]
        flags = [is_correct(p, gts) for p in ranked]
        for k in ks:
            hits[k] += int(any(flags[:k]))
    topk = {str(k): (hits[k] / n if n else 0.0) for k in ks}
    return {"images": n, "top1": topk.get("1", 0.0), "topk": topk}
