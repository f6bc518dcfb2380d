"""Grasp transfer from a template to the scene through a ``MatchResult``.

* ``paper`` (Ye et al., eqs. 14-17): each template grasp centre snaps to its nearest inlier
  template feature (within ``max_dist`` px), moves to that feature's scene match, and turns by
  beta, M's rotation there; w and h are kept.
* ``plain`` (the "original SIFT" baseline): every rectangle mapped through M, none rejected.
* ``ours``: the whole rectangle goes through M (centre by M, angle and w/h by M's local
  Jacobian); grasps whose rectangle overlaps the occluded windows (inside the target's mapped
  outline) or whose finger footprints in the depth image are covered by something higher than
  the target surface (also inside the rectangle: an object lying across the jaws) are
  rejected; the rest are ranked by score x visibility x support x centring (grasps far from
  the object's centre, estimated from the template's whole outline, tip it in the hand).

A template with several views (``Template.all_views``) is matched view by view against the
same scene features (``match_views``); the transfer uses the view that matched best. Features
are those of the matcher's kind: the scene's from ``matcher.extract`` (or shared by the
caller), each view's from ``Template.features_for(matcher)`` (SIFT: the stored ones; XFeat:
cached beside them), so every matcher of ``perception.matching.MATCHERS`` runs the same path.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from perception.features import SceneFeatures, TemplateFeatures
from perception.grasp import Grasp
from perception.grasp_regions import chord_lengths, flagged_fraction, region_points
from perception.matching import make_matcher
from perception.matching.base import Matcher, MatchResult
from perception.matching.geometry import apply_h, local_jacobians, rotation_at


@dataclass(frozen=True)
class SceneGrasp:
    """A transferred grasp: ``grasp`` in scene pixels (its score = the ranking score)."""

    grasp: Grasp
    template_index: int  # index of the template grasp it came from
    network_score: float
    visibility: float = 1.0  # 1 - fraction of the rectangle on occluded windows
    support: float = 1.0  # (1 - blocked fraction of rectangle / finger footprints) ** power
    clear: bool = True  # blocked fraction within the strict bound (else a tight fallback)
    centring: float = 1.0  # 1 - (distance to the object's centre / its radius) ** 2, floored
    span: float = 1.0  # min(1, w / the object's width along the closing line), in the template
    straddles: bool = True  # span at least the transfer's ``min_span``: the jaws go beside it


def centring(mapped: Sequence[Grasp], M: np.ndarray, template_mask: np.ndarray,
             floor: float = 0.25, samples: int = 4000) -> np.ndarray:
    """Per mapped grasp, ``max(floor, 1 - (d / r) ** 2)``: ``d`` the distance of its centre
    from the object's centroid and ``r`` the object's largest centroid distance, both from the
    template mask's pixels mapped through ``M`` (the whole object, its hidden part included:
    the centre of mass a grasp should straddle, whatever the scene shows of it)."""
    ys, xs = np.nonzero(np.asarray(template_mask) > 0)
    if not len(mapped) or len(xs) < 3:
        return np.ones(len(mapped))
    step = max(1, len(xs) // samples)
    pts = apply_h(M, np.c_[xs[::step], ys[::step]].astype(float))
    centre = pts.mean(axis=0)
    radius = float(np.max(np.linalg.norm(pts - centre, axis=1)))
    if radius <= 0.0:
        return np.ones(len(mapped))
    d = np.linalg.norm(np.array([[g.x, g.y] for g in mapped]) - centre, axis=1)
    return np.maximum(floor, 1.0 - (d / radius) ** 2)


def spans(grasps: Sequence[Grasp], template_mask: np.ndarray) -> np.ndarray:
    """Per template grasp, ``min(1, w / chord)``: how much of the object's width along its
    closing line (``chord_lengths`` on the template mask) the rectangle spans; 1 where the
    line misses the mask. A rectangle narrower than the object puts its jaws on the object's
    top rather than beside it."""
    chord = chord_lengths(grasps, template_mask)
    w = np.array([g.w for g in grasps], float)
    return np.where(chord > 0, np.minimum(1.0, w / np.maximum(chord, 1e-9)), 1.0)


def _ranked(items: list[SceneGrasp]) -> list[SceneGrasp]:
    """Grasps that straddle the object first, then clear ones, each group best score first
    (template order breaks ties)."""
    return sorted(items, key=lambda s: (not s.straddles, not s.clear, -s.grasp.score,
                                        s.template_index))


def transfer_paper(grasps: Sequence[Grasp], result: MatchResult, template: TemplateFeatures,
                   scene: SceneFeatures, max_dist: float = 25.0) -> list[SceneGrasp]:
    """Eqs. (14)-(17): snap to the nearest inlier feature, take its scene match, add beta."""
    if not result.ok or not len(result.pairs) or not grasps:
        return []
    t_pts = template.pts[result.pairs[:, 0]].astype(float)
    s_pts = scene.pts[result.pairs[:, 1]].astype(float)
    out = []
    for i, g in enumerate(grasps):
        d = np.linalg.norm(t_pts - g.center, axis=1)
        k = int(np.argmin(d))
        if d[k] > max_dist:
            continue
        beta = rotation_at(result.M, t_pts[k])
        sx, sy = s_pts[k]
        out.append(SceneGrasp(Grasp(sx, sy, g.w, g.h, g.theta + beta, g.score), i, g.score))
    return _ranked(out)


def map_grasps(grasps: Sequence[Grasp], M: np.ndarray) -> list[Grasp]:
    """The rectangles mapped through ``M``: centres by M, axes by its local Jacobian."""
    if not grasps:
        return []
    p = np.array([[g.x, g.y] for g in grasps], float)
    th = np.array([g.theta for g in grasps], float)
    c, J = apply_h(M, p), local_jacobians(M, p)
    u = np.einsum("kij,kj->ki", J, np.c_[np.cos(th), np.sin(th)])
    v = np.einsum("kij,kj->ki", J, np.c_[-np.sin(th), np.cos(th)])
    nu, nv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
    ang = np.arctan2(u[:, 1], u[:, 0])
    return [Grasp(float(c[k, 0]), float(c[k, 1]), g.w * float(nu[k]), g.h * float(nv[k]),
                  float(ang[k]), g.score) for k, g in enumerate(grasps)]


def map_grasp(g: Grasp, M: np.ndarray) -> Grasp:
    """The rectangle ``g`` mapped through ``M`` (``map_grasps`` of one)."""
    return map_grasps([g], M)[0]


def transfer_plain(grasps: Sequence[Grasp], result: MatchResult) -> list[SceneGrasp]:
    """Every rectangle mapped through M, no occlusion reasoning, ranked by score."""
    if not result.ok:
        return []
    return _ranked([SceneGrasp(sg, i, g.score) for i, (g, sg)
                    in enumerate(zip(grasps, map_grasps(grasps, result.M), strict=True))])


def _window(corners: np.ndarray, shape: tuple[int, int],
            pad: int = 0) -> tuple[slice, slice, tuple]:
    """(row slice, col slice, (x0, y0)) of the image window holding ``corners`` (grown by
    ``pad`` px, clipped to the image)."""
    lo = np.clip(np.floor(corners.min(axis=0)).astype(int) - 1 - pad, 0, [shape[1], shape[0]])
    hi = np.clip(np.ceil(corners.max(axis=0)).astype(int) + 2 + pad, 0, [shape[1], shape[0]])
    return slice(lo[1], hi[1]), slice(lo[0], hi[0]), (int(lo[0]), int(lo[1]))


def target_surface_depth(depth: np.ndarray, pts: np.ndarray) -> float | None:
    """Median valid depth at the scene points ``pts`` (the target's visible surface)."""
    h, w = depth.shape[:2]
    ix = np.clip(np.round(pts[:, 0]).astype(int), 0, w - 1)
    iy = np.clip(np.round(pts[:, 1]).astype(int), 0, h - 1)
    z = depth[iy, ix]
    z = z[np.isfinite(z) & (z > 0)]
    return float(np.median(z)) if len(z) else None


def covered_fraction(result: MatchResult, scene: SceneFeatures, template_mask: np.ndarray,
                     depth: np.ndarray, margin: float = 0.015) -> float:
    """Fraction of the template's outline, mapped into the scene by ``result.M``, that lies in
    the matcher's occluded windows and whose depth is more than ``margin`` nearer the camera
    than the target's visible top surface (``target_surface_depth`` at the inliers): how much
    of the target something lies on (a tilted but visible part of it does not count)."""
    if not result.ok or not len(result.pairs):
        return 0.0
    depth = np.asarray(depth)
    top = target_surface_depth(depth, scene.pts[result.pairs[:, 1]])
    if top is None:
        return 0.0
    h, w = depth.shape[:2]
    src = (np.asarray(template_mask) > 0).astype(np.uint8) * 255
    outline = cv2.warpPerspective(src, result.M, (w, h), flags=cv2.INTER_NEAREST) > 0
    d = depth[outline]
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return 0.0
    covered = valid & (d < top - margin) & np.asarray(result.occluded)[outline]
    return float(covered.sum() / valid.sum())


def transfer_ours(grasps: Sequence[Grasp], result: MatchResult, scene: SceneFeatures,
                  template_shape: tuple[int, int], template_mask: np.ndarray | None = None,
                  scene_depth: np.ndarray | None = None, target_depth: float | None = None,
                  max_occluded: float = 0.15, finger_width: float | None = None,
                  depth_margin: float = 0.01, max_blocked: float = 0.1,
                  max_blocked_tight: float = 0.35, support_power: float = 4.0,
                  depth_confirms_windows: bool = True,
                  confirm_radius: int = 12, centre_floor: float | None = 0.25,
                  span_power: float | None = 1.0, min_span: float = 0.5
                  ) -> list[SceneGrasp]:
    """Map whole rectangles through M, reject occluded or depth-blocked ones, rank the rest.

    Visibility = 1 - the largest occluded fraction of the rectangle and of its two finger
    footprints (``finger_width`` px along the closing axis, default 15% of w, at least 3 px);
    a grasp is rejected above ``max_occluded``.

    ``template_mask`` (template pixels) bounds the region where occluded windows count; without
    it the whole template image is used. ``target_depth`` (metres, camera z of the target's
    top surface) defaults to the median scene depth at the inlier features. A grasp is
    clear when at most ``max_blocked`` of the valid pixels of its rectangle and of each finger
    footprint are nearer the camera than ``target_depth - depth_margin``; its support is
    (1 - that largest fraction) ** ``support_power``, which ranks grasps that graze an
    occluder below clear ones. Grasps blocked up to ``max_blocked_tight`` are kept after all
    clear ones ("tight": an occluder touches the outer part of a jaw's footprint, where a
    narrower opening or a nudge may still fit; the planner's collision check decides),
    so a target whose only free side is cramped still gets candidates; more is rejected.
    With depth and ``depth_confirms_windows``, an occluded window counts only within
    ``confirm_radius`` px of where the depth shows something above the target (seen from
    above, an occluder is nearer the camera; the radius covers an occluder's low edge), so
    textureless parts of the target that the window test marks occluded do not reject its
    grasps. Region fractions come from grid samples (``perception.grasp_regions``).
    With a ``template_mask`` the score is also multiplied by ``centring`` (floored at
    ``centre_floor``; None: off), so of two equally good grasps the one nearer the object's
    centre of mass comes first (an end grasp on a long box slips out as it is lifted), and
    by ``spans`` ** ``span_power`` (None: off), so a rectangle that spans the object's whole
    width comes before one whose jaws would come down on its top; one that spans less than
    ``min_span`` of it (not a grasp of the object at all) is ranked after all that do.
    """
    if not result.ok or not grasps:
        return []
    shape = scene.image_shape[:2]
    mapped = map_grasps(grasps, result.M)
    widths = [finger_width if finger_width is not None else max(3.0, 0.15 * sg.w)
              for sg in mapped]
    regions = region_points(mapped, widths)  # rectangle, jaw, jaw: (G, n, 2) each
    # All image-wide work happens in one window around every grasp, grown by the dilation
    # radius so that the window's border cannot change any grasp pixel's result.
    rows, cols, origin = _window(np.vstack([p.reshape(-1, 2) for p in regions]), shape,
                                 pad=confirm_radius + 1)
    x0, y0 = origin
    win = (rows.stop - rows.start, cols.stop - cols.start)
    src = (np.full(template_shape[:2], 255, np.uint8) if template_mask is None
           else (np.asarray(template_mask) > 0).astype(np.uint8) * 255)
    to_win = np.array([[1.0, 0, -x0], [0, 1, -y0], [0, 0, 1]]) @ result.M
    region = cv2.warpPerspective(src, to_win, (win[1], win[0]), flags=cv2.INTER_NEAREST) > 0
    occluded = result.occluded[rows, cols] & region
    depth = None if scene_depth is None else np.asarray(scene_depth)
    if depth is not None and target_depth is None and len(result.pairs):
        target_depth = target_surface_depth(depth, scene.pts[result.pairs[:, 1]])
    use_depth = depth is not None and target_depth is not None
    blocked = np.zeros(len(mapped))
    if use_depth:
        d = depth[rows, cols].astype(float)
        valid = np.isfinite(d) & (d > 0)
        higher = (d < target_depth - depth_margin) & valid
        if depth_confirms_windows:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * confirm_radius + 1,) * 2)
            occluded = occluded & (cv2.dilate(higher.astype(np.uint8), k) > 0)
        blocked = np.max([flagged_fraction(higher, p, origin, valid)[0] for p in regions],
                         axis=0)
    occ = np.max([flagged_fraction(occluded, p, origin)[0] for p in regions], axis=0)
    rect = regions[0]
    in_image = np.any((rect[..., 0] >= 0) & (rect[..., 0] < shape[1]) & (rect[..., 1] >= 0)
                      & (rect[..., 1] < shape[0]), axis=1)
    keep = in_image & (occ <= max_occluded) & (blocked <= max_blocked_tight)
    centred = (np.ones(len(mapped)) if template_mask is None or centre_floor is None
               else centring(mapped, result.M, template_mask, centre_floor))
    spanned = (np.ones(len(mapped)) if template_mask is None or span_power is None
               else spans(grasps, template_mask))
    out = []
    for i in np.flatnonzero(keep):
        g, vis = grasps[i], 1.0 - float(occ[i])
        support = (1.0 - float(blocked[i])) ** support_power
        c, sp = float(centred[i]), float(spanned[i])
        factor = vis * support * c * (sp ** span_power if span_power is not None else 1.0)
        out.append(SceneGrasp(mapped[i].with_score(g.score * factor), int(i), g.score, vis,
                              support, clear=bool(blocked[i] <= max_blocked), centring=c,
                              span=sp, straddles=span_power is None or sp >= min_span))
    return _ranked(out)


