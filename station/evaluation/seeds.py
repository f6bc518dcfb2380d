"""Episode seeds, visible-fraction targets and the job list, all derived from the batch seed.

Episode ``index`` of a batch with seed ``S`` gets
``SeedSequence(S, spawn_key=(index,)).generate_state(1)[0]`` (a uint32), independent of the
number of episodes, the methods and the workers, so every method sees the same scene at a given
index and a grown batch keeps its first episodes. The visible-fraction target is drawn uniformly
from the range with a separate stream of that seed, so it does not correlate with the episode's
own first random draws.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

_VISIBLE_STREAM = 1
DERIVATION = ("episode_seed = SeedSequence(S, spawn_key=(index,)).generate_state(1, uint32)[0]; "
              "visible_target = lo + (hi - lo) * "
              "default_rng(SeedSequence(episode_seed, spawn_key=(1,))).random()")


@dataclass(frozen=True)
class Job:
    """One (method, index) episode to run."""

    method: str
    index: int
    seed: int
    visible_target: float

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict form (what is sent to a worker)."""
        return asdict(self)


def episode_seed(batch_seed: int, index: int) -> int:
    """The seed of episode ``index`` in a batch seeded with ``batch_seed``."""
    sequence = np.random.SeedSequence(int(batch_seed), spawn_key=(int(index),))
    return int(sequence.generate_state(1, np.uint32)[0])


def visible_target(seed: int, visible: tuple[float, float]) -> float:
    """The visible fraction an episode with ``seed`` asks the scene generator for."""
    lo, hi = visible
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(_VISIBLE_STREAM,)))
    return float(lo + (hi - lo) * rng.random())


def job_list(batch_seed: int, episodes: int, methods: tuple[str, ...],
             visible: tuple[float, float]) -> list[Job]:
    """All jobs, index-major (every method of episode 0, then of episode 1, ...)."""
    jobs = []
    for index in range(episodes):
        seed = episode_seed(batch_seed, index)
        target = visible_target(seed, visible)
        jobs.extend(Job(method, index, seed, target) for method in methods)
    return jobs


def seed_table(batch_seed: int, episodes: int, visible: tuple[float, float]) -> dict[str, Any]:
    """The seeds block of ``config.json``: batch seed, derivation and per-index seeds/targets."""
    seeds = [episode_seed(batch_seed, i) for i in range(episodes)]
    return {"seed": int(batch_seed), "derivation": DERIVATION, "episode_seeds": seeds,
            "visible_targets": [visible_target(s, visible) for s in seeds]}
