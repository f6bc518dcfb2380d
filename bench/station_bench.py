"""Station benchmarks: camera render time and the headless simulation's real-time factor."""

from __future__ import annotations

import time

import numpy as np


def bench_render(repeats: int = 10) -> dict:
    """Wall time of one RGB + depth + label render of a seeded cluttered scene."""
    from station.scenes import generate_scene
    from station.sim.builder import build_station
    from station.sim.camera_io import capture
    from station.sim.scenario import load_scenario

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
    from station.scenes import generate_scene
    from station.sim.scenario import load_scenario

    scenario = load_scenario()
    times = []
    for seed in seeds:
        start = time.perf_counter()
        generate_scene(scenario, seed=seed)
        times.append(time.perf_counter() - start)
    return {"scene_generation_s_mean": float(np.mean(times))}


def bench_pile_settling(seeds=tuple(range(8)), visible=(0.3, 0.5)) -> dict:
    """``pile`` scenes settled to rest (the station's step, until every pose holds) against
    the legacy settle (1 s at 0.01 s, the baseline) on the same seeds: wall seconds per
    scene, and how far the saved objects still move when started again at the station's
    step for 1 s (the most-moved object of each scene, mean and max)."""
    from station.scenes import FAMILIES, generate_scene
    from station.scenes.rig import scene_rig
    from station.sim.scenario import load_scenario

    scenario = load_scenario()
    check = scene_rig(scenario, station_step=True)
    pile = FAMILIES["pile"]
    figures = {}
    for label, to_rest in (("legacy", False), ("at_rest", True)):
        pile.settle_to_rest = to_rest
        try:
            times, moved = [], []
            for seed in seeds:
                start = time.perf_counter()
                spec = generate_scene(scenario, seed, visible, family="pile")
                times.append(time.perf_counter() - start)
                _, again, _ = check.settle(spec.objects, 1.0)
                moved.append(max(float(np.linalg.norm(np.subtract(a.position, b.position)))
                                 for a, b in zip(spec.objects, again, strict=True)))
        finally:
            del pile.settle_to_rest  # back to the class's setting
        figures[f"{label}_s_per_scene"] = float(np.mean(times))
        figures[f"{label}_moved_after_mm_mean"] = 1e3 * float(np.mean(moved))
        figures[f"{label}_moved_after_mm_max"] = 1e3 * float(np.max(moved))
    figures["time_ratio_at_rest_vs_legacy"] = (figures["at_rest_s_per_scene"]
                                               / figures["legacy_s_per_scene"])
    return figures


def bench_parallel_generation(seeds=tuple(range(8)), level: float = 0.5,
                              workers: int = 2) -> dict:
    """``pile`` benchmark scenes (generated, rendered, cached) at one visible level on
    ``dev`` seeds: one process (the baseline) against ``workers`` processes
    (``station.scenes.prefetch``, what ``bench occlusion --workers`` runs), each into an empty
    cache in the same run; wall seconds per scene and whether both caches hold the same
    scenes."""
    import tempfile
    from pathlib import Path

    from station.scenes.bench_scenes import get_scene, load_scene, scene_dir
    from station.scenes.prefetch import prefetch_scenes
    from station.sim.scenario import load_scenario

    scenario, jobs = load_scenario(), [(level, seed, None) for seed in seeds]
    with tempfile.TemporaryDirectory() as tmp:
        serial, parallel = Path(tmp) / "serial", Path(tmp) / "parallel"
        start = time.perf_counter()
        for _, seed, target in jobs:
            get_scene(scenario, serial, level, seed, target, family="pile")
        one = (time.perf_counter() - start) / len(seeds)
        start = time.perf_counter()
        prefetch_scenes(scenario, parallel, jobs, "pile", workers, progress=False)
        many = (time.perf_counter() - start) / len(seeds)
        same = all(
            (a := load_scene(scene_dir(serial, level, s, "pile"))) is not None
            and (b := load_scene(scene_dir(parallel, level, s, "pile"))) is not None
            and a.spec.to_dict() == b.spec.to_dict() for s in seeds)
    return {"serial_s_per_scene": one, f"workers_{workers}_s_per_scene": many,
            "time_ratio_parallel_vs_serial": many / one, "same_scenes": same}
