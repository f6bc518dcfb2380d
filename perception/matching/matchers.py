"""The three matchers: ``sift`` (baseline), ``paper`` (Ye et al. 2021) and ``ours``."""

from __future__ import annotations

import cv2
import numpy as np

from perception.features import SceneFeatures, TemplateFeatures, ratio_match
from perception.matching import filters
from perception.matching.base import IMPLAUSIBLE, TARGET_ABSENT, Matcher, MatchResult
from perception.matching.geometry import apply_h, implausibility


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
            sub = ratio_match(template.subset(t_idx), scene.subset(s_idx), self.ratio,
                              self.descriptor_matcher)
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
    """Crop, orientation/scale Hough vote, window test, MAGSAC++, plausibility check; the
    occluded-window mask is recomputed from the final inliers."""

    name = "ours"

    def __init__(self, angle_bin_deg: float = 20.0, scale_bin: float = 1.5,
                 max_iters: int = 2000, confidence: float = 0.999,
                 crop_quantile: float = 0.02, crop_margin: float = 48.0,
                 rematch: bool = False, plausibility: dict | None = None, **kw) -> None:
        super().__init__(crop_quantile=crop_quantile, crop_margin=crop_margin,
                         rematch=rematch, **kw)
        self.angle_bin_deg, self.scale_bin = angle_bin_deg, scale_bin
        self.max_iters, self.confidence = max_iters, confidence
        self.plausibility = plausibility or {}

    def _estimate(self, template, scene, pairs, diag) -> MatchResult:
        pairs, s_box = self._crop(template, scene, pairs, diag)
        t, s = pairs[:, 0], pairs[:, 1]
        kept = filters.orientation_scale_vote(
            template.angles[t], scene.angles[s], template.sizes[t], scene.sizes[s],
            self.angle_bin_deg, float(np.log(self.scale_bin)))
        diag["after_vote"] = len(kept)
        if len(kept) < max(4, self.min_inliers):  # no consistent group: skip the windows
            return self._fail(TARGET_ABSENT, diag, np.zeros(scene.image_shape[:2], bool))
        pairs, occluded = self._windows(scene, pairs[kept], s_box, diag)
        if len(pairs) < max(4, self.min_inliers):
            return self._fail(TARGET_ABSENT, diag, occluded)
        src, dst = template.pts[pairs[:, 0]], scene.pts[pairs[:, 1]]
        cv2.setRNGSeed(self.seed)
        M, mask = cv2.findHomography(src, dst, cv2.USAC_MAGSAC, self.ransac_thresh,
                                     maxIters=self.max_iters, confidence=self.confidence)
        if M is None or mask is None:
            return self._fail(TARGET_ABSENT, diag, occluded)
        inl = mask.ravel().astype(bool)
        box = filters.match_box(src[inl] if inl.any() else src, template.image_shape)
        why = implausibility(M, box, **self.plausibility)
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
