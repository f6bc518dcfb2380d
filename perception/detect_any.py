"""Detection with no named target: every template against one shared scene feature pass.

For clear-the-table picking nobody names the object: ``detect_any`` extracts the scene's
features once with the matcher (``matcher.extract``: SIFT, or XFeat for ``xfeat``), matches
every template of the library against them (``transfer.detect`` with ``scene_features``),
scores each template's detection and lifts the best one to 3D grasps.

The score of a template's detection (0 when it failed or transferred no grasp)::

    score = inliers * quality * (1 + min(clear, CLEAR_CAP)) / (1 + CLEAR_CAP)

* ``inliers``: RANSAC inliers of its homography (how well-supported the match is);
* ``quality``: the best transferred grasp's ``visibility * support * centring **
  CENTRING_POWER`` (1 = the rectangle lies on the visible target, nothing is above its jaws
  and it straddles the object's centre); a tight fallback (not ``clear``) counts
  ``TIGHT_WEIGHT`` of it. ``centring`` (``transfer.centring``, from the template's whole
  outline; 1 for transfers that do not estimate it) defers an object whose only free
  grasps are at one end: such a grasp pivots the object in the hand and it slides out, while
  once its neighbours are gone a grasp across its middle is free;
* ``clear``: how many transferred grasps are clear (more choices for the planner), capped;
* with depth, times ``(1 - covered) ** COVER_POWER``: ``covered`` is the fraction of the
  template's outline, mapped into the scene, where the depth shows something above the
  target's visible top surface (``transfer.covered_fraction``). Something lying on an object
  goes into the bin with it, so the object on top is picked first.

Templates are tried best score first; the first whose grasps lift to 3D (valid depth) wins.
With a ``near`` mask (retrieving a named object: the image region around it), the first
liftable template whose mapped outline touches the mask wins, and only when none does the
first liftable one anywhere (``diagnostics["near"]`` says which).
Its ``GraspDetections`` is that of ``detect_candidates`` with ``diagnostics["target"]`` the
chosen template, ``score`` and ``ranking`` (the best few: name, score, inliers, clear).
When nothing is detected, ``diagnostics[UNGRASPABLE]`` lists the scene outlines of the
objects recognised in a pose no grasp holds (a template view without grasps: the YCB
cracker box lying flat): explained, so the model-free fallback leaves them alone.
Plain perception code: no pydrake.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from perception.detection import DEPTH_INVALID, depth_is_valid, lift_detection, target_outline
from perception.grasp import GraspDetections
from perception.matching import NO_FEATURES, make_matcher
from perception.matching.base import Matcher
from perception.scene_cloud import outline_mask
from perception.templates import TemplateLibrary
from perception.transfer import Detection, covered_fraction, detect, matched_view

NOTHING_DETECTED = "nothing_detected"
UNGRASPABLE = "ungraspable_outlines"  # diagnostics key (module docstring)
TIGHT_WEIGHT = 0.5
CENTRING_POWER = 2.0
CLEAR_CAP = 3
COVER_POWER = 2.0
RANKING_SHOWN = 5


@dataclass(frozen=True)
class Scored:
    """One template's detection summary (``reason`` None when it was detected)."""

    name: str
    score: float
    inliers: int
    clear: int
    reason: str | None


def detection_score(det: Detection, mask: np.ndarray | None = None,
                    depth: np.ndarray | None = None) -> float:
    """The score above for one template's ``Detection`` (0 for a failed one); ``mask`` (the
    matched view's template mask) and the scene ``depth`` give the cover factor."""
    if det.reason is not None or not det.grasps:
        return 0.0
    quality = max(g.visibility * g.support * g.centring ** CENTRING_POWER
                  * (1.0 if g.clear else TIGHT_WEIGHT) for g in det.grasps)
    clear = sum(bool(g.clear) for g in det.grasps)
    cover = 1.0
    if mask is not None and depth is not None:
        cover = (1.0 - covered_fraction(det.match, det.scene_features, mask, depth)) \
            ** COVER_POWER
    return float(det.match.n_inliers * quality * cover * (1 + min(clear, CLEAR_CAP))
                 / (1 + CLEAR_CAP))


