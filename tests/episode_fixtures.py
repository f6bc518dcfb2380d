"""Small episode functions for the evaluation tests (imported by spawned workers).

Each takes ``(config, seed)`` like ``station.tasks.single.run_episode``; ``config`` has ``method``,
``visible_fraction`` and ``scenario``.
"""

from __future__ import annotations

import os
import random
import signal
import time
from typing import Any


def deterministic(config: Any, seed: int) -> dict[str, Any]:
    """A record computed from (method, visible target, seed) only; stage times are real."""
    stages = {}
    start = time.perf_counter()
    rng = random.Random(f"{config.method}:{seed}")
    visible = min(1.0, max(0.0, config.visible_fraction + rng.uniform(-0.03, 0.03)))
    stages["perceive"] = {"wall_s": time.perf_counter() - start}
    detected = rng.random() < 0.4 + 0.6 * visible
    stages["plan"] = {"wall_s": time.perf_counter() - start}
    picked = detected and rng.random() < 0.9
    stages["execute"] = {"wall_s": time.perf_counter() - start}
    return {"target": f"object_{seed % 7}", "visible_fraction": visible,
            "detection_success": detected, "pick_success": picked,
            "occluder_disturbed": rng.random() < 0.2, "occluder_lifted": False,
            "retries": rng.randrange(3), "reason": None if picked else "missed",
            "stages": stages, "sim_seconds": round(8.0 + rng.random(), 6)}


def slow(config: Any, seed: int) -> dict[str, Any]:
    """``deterministic`` after sleeping 0.3 s (keeps episodes in flight for kill tests)."""
    time.sleep(0.3)
    return deterministic(config, seed)


def paced(config: Any, seed: int) -> dict[str, Any]:
    """``deterministic`` after sleeping 2 s (in flight when a Ray node is killed)."""
    time.sleep(2.0)
    return deterministic(config, seed)


def raising(config: Any, seed: int) -> dict[str, Any]:
    """Raises inside the worker."""
    raise RuntimeError(f"boom at seed {seed}")


def hanging(config: Any, seed: int) -> dict[str, Any]:
    """Sleeps far past any test timeout."""
    time.sleep(3600)
    return deterministic(config, seed)


def dying(config: Any, seed: int) -> dict[str, Any]:
    """Ends its worker process without a word."""
    os._exit(7)


def killed(config: Any, seed: int) -> dict[str, Any]:
    """Its worker is killed by SIGKILL (like the OOM killer)."""
    os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(60)
    return deterministic(config, seed)


def sceneless(config: Any, seed: int) -> dict[str, Any]:
    """Even seeds have no scene (the generator's own ``SceneUnreachable``); odd ones run."""
    from station.scenes import SceneUnreachable

    if seed % 2 == 0:
        raise SceneUnreachable(f"scene seed {seed}: no composition reached visible fraction")
    return deterministic(config, seed)


_BY_METHOD = {"raise": raising, "hang": hanging, "die": dying, "kill": killed}


def chaos(config: Any, seed: int) -> dict[str, Any]:
    """Misbehaves by method name (raise, hang, die, kill); any other method is deterministic."""
    return _BY_METHOD.get(config.method, deterministic)(config, seed)


def warning(config: Any, seed: int) -> dict[str, Any]:
    """``deterministic`` after logging a warning, as the scene generator does."""
    import logging

    logging.getLogger("station.scenes").warning("seed %d: a scene-generation warning", seed)
    return deterministic(config, seed)


def scenario_echo(config: Any, seed: int) -> dict[str, Any]:
    """``deterministic``, with the scenario file the worker loaded and its text."""
    from pathlib import Path

    record = deterministic(config, seed)
    record["scenario_path"] = config.scenario
    record["scenario_text"] = Path(config.scenario).read_text()
    return record


def worker_pid(config: Any, seed: int) -> dict[str, Any]:
    """``deterministic``, with the id of the worker process that ran it."""
    return {**deterministic(config, seed), "worker_pid": os.getpid()}
