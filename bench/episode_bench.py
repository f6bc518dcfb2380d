"""Pick-cycle benchmark: wall time per stage and the real-time factor of execution."""

from __future__ import annotations

import numpy as np

SEEDS = (3, 5, 8)


def bench_pick_cycle(methods=("oracle", "ours"), seeds=SEEDS) -> dict:
    """Mean wall seconds per stage of full headless pick episodes, and sim s / wall s."""
    from station.tasks.single import EpisodeConfig, run_episode

    figures: dict[str, float] = {}
    for method in methods:
        records = []
        for seed in seeds:
            try:
                records.append(run_episode(EpisodeConfig(method=method), seed))
            except Exception as err:  # a missing library/weights must not hide the others
                print(f"  {method} seed {seed}: {type(err).__name__}: {err}")
        if not records:
            continue
        for stage in ("scene", "perceive", "plan", "execute"):
            figures[f"{method}_{stage}_wall_s"] = float(np.mean(
                [r["stages"][stage]["wall_s"] for r in records]))
        sim = sum(r["sim_seconds"] for r in records)
        execute = sum(r["stages"]["execute"]["wall_s"] for r in records)
        figures[f"{method}_execute_rtf"] = sim / execute if execute > 0 else float("nan")
        figures[f"{method}_pick_success"] = float(np.mean([r["pick_success"] for r in records]))
        figures[f"{method}_episode_wall_s"] = float(np.mean([r["wall_seconds"] for r in records]))
    return figures


# The pick-cycle motion settings before the datasheet-limit profiles (the trajectory shape
# itself, cubic then, is not reproduced: the baseline is faster than the old code was).
LEGACY_MOTION = {"settle": 0.1, "open_time": 0.3,
                 "planner": {"speed_scale": 0.8, "accel_limit": 4.0,
                             "approach_speed_scale": 0.5}}
THROUGHPUT_SEEDS = (11, 12, 13, 14)


def _episode(args: tuple) -> dict:
    from station.tasks.single import EpisodeConfig, run_episode

    method, seed, pick = args
    return run_episode(EpisodeConfig(method=method, pick=pick), seed)


def bench_episode_throughput(method: str = "ours", seeds=THROUGHPUT_SEEDS,
                             workers: int = 2) -> dict:
    """Episodes per minute on ``workers`` processes: the legacy motion settings and the
    current ones on the same seeds, in one run, and their ratio."""
    import multiprocessing as mp
    import time

    figures: dict[str, float] = {}
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers) as pool:
        pool.map(_episode, [(method, seeds[0], None)] * workers)  # warm the workers
        for name, pick in (("legacy", LEGACY_MOTION), ("current", None)):
            t0 = time.perf_counter()
            records = pool.map(_episode, [(method, s, pick) for s in seeds])
            wall = time.perf_counter() - t0
            figures[f"{name}_episodes_per_min"] = 60.0 * len(records) / wall
            figures[f"{name}_sim_s_mean"] = float(np.mean([r["sim_seconds"] for r in records]))
            figures[f"{name}_episode_wall_s"] = float(np.mean([r["wall_seconds"]
                                                               for r in records]))
            figures[f"{name}_pick_success"] = float(np.mean([r["pick_success"]
                                                             for r in records]))
    figures["speedup"] = figures["current_episodes_per_min"] / figures["legacy_episodes_per_min"]
    return figures
