"""Ray backend against the local process pool: same batch, 2 CPUs, a fixed-cost fake episode."""

from __future__ import annotations

import time
from typing import Any

EPISODE_S = 0.5  # wall seconds of one fake episode


def fixed_episode(config: Any, seed: int) -> dict[str, Any]:
    """An episode of fixed cost: method ``sleep`` waits, ``spin`` keeps one core busy."""
    end = time.perf_counter() + EPISODE_S
    if config.method == "spin":
        while time.perf_counter() < end:
            sum(i * i for i in range(1000))
    else:
        time.sleep(EPISODE_S)
    return {"pick_success": seed % 2 == 0, "stages": {}}


def _episodes_per_min(backend: str, method: str, episodes: int) -> float:
    from station.evaluation.config import EvaluationConfig
    from station.evaluation.runner import open_backend
    from station.evaluation.seeds import job_list

    config = EvaluationConfig(episodes=episodes, methods=(method,), workers=2, timeout_s=60.0,
                              episode_fn="bench.ray_bench:fixed_episode")
    pool = open_backend(backend, config)
    start = time.perf_counter()
    try:
        done = sum(1 for _ in pool.run(job_list(0, episodes, (method,), config.visible)))
    finally:
        pool.close()
    return 60.0 * done / (time.perf_counter() - start)


def bench_ray_backend(episodes: int = 24) -> dict:
    """Episodes per minute of both backends (2 workers / a 2-CPU local Ray instance) and their
    ratio, for sleeping and for CPU-bound fake episodes. Ray's start (``ray_start_s``: the
    local instance plus a 2-episode warm-up that starts its workers) is paid once per batch; the
    per-kind ratios leave it out and ``*_with_start`` adds it to this batch."""
    try:
        import ray
    except ImportError:
        return {"skipped": "ray not installed (pip install 'occgrasp[ray]')"}
    import logging

    start = time.perf_counter()
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    figures: dict[str, Any] = {}
    try:
        _episodes_per_min("ray", "sleep", 2)  # RayPool reuses this session
        figures["ray_start_s"] = time.perf_counter() - start - 2 * EPISODE_S
        for method in ("sleep", "spin"):
            local = _episodes_per_min("local", method, episodes)
            on_ray = _episodes_per_min("ray", method, episodes)
            with_start = 60.0 * episodes / (60.0 * episodes / on_ray + figures["ray_start_s"])
            figures.update({f"{method}_local_ep_per_min": local,
                            f"{method}_ray_ep_per_min": on_ray,
                            f"{method}_ray_over_local": on_ray / local,
                            f"{method}_ray_over_local_with_start": with_start / local})
    finally:
        ray.shutdown()
    return figures
