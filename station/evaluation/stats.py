"""Success rates, Wilson score intervals and visible-fraction bins."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from itertools import pairwise

Z95 = 1.959963984540054  # two-sided 95% normal quantile
DEFAULT_BIN_EDGES = (0.0, 0.3, 0.5, 0.7, 0.9, 1.0)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion (``None`` when ``n == 0``)."""
    if n <= 0:
        return None
    if not 0 <= successes <= n:
        raise ValueError(f"successes {successes} not in [0, {n}]")
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def rate(values: Iterable[bool | None]) -> tuple[int, int]:
    """(successes, n) over the values that are not ``None``."""
    known = [bool(v) for v in values if v is not None]
    return sum(known), len(known)


def mean(values: Iterable[float | None]) -> float | None:
    """Mean of the values that are not ``None`` (``None`` if there are none)."""
    known = [float(v) for v in values if v is not None]
    return sum(known) / len(known) if known else None


def format_edge(x: float) -> str:
    """``0.3`` -> ``"0.3"``, ``1`` -> ``"1.0"``: at least one decimal."""
    text = f"{x:g}"
    return text if "." in text or "e" in text else f"{text}.0"


def bin_labels(edges: Sequence[float] = DEFAULT_BIN_EDGES) -> list[str]:
    """Labels like ``"0.3-0.5"`` of the bins between consecutive edges."""
    return [f"{format_edge(lo)}-{format_edge(hi)}" for lo, hi in pairwise(edges)]


def bin_index(value: float, edges: Sequence[float] = DEFAULT_BIN_EDGES) -> int:
    """The bin of ``value``: ``[lo, hi)``, the last bin closed; outside values go to the ends."""
    if len(edges) < 2 or any(b <= a for a, b in pairwise(edges)):
        raise ValueError(f"bin edges must increase: {edges}")
    for i, hi in enumerate(edges[1:-1]):
        if value < hi:
            return i
    return len(edges) - 2
