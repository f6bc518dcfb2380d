"""Cornell-metric evaluation of a trained GraspNet on (a fold of) a Cornell-layout dataset.

Predictions come from ``GraspNet.predict`` on the original images (label-free crop), so the
ground truth is only used for scoring.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from core.atomic_io import output_folder, write_image
from core.errors import InputError
from perception.cornell import sample_stem, split
from perception.grasp import Grasp
from perception.metric import evaluate
from perception.network.grasp_net import GraspNet
from perception.network.sources import Source, has_selection, open_source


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


def check_depth_present(jobs: Sequence[tuple[Source, int]]) -> None:
    """InputError naming the images (of ``(source, image id)`` jobs) that have no depth file,
    and the ``--rgb-only`` flag that evaluates without depth."""
    missing = [(src, i) for src, i in jobs if not src.dataset.has_depth(i)]
    if missing:
        names = ", ".join(str(src.dataset.root / sample_stem(i)) for src, i in missing[:5])
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise InputError(f"{len(missing)} of {len(jobs)} images have no depth (no "
                         f"pcdXXXXd.tiff or pcdXXXX.txt): {names}{more}; pass --rgb-only to "
                         "evaluate on RGB alone")


def evaluate_sources(net: GraspNet, sources: Sequence[Source], rgb_only: bool = False,
                     show: int = 0, show_dir: Path | str | None = None,
                     progress: bool = True) -> dict:
    """``{"images", "top1", "topk"}`` over the selected images of every source; draws the
    first ``show`` images to ``show_dir``."""
    from tqdm import tqdm

    jobs = [(src, i) for src in sources for i in src.ids]
    if not jobs:
        raise InputError(f"no image to evaluate in {', '.join(s.spec for s in sources)}: a "
                         "score of 0 images would read as 0 %")
    if not rgb_only:
        check_depth_present(jobs)
    preds, truth = [], []
    if show and show_dir:
        output_folder(show_dir, "--show-dir")
    for k, (src, image_id) in enumerate(tqdm(jobs, disable=not progress, desc="eval",
                                             unit="img")):
        sample = src.dataset.load(image_id)
        grasps = net.predict(sample.rgb, None if rgb_only else sample.depth)
        preds.append(grasps)
        truth.append(sample.positives)
        if k < show and show_dir:
            out = Path(show_dir) / f"pcd{image_id:04d}_best.png"
            write_image(out, draw_grasps(sample.rgb, grasps[0] if grasps else None,
                                         sample.positives))
    return evaluate(preds, truth)


def evaluate_dataset(net: GraspNet, data: Path | str | Sequence[str], split_mode: str = "image",
                     fold: int = 0, n_folds: int = 5, seed: int = 0, use_all: bool = False,
                     show: int = 0, show_dir: Path | str | None = None,
                     rgb_only: bool = False, progress: bool = True) -> dict:
    """``{"split", "fold", "images", "top1", "topk": {"1".."5"}}`` on the test fold of one
    dataset, or on every selected image of ``DIR[@IDS]`` specs with ``use_all`` (or when
    several specs or ids are given); writes ``show`` drawings to ``show_dir``."""
    specs = [str(data)] if isinstance(data, str | Path) else [str(d) for d in data]
    whole = use_all or len(specs) > 1 or any(has_selection(s) for s in specs)
    sources = [open_source(s) for s in specs]
    if not whole:
        sources[0].ids = split(sources[0].dataset, split_mode, fold, n_folds, seed)[1]
        if not sources[0].ids:
            raise InputError(f"fold {fold} of {n_folds} ({split_mode}-wise, seed {seed}) "
                             f"holds no image of {specs[0]} ({len(sources[0].dataset.ids)} "
                             "images): use fewer --folds or --all")
    result = evaluate_sources(net, sources, rgb_only, show, show_dir, progress)
    return {"split": "all" if whole else split_mode, "fold": None if whole else fold,
            "data": specs, **result}


def format_table(result: dict) -> str:
    """A small text table of top-k accuracies."""
    ks = sorted(result["topk"], key=int)
    head = f"{'split':<8}{'images':>8}" + "".join(f"{'top' + k:>8}" for k in ks)
    row = f"{result['split']:<8}{result['images']:>8}" + "".join(
        f"{100 * result['topk'][k]:>7.1f}%" for k in ks)
    return head + "\n" + row