def score_detection(name: str, det: Detection, mask: np.ndarray | None = None,
                    depth: np.ndarray | None = None) -> Scored:
    """``det`` of template ``name`` as a ``Scored`` row."""
    return Scored(name, round(detection_score(det, mask, depth), 3), det.match.n_inliers,
                  sum(bool(g.clear) for g in det.grasps), det.reason)


def detect_any(library: TemplateLibrary, color: np.ndarray, depth: np.ndarray | None,
               K: np.ndarray, X_WC: np.ndarray, matcher: str | Matcher = "ours",
               names: Sequence[str] | None = None,
               near: np.ndarray | None = None,
               accept: Callable[[GraspDetections], GraspDetections | None] | None = None,
               ) -> GraspDetections:
    """The best-supported detection among the templates ``names`` (default: all of
    ``library``) in one scene, as ranked 3D grasps; an empty result with a reason
    (``depth_invalid``, ``no_features``, ``nothing_detected``) otherwise. ``near``: a
    boolean image; detections whose outline touches it come first (module docstring).
    ``accept``: called on each lifted detection in rank order; it returns what to output
    for it (the detection itself or a replacement), or None to pass on to the next one
    (when it passes on every one, the first lifted detection is output as it is)."""
    t0 = time.perf_counter()
    m = make_matcher(matcher) if isinstance(matcher, str) else matcher
    names = list(names if names is not None else library.names())
    base = {"target": "", "matcher": m.name, "templates": len(names)}
    if not depth_is_valid(depth):
        return GraspDetections([], DEPTH_INVALID, {**base, "wall_s": time.perf_counter() - t0})
    scene = m.extract(color)
    if len(scene) < 4:
        return GraspDetections([], NO_FEATURES, {**base, "wall_s": time.perf_counter() - t0})
    detections = {n: detect(library.get(n), color, depth, m, scene_features=scene)
                  for n in names}
    ranking = sorted((score_detection(n, d, matched_view(library.get(n), d).mask, depth)
                      for n, d in detections.items()), key=lambda s: (-s.score, s.name))
    shown = [asdict(s) for s in ranking[:RANKING_SHOWN]]
    fallback = first = None
    for row in ranking:
        if row.score <= 0.0:
            break
        out = lift_detection(detections[row.name], library.get(row.name), np.asarray(depth),
                             K, X_WC, m.name, t0)
        if not out.candidates:
            continue
        out.diagnostics.update(target=row.name, score=row.score, ranking=shown,
                               templates=len(names))
        first = first or out
        chosen = out if accept is None else accept(out)
        if chosen is None:
            continue
        if near is None or _touches(out.diagnostics.get("target_outline"), near):
            chosen.diagnostics.update(near=near is not None, wall_s=time.perf_counter() - t0)
            return chosen
        fallback = fallback or chosen
    fallback = fallback or first
    if fallback is not None:
        fallback.diagnostics.update(near=False, wall_s=time.perf_counter() - t0)
        return fallback
    ungraspable = [o.round(1).tolist() for o in (
        target_outline(d, library.get(n)) for n, d in detections.items()
        if d.match.ok and not matched_view(library.get(n), d).grasps) if o is not None]
    return GraspDetections([], NOTHING_DETECTED,
                           {**base, "ranking": shown, UNGRASPABLE: ungraspable,
                            "wall_s": time.perf_counter() - t0})


def _touches(outline: Sequence | None, near: np.ndarray) -> bool:
    """Whether the filled polygon ``outline`` (scene pixels) overlaps the mask ``near``."""
    if outline is None:
        return False
    return bool(np.any(outline_mask(np.asarray(outline, float), near.shape) & near))
