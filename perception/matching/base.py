"""The matcher interface: ``Matcher.match(template, scene) -> MatchResult``."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from perception.features import Features, SceneFeatures, TemplateFeatures, extract, ratio_match

# Failure tags (``MatchResult.reason``)
NO_FEATURES = "no_features"
TOO_FEW_MATCHES = "too_few_matches"
TARGET_ABSENT = "target_absent"
IMPLAUSIBLE = "implausible_homography"


@dataclass
class MatchResult:
    """Outcome of matching one template against one scene.

    ``M`` maps template pixels to scene pixels (None on failure); ``pairs`` (K,2) are the inlier
    (template idx, scene idx) feature pairs; ``occluded`` is a bool mask in scene pixels of the
    windows judged occluded; ``diagnostics`` holds counts, timings and ``reason``.
    """

    M: np.ndarray | None
    pairs: np.ndarray
    occluded: np.ndarray
    diagnostics: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.M is not None

    @property
    def reason(self) -> str | None:
        return self.diagnostics.get("reason")

    @property
    def n_inliers(self) -> int:
        return int(len(self.pairs))


class Matcher:
    """Base class: shared ratio matching and result bookkeeping; subclasses implement
    :meth:`_estimate` on the initial (template idx, scene idx) ratio-test matches.

    ``feature_kind`` / ``feature_key`` name the features the matcher reads (``Features.kind``;
    the key also versions cached copies) and :meth:`extract` computes them; a learned matcher
    overrides these, :meth:`extract_template` and :meth:`pair_match` (the descriptor
    matching)."""

    name = "base"
    feature_kind = "sift"
    feature_key = "sift"

    def __init__(self, ratio: float = 0.75, descriptor_matcher: str = "bf",
                 min_inliers: int = 8, seed: int = 0) -> None:
        self.ratio = ratio
        self.descriptor_matcher = descriptor_matcher
        self.min_inliers = min_inliers
        self.seed = seed

    @classmethod
    def check_available(cls) -> None:
        """Raise ``InputError`` (``MissingExtraError``, naming the install command) when an
        optional dependency the matcher needs is missing; SIFT's matchers need none."""

    def extract(self, image: np.ndarray, mask: np.ndarray | None = None) -> Features:
        """This matcher's features of ``image`` (SIFT; ``mask`` nonzero = where to detect)."""
        return extract(image, mask)

    def extract_template(self, image: np.ndarray, mask: np.ndarray | None = None) -> Features:
        """Features of a template image (what ``Template.features_for`` caches): those of
        :meth:`extract` unless a matcher needs more on the template side."""
        return self.extract(image, mask)

    def pair_match(self, a: Features, b: Features) -> np.ndarray:
        """Descriptor matches (a idx, b idx) of ``a`` to ``b``: Lowe's ratio test for SIFT."""
        return ratio_match(a, b, self.ratio, self.descriptor_matcher)

    def initial_matches(self, template: TemplateFeatures, scene: SceneFeatures) -> np.ndarray:
        """The (template idx, scene idx) pairs that :meth:`match` starts from."""
        self._check_kind(template, scene)
        return self.pair_match(template, scene)

    def _check_kind(self, *features: Features) -> None:
        kinds = {getattr(f, "kind", "sift") for f in features}
        if kinds != {self.feature_kind}:
            raise ValueError(f"matcher {self.name!r} reads {self.feature_kind!r} features, got "
                             f"{sorted(kinds)} (make them with its extract())")

    def match(self, template: TemplateFeatures, scene: SceneFeatures,
              pairs: np.ndarray | None = None) -> MatchResult:
        """Estimate the template->scene homography; never raises on bad data, sets a reason.
        ``pairs`` = precomputed :meth:`initial_matches` (else computed here)."""
        t0 = time.perf_counter()
        self._check_kind(template, scene)
        diag: dict = {"matcher": self.name, "template_features": len(template),
                      "scene_features": len(scene), "reason": None}
        empty = np.zeros(scene.image_shape[:2], dtype=bool)
        if len(template) < 4 or len(scene) < 4:
            result = self._fail(NO_FEATURES, diag, empty)
        else:
            if pairs is None:
                pairs = self.initial_matches(template, scene)
            diag["matches"] = len(pairs)
            if len(pairs) < 4:
                result = self._fail(TOO_FEW_MATCHES, diag, empty)
            else:
                result = self._estimate(template, scene, pairs, diag)
        result.diagnostics["inliers"] = result.n_inliers
        result.diagnostics["time_ms"] = 1e3 * (time.perf_counter() - t0)
        return result

    def _estimate(self, template: TemplateFeatures, scene: SceneFeatures, pairs: np.ndarray,
                  diag: dict) -> MatchResult:
        raise NotImplementedError

    @staticmethod
    def _fail(reason: str, diag: dict, occluded: np.ndarray) -> MatchResult:
        diag["reason"] = reason
        return MatchResult(None, np.zeros((0, 2), dtype=np.int64), occluded, diag)

    def _accept(self, M: np.ndarray | None, pairs: np.ndarray, inliers: np.ndarray,
                diag: dict, occluded: np.ndarray) -> MatchResult:
        """Success when ``M`` exists with at least ``min_inliers`` inliers."""
        if M is None or int(inliers.sum()) < self.min_inliers:
            return self._fail(TARGET_ABSENT, diag, occluded)
        return MatchResult(np.asarray(M, dtype=float) / M[2, 2], pairs[inliers], occluded, diag)
