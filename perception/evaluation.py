"""Cornell-metric evaluation of a trained GraspNet on (a fold of) a Cornell-layout dataset.

Predictions come from ``GraspNet.predict`` on the original images (label-free crop), so the
ground truth is only used for scoring.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from perception.cornell import CornellDataset, split
from perception.grasp import Grasp
from perception.metric import evaluate
from perception.network.grasp_net import GraspNet


def draw_grasps(rgb: np.ndarray, best: Grasp | None, truth: list[Grasp]) -> np.ndarray:
    """BGR image with ground truth (thin green) and the best prediction (thick red/blue)."""
    img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    for g in truth:
        cv2.polylines(img, [np.round(g.corners()).astype(np.int32)], True, (0, 200, 0), 1)
    if best is not None:
        c = np.round(best.corners()).astype(np.int32)
        cv2.line(img, tuple(c[0]), tuple(c[1]), (255, 0, 0), 2)  # closing edges: blue
        cv2.line(img, tuple(c[2]), tuple(c[3]), (255, 0, 0), 2)
        cv2.line(img, tuple(c[1]), tuple(c[2]), (0, 0, 255), 2)  # jaws: red
        cv2.line(img, tuple(c[3]), tuple(c[0]), (0, 0, 255), 2)
    return img


def evaluate_dataset(net: GraspNet, data: Path | str, split_mode: str = "image", fold: int = 0,
                     n_folds: int = 5, seed: int = 0, use_all: bool = False, show: int = 0,
                     show_dir: Path | str | None = None, rgb_only: bool = False,
                     progress: bool = True) -> dict:
    """``{"split", "fold", "images", "top1", "topk": {"1".."5"}}`` on the test fold (or every
    image with ``use_all``); writes ``show`` drawings to ``show_dir``."""
    from tqdm import tqdm

    dataset = CornellDataset(data)
    ids = dataset.ids if use_all else split(dataset, split_mode, fold, n_folds, seed)[1]
    preds, truth = [], []
    if show and show_dir:
        Path(show_dir).mkdir(parents=True, exist_ok=True)
    for k, image_id in enumerate(tqdm(ids, disable=not progress, desc="eval", unit="img")):
        sample = dataset.load(image_id)
        grasps = net.predict(sample.rgb, None if rgb_only else sample.depth)
        preds.append(grasps)
        truth.append(sample.positives)
        if k < show and show_dir:
            out = Path(show_dir) / f"pcd{image_id:04d}_best.png"
            cv2.imwrite(str(out), draw_grasps(sample.rgb, grasps[0] if grasps else None,
                                              sample.positives))
    result = evaluate(preds, truth)
    return {"split": "all" if use_all else split_mode, "fold": None if use_all else fold,
            **result}


def format_table(result: dict) -> str:
    """A small text table of top-k accuracies."""
    ks = sorted(result["topk"], key=int)
    head = f"{'split':<8}{'images':>8}" + "".join(f"{'top' + k:>8}" for k in ks)
    row = f"{result['split']:<8}{result['images']:>8}" + "".join(
        f"{100 * result['topk'][k]:>7.1f}%" for k in ks)
    return head + "\n" + row
