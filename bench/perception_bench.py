"""Perception benchmark: time per scene of each matcher with 1 and 10 templates."""

from __future__ import annotations

from pathlib import Path

import numpy as np

SCENE_CACHE = Path("out/bench/occlusion/scenes")  # shared with ``occgrasp bench occlusion``
MATCHERS = ("sift", "paper", "ours")  # the SIFT matchers (bench.matcher_bench times xfeat)


def bench_matching(seeds=range(5), level: float = 0.5, repeats: int = 2) -> dict:
    """ms per scene (scene SIFT + matching + transfer + 3D grasps) for ``sift``, ``paper``
    and ``ours`` with 1 and 10 templates on seeded 640x480 station scenes, and the
    ``ours``/``sift`` time ratio measured in the same run (best of ``repeats``)."""
    from perception.templates import TemplateLibrary
    from station.evaluation.occlusion_bench import score_scene
    from station.scenes.bench_scenes import get_scene
    from station.sim.paths import DEFAULT_LIBRARY
    from station.sim.scenario import load_scenario

    scenario = load_scenario()
    lib = TemplateLibrary.load(DEFAULT_LIBRARY)
    names = lib.names()
    scenes = [s for s in (get_scene(scenario, SCENE_CACHE, level, seed, names[seed % len(names)])
                          for seed in seeds) if s is not None]
    out: dict[str, float] = {"scenes": float(len(scenes))}
    for n in (1, 10):
        times = {m: [] for m in MATCHERS}
        for scene in scenes:
            runs = [score_scene(scene, lib, MATCHERS, n) for _ in range(repeats)]
            for m in MATCHERS:
                times[m].append(min(r[m]["time_ms"] for r in runs))
        for m in MATCHERS:
            out[f"{m}_ms_{n}_templates"] = float(np.mean(times[m]))
        out[f"ours_over_sift_{n}_templates"] = (out[f"ours_ms_{n}_templates"]
                                                / out[f"sift_ms_{n}_templates"])
    return out