NO_GRASP = "no_transferable_grasp"
# The paper compares its matcher with "original SIFT" under the same eqs. (14)-(17) transfer;
# ``plain`` (no occlusion reasoning at all) stays available as a weaker baseline.
# Every other matcher (xfeat, xfeat+lg: the ``ours`` pipeline on other features) uses ``ours``.
DEFAULT_TRANSFER = {"sift": "paper", "paper": "paper", "ours": "ours"}


# Views whose full match is estimated, best ratio-test match counts first. The ratio test is
# per template feature, so every view's initial matches cost one descriptor search (no extra
# scene SIFT); the count ranks views by how much of each is visible, and estimating the
# runner-up too covers a roll halfway between two views (both see half the visible side).
VIEWS_ESTIMATED = 2


def template_views(template) -> list:
    """``template.all_views`` (primary first); any object without views is its own one."""
    return getattr(template, "all_views", None) or [template]


def view_features(view, matcher: Matcher) -> TemplateFeatures:
    """``view``'s features of the kind ``matcher`` reads (``Template.features_for``); an
    object without ``features_for`` offers its ``features``."""
    features_for = getattr(view, "features_for", None)
    return features_for(matcher) if features_for is not None else view.features


def match_views(template, scene: SceneFeatures, matcher: Matcher,
                n_estimate: int = VIEWS_ESTIMATED) -> tuple[int, MatchResult]:
    """(view index, result): the views of ``template`` (primary first; any object without
    ``all_views`` is one view) ranked by their initial ratio-test matches against the shared
    ``scene`` features and matched in full in that order: the ``n_estimate`` best, then more
    only while none is accepted and the next view still has ``min_inliers`` initial matches
    (fewer could not make an accepted match). The accepted result with the most inliers
    wins (the best-ranked view's failure when none is). ``diagnostics`` gain ``view`` and
    ``views_tried`` (views matched in full)."""
    views = template_views(template)
    feats = [view_features(v, matcher) for v in views]
    if len(views) == 1:
        res = matcher.match(feats[0], scene)
        res.diagnostics.update(view=0, views_tried=1)
        return 0, res
    initial = [matcher.initial_matches(f, scene) for f in feats]
    order = sorted(range(len(views)), key=lambda i: (-len(initial[i]), i))
    results: dict[int, MatchResult] = {}
    for i in order:
        accepted = any(r.ok for r in results.values())
        if results and (len(results) >= n_estimate and accepted
                        or not accepted and len(initial[i]) < matcher.min_inliers):
            break
        results[i] = matcher.match(feats[i], scene, initial[i])
    accepted = [i for i in results if results[i].ok]
    best = max(accepted, key=lambda i: results[i].n_inliers) if accepted else order[0]
    results[best].diagnostics.update(view=best, views_tried=len(results))
    return best, results[best]


