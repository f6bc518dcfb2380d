"""Template-to-scene matching behind one interface (see ``base.Matcher``).

``make_matcher("sift" | "paper" | "ours" | "xfeat" | "xfeat+lg", **params)`` builds a matcher;
every matcher returns a ``MatchResult`` (M 3x3 or None, inlier pairs, occluded-window mask,
diagnostics with ``reason``). ``xfeat`` and ``xfeat+lg`` need the optional ``learned`` extra
(``pip install -e '.[learned]'``): without it they raise ``MissingExtraError`` (an
``InputError``); torch and XFeat are imported only when one is built.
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
from perception.matching.xfeat import LighterGlueMatcher, MissingExtraError, XFeatMatcher

MATCHERS: dict[str, type[Matcher]] = {"sift": SiftMatcher, "paper": PaperMatcher,
                                      "ours": OursMatcher, "xfeat": XFeatMatcher,
                                      "xfeat+lg": LighterGlueMatcher}


def make_matcher(name: str, **params) -> Matcher:
    """The matcher called ``name`` with its default (or the given) parameters."""
    try:
        cls = MATCHERS[name]
    except KeyError:
        raise ValueError(f"unknown matcher {name!r}; choose from {sorted(MATCHERS)}") from None
    return cls(**params)


__all__ = ["IMPLAUSIBLE", "MATCHERS", "NO_FEATURES", "TARGET_ABSENT", "TOO_FEW_MATCHES",
           "Matcher", "MatchResult", "MissingExtraError", "corner_error", "make_matcher"]
