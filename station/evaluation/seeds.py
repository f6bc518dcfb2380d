"""Episode seeds, visible-fraction targets and the job list, all derived from the batch seed.

Episode ``index`` of a batch with seed ``S`` gets
``SeedSequence(S, spawn_key=(index,)).generate_state(1)[0]`` (a uint32), independent of the
number of episodes, the methods and the workers, so every method sees the same scene at a given
index and a grown batch keeps its first episodes. The visible-fraction target is drawn uniformly
from the range with a separate stream of that seed, so it does not correlate with the episode's
own first random draws.

Splits: ``dev`` seeds lie in ``0..9999`` (for tuning), ``test`` seeds from ``1_000_000`` on
(held out: never looked at while tuning). ``split_seed(split, k)`` is the ``k``-th seed of a
split; an episode's seed is its batch-seeded uint32 folded into the split (default ``test``):
``split_seed(split, uint32 % size)`` (dev: size 10000, test: 2**31); ``split=None`` keeps the
raw uint32 (the derivation before splits existed).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

_VISIBLE_STREAM = 1
SPLITS = {"dev": (0, 10_000), "test": (1_000_000, 2**31)}  # split: (first seed, size)
DERIVATION = ("raw = SeedSequence(S, spawn_key=(index,)).generate_state(1, uint32)[0]; "
              "episode_seed = first + raw % size of the split (dev: 0, 10000; "
              "test: 1000000, 2**31); visible_target = lo + (hi - lo) * "
              "default_rng(SeedSequence(episode_seed, spawn_key=(1,))).random()")


@dataclass(frozen=True)
class Job:
    """One (method, index) episode to run."""

    method: str
    index: int
    seed: int
    visible_target: float
    scene_family: str | None = None  # None: the scenario's scene family
    scene_cache: str | None = None  # folder of scenes shared by the methods (scene_cache.py)
    params: dict | None = None  # fields of the episode config (EvaluationConfig.params)

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict form (what is sent to a worker)."""
        return asdict(self)


def check_split(split: str) -> str:
    """``split`` if it is known; InputError naming the choices otherwise."""
    if split not in SPLITS:
        from core.errors import InputError

        raise InputError(f"unknown split {split!r}; choose from {', '.join(SPLITS)}")
    return split


def split_seed(split: str, k: int) -> int:
    """The ``k``-th seed (k >= 0) of ``split``: dev ``k`` (k < 10000), test ``1_000_000 + k``."""
    first, size = SPLITS[check_split(split)]
    if not 0 <= k < size:
        from core.errors import InputError

        raise InputError(f"split {split}: index {k} outside 0..{size - 1}")
    return first + int(k)


def split_of(seed: int) -> str | None:
    """The split a seed belongs to (None: neither)."""
    return next((name for name, (first, size) in SPLITS.items()
                 if first <= seed < first + size), None)


def episode_seed(batch_seed: int, index: int, split: str | None = "test") -> int:
    """The seed of episode ``index`` in a batch seeded with ``batch_seed``, folded into
    ``split`` (None: the raw uint32)."""
    sequence = np.random.SeedSequence(int(batch_seed), spawn_key=(int(index),))
    raw = int(sequence.generate_state(1, np.uint32)[0])
    if split is None:
        return raw
    return split_seed(split, raw % SPLITS[check_split(split)][1])


def visible_target(seed: int, visible: tuple[float, float]) -> float:
    """The visible fraction an episode with ``seed`` asks the scene generator for."""
    lo, hi = visible
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(_VISIBLE_STREAM,)))
    return float(lo + (hi - lo) * rng.random())


def job_list(batch_seed: int, episodes: int, methods: tuple[str, ...],
             visible: tuple[float, float], split: str | None = "test",
             scenes: str | None = None) -> list[Job]:
    """All jobs, index-major (every method of episode 0, then of episode 1, ...); ``scenes``
    names the scene family of every episode (None: the scenario's)."""
    jobs = []
    for index in range(episodes):
        seed = episode_seed(batch_seed, index, split)
        target = visible_target(seed, visible)
        jobs.extend(Job(method, index, seed, target, scenes) for method in methods)
    return jobs


def seed_table(batch_seed: int, episodes: int, visible: tuple[float, float],
               split: str | None = "test") -> dict[str, Any]:
    """The seeds block of ``config.json``: batch seed, split, derivation and per-index
    seeds/targets."""
    seeds = [episode_seed(batch_seed, i, split) for i in range(episodes)]
    return {"seed": int(batch_seed), "split": split,
            "derivation": DERIVATION if split else "episode_seed = raw (no split)",
            "episode_seeds": seeds, "visible_targets": [visible_target(s, visible) for s in seeds]}
