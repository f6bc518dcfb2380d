"""Pick-cycle benchmark: wall time per stage and the real-time factor of execution."""

from __future__ import annotations

import numpy as np

SEEDS = (3, 5, 8)


def bench_pick_cycle(methods=("oracle", "ours"), seeds=SEEDS) -> dict:
    """Mean wall seconds per stage of full headless pick episodes, and sim s / wall s."""
    from station.episode import EpisodeConfig, run_episode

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
