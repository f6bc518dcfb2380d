"""Template-to-scene matching behind one interface (see ``base.Matcher``).

``make_matcher("sift" | "paper" | "ours", **params)`` builds a matcher; every matcher returns a
``MatchResult`` (M 3x3 or None, inlier pairs, occluded-window mask, diagnostics with ``reason``).
"""

from __future__ import annotations

from perception.matching.base import (
    IMPLAUSIBLE,
    NO_FEATURES,
    TARGET_ABSENT,
    TOO_FEW_MATCHES,
    Matcher,
    MatchResult,
)
from perception.matching.geometry import corner_error
from perception.matching.matchers import OursMatcher, PaperMatcher, SiftMatcher

MATCHERS: dict[str, type[Matcher]] = {"sift": SiftMatcher, "paper": PaperMatcher,
                                      "ours": OursMatcher}


def make_matcher(name: str, **params) -> Matcher:
    """The matcher called ``name`` with its default (or the given) parameters."""
    try:
        cls = MATCHERS[name]
    except KeyError:
        raise ValueError(f"unknown matcher {name!r}; choose from {sorted(MATCHERS)}") from None
    return cls(**params)


__all__ = ["IMPLAUSIBLE", "MATCHERS", "NO_FEATURES", "TARGET_ABSENT", "TOO_FEW_MATCHES",
           "Matcher", "MatchResult", "corner_error", "make_matcher"]
