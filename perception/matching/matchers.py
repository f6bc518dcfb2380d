"""The three matchers: ``sift`` (baseline), ``paper`` (Ye et al. 2021) and ``ours``."""

from __future__ import annotations

import cv2
import numpy as np

from perception.features import SceneFeatures, TemplateFeatures
from perception.matching import filters, guided
from perception.matching.base import IMPLAUSIBLE, TARGET_ABSENT, Matcher, MatchResult
from perception.matching.geometry import apply_h, horizon_crossing, implausibility


class SiftMatcher(Matcher):
    """The paper's "original SIFT": ratio test + ``cv2.findHomography`` RANSAC."""

    name = "sift"

    def __init__(self, ransac_thresh: float = 3.0, **kw) -> None:
        super().__init__(**kw)
        self.ransac_thresh = ransac_thresh

    def _estimate(self, template, scene, pairs, diag) -> MatchResult:
        src, dst = template.pts[pairs[:, 0]], scene.pts[pairs[:, 1]]
        cv2.setRNGSeed(self.seed)
        M, mask = cv2.findHomography(src, dst, cv2.RANSAC, self.ransac_thresh)
        inl = np.zeros(len(pairs), bool) if mask is None else mask.ravel().astype(bool)
        return self._accept(M, pairs, inl, diag, np.zeros(scene.image_shape[:2], bool))


class _WindowedMatcher(Matcher):
    """Improved SIFT shared by ``paper`` and ``ours``: crop both images to the initial
    matches' region and (``rematch``) ratio-match again inside the crops, whose ratio test
    sees fewer distractors, else just keep the initial matches inside both crops; then the
    sliding-window occlusion test on the shared scene features (no re-extraction)."""

    def __init__(self, window: int = 48, stride: int = 24, min_window_matches: int = 2,
                 crop_quantile: float = 0.0, crop_margin: float = 0.0,
                 rematch: bool = True, ransac_thresh: float = 3.0, **kw) -> None:
        super().__init__(**kw)
        self.window, self.stride = window, stride
        self.rematch = rematch
        self.min_window_matches = min_window_matches
        self.crop_quantile, self.crop_margin = crop_quantile, crop_margin
        self.ransac_thresh = ransac_thresh

    def _crop(self, template: TemplateFeatures, scene: SceneFeatures, pairs: np.ndarray,
              diag: dict) -> tuple[np.ndarray, filters.Box]:
        """Returns (pairs inside both crops, the scene crop box)."""
        q, m = self.crop_quantile, self.crop_margin
        t_box = filters.match_box(template.pts[pairs[:, 0]], template.image_shape, m, q)
        s_box = filters.match_box(scene.pts[pairs[:, 1]], scene.image_shape, m, q)
        if self.rematch:
            t_idx = np.flatnonzero(filters.in_box(template.pts, t_box))
            s_idx = np.flatnonzero(filters.in_box(scene.pts, s_box))
            sub = self.pair_match(template.subset(t_idx), scene.subset(s_idx))
            crop_pairs = np.c_[t_idx[sub[:, 0]], s_idx[sub[:, 1]]] if len(sub) else sub
        else:
            inside = (filters.in_box(template.pts[pairs[:, 0]], t_box)
                      & filters.in_box(scene.pts[pairs[:, 1]], s_box))
            crop_pairs = pairs[inside]
        diag.update(template_crop=list(t_box), scene_crop=list(s_box),
                    crop_matches=len(crop_pairs))
        return crop_pairs, s_box

    def _windows(self, scene: SceneFeatures, pairs: np.ndarray, s_box: filters.Box,
                 diag: dict) -> tuple[np.ndarray, np.ndarray]:
        """Returns (pairs in non-occluded windows, occluded mask in scene pixels)."""
        keep, occluded, n_occ = filters.window_test(
            scene.pts[pairs[:, 1]], s_box, scene.image_shape, self.window, self.stride,
            self.min_window_matches)
        diag.update(occluded_windows=n_occ, after_windows=int(keep.sum()))
        return pairs[keep], occluded


