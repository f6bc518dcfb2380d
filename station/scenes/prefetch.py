"""Generate benchmark scenes into the cache in parallel worker processes.

``prefetch_scenes(scenario, cache, jobs, family, workers)`` runs
``station.scenes.bench_scenes.get_scene`` for every (level, seed, target) of ``jobs`` not cached
yet, all in one pool of ``workers`` spawned processes (each builds its own settling rig and
station, as one process does). The scenes land in the cache exactly as a serial run writes
them (the same seeds give the same scenes, atomically written), so the benchmark then reads
them in order; a job that raises is logged and left for the serial pass, which reports its
error where it belongs.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

log = logging.getLogger(__name__)


def _generate(scenario_yaml: str, cache: str, level: float, seed: int, target: str | None,
              family: str) -> float | None:
    """Worker: generate and cache one scene; its generation time (None: no scene)."""
    from pydrake.common.yaml import yaml_load_typed

    from station.scenes.bench_scenes import get_scene
    from station.sim.scenario import Scenario

    logging.basicConfig(level=logging.ERROR)
    scenario = yaml_load_typed(schema=Scenario, data=scenario_yaml)
    scene = get_scene(scenario, Path(cache), level, seed, target, family=family)
    return None if scene is None else scene.generation_s


Job = tuple[float, int, "str | None"]  # (visible level, seed, target)


def missing_jobs(cache: Path, jobs: Sequence[Job], family: str) -> list[Job]:
    """The jobs whose scene folder holds neither a scene nor a failure note."""
    from station.scenes.bench_scenes import FAILED, scene_dir

    return [(level, seed, target) for level, seed, target in jobs
            if not (scene_dir(cache, level, seed, family) / "scene.json").is_file()
            and not (scene_dir(cache, level, seed, family) / FAILED).is_file()]


def prefetch_scenes(scenario, cache: str | Path, jobs: Sequence[Job], family: str,
                    workers: int, progress: bool = True) -> int:
    """Generate the uncached scenes of ``jobs`` in ``workers`` processes; returns how many
    were generated (a scene that cannot be generated is remembered in the cache's failure
    note, as in a serial run)."""
    from pydrake.common.yaml import yaml_dump_typed
    from tqdm import tqdm

    from station.scenes.bench_scenes import set_root

    todo = missing_jobs(set_root(Path(cache), scenario), jobs, family)
    if workers < 2 or not todo:
        return 0
    text = yaml_dump_typed(scenario)
    done = 0
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                             mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(_generate, text, str(cache), level, seed, target, family): seed
                   for level, seed, target in todo}
        for future in tqdm(as_completed(futures), total=len(futures), disable=not progress,
                           desc="generating", unit="scene"):
            try:
                done += future.result() is not None
            except Exception as err:  # noqa: BLE001 - the serial pass reports it
                log.warning("seed %d: generation in a worker failed (%s: %s); the serial pass "
                            "retries it", futures[future], type(err).__name__, err)
    return done