@dataclass
class Detection:
    """Matching + transfer of one template in one scene: ``grasps`` best first; ``reason`` is
    None on success, else a failure tag (the matcher's, or ``no_transferable_grasp``)."""

    match: MatchResult
    grasps: list[SceneGrasp]
    template_features: TemplateFeatures
    scene_features: SceneFeatures
    reason: str | None
    view: int = 0  # index into the template's ``all_views`` of the view that matched


def matched_view(template, det: Detection):
    """The view of ``template`` that ``det`` matched."""
    return template_views(template)[det.view]


def detect(template, scene_image: np.ndarray, scene_depth: np.ndarray | None = None,
           matcher: str | Matcher = "ours", scene_features: SceneFeatures | None = None,
           method: str | None = None, **transfer_kw) -> Detection:
    """Find ``template`` (a ``templates.Template``, any of its views) in the scene and
    transfer the grasps of the view that matched best (``match_views``).

    ``scene_features`` (of the matcher's kind) lets callers share one extraction between
    templates; by default ``matcher.extract(scene_image)``. ``method`` is the transfer
    (``"plain"``, ``"paper"`` or ``"ours"``), by default ``DEFAULT_TRANSFER``.
    """
    m = make_matcher(matcher) if isinstance(matcher, str) else matcher
    fs = scene_features if scene_features is not None else m.extract(scene_image)
    k, res = match_views(template, fs, m)
    template = template_views(template)[k]
    tf = view_features(template, m)
    if not res.ok:
        return Detection(res, [], tf, fs, res.reason, k)
    method = method or DEFAULT_TRANSFER.get(m.name, "ours")
    if method == "plain":
        grasps = transfer_plain(template.grasps, res)
    elif method == "ours":
        grasps = transfer_ours(template.grasps, res, fs, template.image.shape[:2],
                               template.mask, scene_depth, **transfer_kw)
    elif method == "paper":
        grasps = transfer_paper(template.grasps, res, tf, fs, **transfer_kw)
    else:
        raise ValueError(f"unknown transfer method {method!r} (plain, paper or ours)")
    return Detection(res, grasps, tf, fs, None if grasps else NO_GRASP, k)
