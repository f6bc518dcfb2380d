"""Station benchmarks: camera render time and the headless simulation's real-time factor."""

from __future__ import annotations

import time

import numpy as np


def bench_render(repeats: int = 10) -> dict:
    """Wall time of one RGB + depth + label render of a seeded cluttered scene."""
    from station.builder import build_station
    from station.camera_io import capture
    from station.scenario import load_scenario
    from station.scene_generator import generate_scene

    scenario = load_scenario()
    station = build_station(scenario, generate_scene(scenario, seed=8))
    context = station.diagram.CreateDefaultContext()
    capture(station, context)  # first render loads meshes and textures
    times = []
    for k in range(repeats):
        context.SetTime(0.01 * (k + 1))  # invalidates the cached images
        start = time.perf_counter()
        capture(station, context)
        times.append(time.perf_counter() - start)
    return {"render_ms_median": 1e3 * float(np.median(times)),
            "render_ms_min": 1e3 * float(np.min(times))}


def bench_scene_generation(seeds=(1, 2, 3)) -> dict:
    """Wall seconds to compose, settle and measure one occluded scene."""
    from station.scenario import load_scenario
    from station.scene_generator import generate_scene

    scenario = load_scenario()
    times = []
    for seed in seeds:
        start = time.perf_counter()
        generate_scene(scenario, seed=seed)
        times.append(time.perf_counter() - start)
    return {"scene_generation_s_mean": float(np.mean(times))}
