"""Running one episode job in this process: shared by every backend (``runner``'s local pool
and ``ray_backend``'s tasks), so neither backend module imports the other.

``resolve_episode_fn`` imports a ``module:function`` spec, ``run_job`` turns a job into its
record (status ``ok``, ``error`` or an unscored one), ``timeout_record`` is the record of an
episode stopped for running too long, and ``limit_threads`` keeps W workers on W cores.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import time
import traceback
from collections.abc import Callable
from typing import Any

from core.errors import InputError
from station.evaluation.config import EpisodeRequest
from station.evaluation.records import UNSCORED, episode_record, failure_record

# episodes a worker process runs before a fresh one replaces it: pydrake keeps every diagram
# with a Python LeafSystem alive (RobotLocomotion/drake#22515), 25-65 MB an episode
WORKER_MAX_JOBS = 20
STARTUP_TIMEOUT_S = 300.0  # spawning + importing the episode module (pydrake, torch)
_THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def resolve_episode_fn(spec: str) -> tuple[Callable[[Any, int], Any], type]:
    """Import ``"module:function"``; returns the function and the episode config class.

    The config class is the module's ``EpisodeConfig`` when it has one, else ``EpisodeRequest``.
    """
    module_name, _, attr = spec.partition(":")
    module = importlib.import_module(module_name)
    fn = getattr(module, attr)
    if not callable(fn):
        raise TypeError(f"{spec} is not callable")
    return fn, getattr(module, "EpisodeConfig", None) or EpisodeRequest


def check_episode_fn(spec: str) -> None:
    """InputError unless the episode function ``spec`` imports in this process."""
    try:
        resolve_episode_fn(spec)
    except Exception as err:  # any failure to import the user's module is bad input
        raise InputError(f"cannot load episode function {spec!r}: "
                         f"{type(err).__name__}: {err}") from err


def run_job(fn: Callable[[Any, int], Any], config_cls: type, job: dict[str, Any],
            scenario: str | None = None) -> dict[str, Any]:
    """Run one job in this process; returns its record (status ``ok`` or ``error``)."""
    start = time.perf_counter()
    try:
        extra = {"scene_family": job["scene_family"]} if job.get("scene_family") else {}
        if job.get("scene_cache") and "scene_cache" in _fields(config_cls):
            extra["scene_cache"] = job["scene_cache"]
        config = config_cls(method=job["method"], visible_fraction=job["visible_target"],
                            scenario=scenario, **extra, **(job.get("params") or {}))
        result = fn(config, job["seed"])
        return episode_record(job, result, time.perf_counter() - start)
    except (Exception, SystemExit) as err:
        status = getattr(err, "record_status", None)
        if status in UNSCORED:  # the seed has no scene: recorded, scored for no method
            return failure_record(job, status, f"{status}: {err}"[:500],
                                  time.perf_counter() - start)
        reason = f"error: {type(err).__name__}: {err}"[:500]
        return failure_record(job, "error", reason, time.perf_counter() - start,
                              traceback.format_exc()[-4000:])


def _fields(config_cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(config_cls)} if dataclasses.is_dataclass(
        config_cls) else set()


def timeout_record(job: dict[str, Any], timeout_s: float, elapsed_s: float) -> dict[str, Any]:
    """The record of an episode stopped for running past ``timeout_s``."""
    return failure_record(job, "timeout", f"timeout: episode exceeded {timeout_s:g} s wall clock",
                          elapsed_s)


def limit_threads() -> None:
    """One BLAS/OpenMP thread per worker unless the environment says otherwise (W workers
    share W cores); call before the episode module imports numpy/torch."""
    for name in _THREAD_ENV:
        os.environ.setdefault(name, "1")


def json_object(text: str, where: str) -> dict:
    """``text`` parsed as a JSON object; InputError naming ``where`` (a flag or a file)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"{where} must be a JSON object, got {text!r}: {err}") from None
    if not isinstance(value, dict):
        raise InputError(f"{where} must be a JSON object, got {type(value).__name__}")
    return value