class PaperMatcher(_WindowedMatcher):
    """Ye et al.: improved SIFT, then improved RANSAC (crossing-line removal + 4-point RANSAC
    with few iterations, 5 by default, refit on the consensus set)."""

    name = "paper"

    def __init__(self, iterations: int = 5, **kw) -> None:
        super().__init__(**kw)
        self.iterations = iterations

    def _estimate(self, template, scene, pairs, diag) -> MatchResult:
        pairs, s_box = self._crop(template, scene, pairs, diag)
        pairs, occluded = self._windows(scene, pairs, s_box, diag)
        if len(pairs) < 4:
            return self._fail(TARGET_ABSENT, diag, occluded)
        src, dst = template.pts[pairs[:, 0]], scene.pts[pairs[:, 1]]
        kept = filters.remove_crossings(src, dst, template.image_shape[1])
        diag["after_crossings"] = len(kept)
        pairs, src, dst = pairs[kept], src[kept], dst[kept]
        M, inl = filters.few_iteration_ransac(src, dst, self.iterations, self.ransac_thresh,
                                              self.seed)
        return self._accept(M, pairs, inl, diag, occluded)


class OursMatcher(_WindowedMatcher):
    """Crop, orientation/scale Hough vote, window test, guided matching (``guided``, when
    fewer than ``guide_below`` matches survive: the template features the global ratio test
    lost, looked up near where the surviving matches put them; ``perception.matching.guided``),
    MAGSAC++, plausibility check; the occluded-window mask is recomputed from the final
    inliers. ``vote=False`` skips the vote (features without keypoint orientation/scale);
    ``guide_max_dist`` / ``guide_max_angle_deg`` bound guided matching's descriptor distance
    and orientation change (defaults: SIFT's, ``perception.matching.guided``).
    ``affine_fallback``: where the homography is implausible over its inliers, or puts the
    horizon inside the template (so its outline folds over), an affine model is fitted to
    the same matches instead (a small or curved matched region -- a can's label -- leaves
    the homography's perspective unconstrained); on by default. ``affine_on_horizon=False``
    keeps a homography that is plausible over its inliers even where its horizon crosses
    the template."""

    name = "ours"

    def __init__(self, angle_bin_deg: float = 20.0, scale_bin: float = 1.5,
                 max_iters: int = 2000, confidence: float = 0.999,
                 crop_quantile: float = 0.02, crop_margin: float = 48.0,
                 rematch: bool = False, plausibility: dict | None = None,
                 guided: bool = True, guide_radii: tuple[float, float] = (12.0, 4.0),
                 guide_below: int = 40, vote: bool = True,
                 guide_max_dist: float = guided.MAX_DESCRIPTOR_DIST,
                 guide_max_angle_deg: float = guided.MAX_ANGLE_DEG,
                 affine_fallback: bool = True, affine_on_horizon: bool = True,
                 **kw) -> None:
        super().__init__(crop_quantile=crop_quantile, crop_margin=crop_margin,
                         rematch=rematch, **kw)
        self.angle_bin_deg, self.scale_bin = angle_bin_deg, scale_bin
        self.max_iters, self.confidence = max_iters, confidence
        self.plausibility = plausibility or {}
        self.guided, self.guide_radii, self.guide_below = guided, guide_radii, guide_below
        self.vote = vote
        self.guide_max_dist, self.guide_max_angle_deg = guide_max_dist, guide_max_angle_deg
        self.affine_fallback, self.affine_on_horizon = affine_fallback, affine_on_horizon

    def _magsac(self, src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray | None,
                                                                  np.ndarray | None]:
        cv2.setRNGSeed(self.seed)
        return cv2.findHomography(src, dst, cv2.USAC_MAGSAC, self.ransac_thresh,
                                  maxIters=self.max_iters, confidence=self.confidence)

    def _guide(self, template, scene, seeds: np.ndarray, diag: dict) -> np.ndarray:
        """Seeds plus the guided matches: a coarse map from the seeds (a homography when
        there are ``min_inliers`` of them, else a similarity), a wide lookup around it, a
        homography on what it found, then a tight lookup around that."""
        rot = guided.seed_rotation_deg(template, scene, seeds)
        M = None
        if len(seeds) >= self.min_inliers:
            M, _ = self._magsac(template.pts[seeds[:, 0]], scene.pts[seeds[:, 1]])
        if M is None:
            M = guided.similarity_guide(template, scene, seeds, seed=self.seed)
        found = np.zeros((0, 2), np.int64)
        for k, radius in enumerate(self.guide_radii):
            if M is None:
                break
            found = guided.guided_matches(template, scene, M, rot, radius,
                                          self.guide_max_dist, self.guide_max_angle_deg)
            if k + 1 < len(self.guide_radii):  # the last lookup's map is the final estimate
                M = (self._magsac(template.pts[found[:, 0]], scene.pts[found[:, 1]])[0]
                     if len(found) >= 4 else None)
        diag["guided"] = len(found)
        return guided.union_pairs(found, seeds)

    def _checked(self, M: np.ndarray, inl: np.ndarray, src: np.ndarray, dst: np.ndarray,
                 shape: tuple[int, int], diag: dict
                 ) -> tuple[np.ndarray, np.ndarray, str | None]:
        """(model, inliers, why it is implausible or None): the homography ``M``, or with
        ``affine_fallback`` the affine model that replaces an implausible one."""
        def inlier_box(kept: np.ndarray) -> filters.Box:
            return filters.match_box(src[kept] if kept.any() else src, shape)

        why = implausibility(M, inlier_box(inl), **self.plausibility)
        if not self.affine_fallback:
            return M, inl, why
        if why is None and self.affine_on_horizon:
            h, w = shape
            why = horizon_crossing(M, (0.0, 0.0, w - 1.0, h - 1.0))
        if why is None:
            return M, inl, None
        cv2.setRNGSeed(self.seed)
        A, mask = cv2.estimateAffine2D(src, dst, method=cv2.RANSAC,
                                       ransacReprojThreshold=self.ransac_thresh,
                                       maxIters=self.max_iters, confidence=self.confidence)
        if A is None or mask is None:
            return M, inl, why
        affine = np.vstack([A, [0.0, 0.0, 1.0]])
        a_inl = mask.ravel().astype(bool)
        if implausibility(affine, inlier_box(a_inl), **self.plausibility) is not None:
            return M, inl, why
        diag.update(model="affine", homography_rejected=why)
        return affine, a_inl, None

    def _estimate(self, template, scene, pairs, diag) -> MatchResult:
        pairs, s_box = self._crop(template, scene, pairs, diag)
        t, s = pairs[:, 0], pairs[:, 1]
        kept = (filters.orientation_scale_vote(
            template.angles[t], scene.angles[s], template.sizes[t], scene.sizes[s],
            self.angle_bin_deg, float(np.log(self.scale_bin))) if self.vote
            else np.arange(len(pairs)))
        diag["after_vote"] = len(kept)
        # Guided matching needs only a few seeds; without it RANSAC needs min_inliers.
        need = 4 if self.guided else max(4, self.min_inliers)
        if len(kept) < need:  # no consistent group: skip the windows
            return self._fail(TARGET_ABSENT, diag, np.zeros(scene.image_shape[:2], bool))
        voted = pairs[kept]
        pairs, occluded = self._windows(scene, voted, s_box, diag)
        if self.guided and len(pairs) < self.guide_below:
            pairs = self._guide(template, scene, pairs if len(pairs) >= 4 else voted, diag)
        if len(pairs) < max(4, self.min_inliers):
            return self._fail(TARGET_ABSENT, diag, occluded)
        src, dst = template.pts[pairs[:, 0]], scene.pts[pairs[:, 1]]
        M, mask = self._magsac(src, dst)
        if M is None or mask is None:
            return self._fail(TARGET_ABSENT, diag, occluded)
        M, inl, why = self._checked(M, mask.ravel().astype(bool), src, dst,
                                    template.image_shape, diag)
        if why is not None:
            diag["implausible"] = why
            return self._fail(IMPLAUSIBLE, diag, occluded)
        # Occlusion mask from the verified inliers only (no mismatch can fake visibility),
        # over the whole mapped template, not just the crop: the crop hugs the visible part.
        h, w = template.image_shape
        outline = apply_h(M, np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]]))
        full = filters.match_box(np.r_[outline, [s_box[:2], s_box[2:]]], scene.image_shape)
        _, occluded, diag["occluded_windows"] = filters.window_test(
            dst[inl], full, scene.image_shape, self.window, self.stride,
            self.min_window_matches)
        return self._accept(M, pairs, inl, diag, occluded)
