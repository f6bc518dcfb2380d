"""The ``ray`` backend of batch evaluation: one Ray task (``num_cpus=1``) per episode.

``RayPool(config, address)`` joins a Ray cluster (``address="auto"`` or ``"HOST:PORT"`` for a
cluster started with ``ray start --head``, ``"ray://HOST:10001"`` through Ray Client) or, with no
address, starts a local instance of ``config.workers`` CPUs. It keeps the cluster's CPU count
plus ``LOOKAHEAD`` tasks in flight. A task tells a small tracker actor when its episode starts,
and the per-episode timeout runs from then (waiting for a CPU or a worker's start never counts):
past it the task is cancelled with ``force=True`` and recorded as ``timeout``. A task whose
worker or node dies is submitted once more; a second death is recorded as ``crashed``. Tasks
return records; the driver (``runner.run_batch``) is their only writer.

Workers import ``station`` from their node's Python environment (the project installed from its
source tree), or from the copy a ``runtime_env`` such as ``{"working_dir": "."}`` ships to them.
Without Ray installed, ``RayPool`` raises ``InputError`` naming the extra to install.
"""

from __future__ import annotations

import functools
import logging
import os
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from itertools import count
from pathlib import Path
from typing import Any

from core.errors import InputError
from station.evaluation.config import EvaluationConfig
from station.evaluation.jobs import (
    STARTUP_TIMEOUT_S,
    WORKER_MAX_JOBS,
    json_object,
    limit_threads,
    resolve_episode_fn,
    run_job,
    timeout_record,
)
from station.evaluation.progress import log_warnings_to
from station.evaluation.records import failure_record, record_key
from station.evaluation.seeds import Job

INSTALL_HINT = "pip install 'occgrasp[ray]'"
POLL_S = 0.25  # how often the driver looks for started tasks while some have not started
CAPACITY_REFRESH_S = 2.0  # how often the cluster's CPU count is re-read (nodes come and go)
LOOKAHEAD = 2  # tasks queued beyond the CPUs, so a freed CPU gets its next one without a round trip
ATTEMPTS = 2  # a task whose worker or node dies runs once more
# Ray errors that mean the task's worker or node died (the episode itself may be fine).
_CRASH_ERRORS = ("WorkerCrashedError", "NodeDiedError", "OutOfMemoryError", "ObjectLostError")


def import_ray() -> Any:
    """The ``ray`` module, or ``InputError`` saying how to install it."""
    try:
        import ray
    except ImportError as err:
        raise InputError(f"--backend ray needs Ray, which is not installed ({err}); "
                         f"install it with: {INSTALL_HINT}") from None
    return ray


def parse_runtime_env(value: str | dict | None) -> dict | None:
    """A runtime_env from a dict, JSON text or a file holding JSON (``None`` stays ``None``),
    checked by ``check_runtime_env``; InputError naming the file or the text."""
    if value is None:
        return None
    if isinstance(value, dict):
        return check_runtime_env(value, "--runtime-env")
    text, where = value, "--runtime-env"
    if not value.lstrip().startswith("{") and (value.endswith(".json") or Path(value).is_file()):
        where = f"--runtime-env file {value}"
        try:
            text = Path(value).read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise InputError(f"{where}: cannot read it ({err})") from None
    return check_runtime_env(json_object(text, where), where)


# the runtime_env fields Ray 2.x knows (ray.runtime_env.RuntimeEnv.known_fields, public ones)
RUNTIME_ENV_FIELDS = ("working_dir", "py_modules", "py_executable", "excludes", "pip", "uv",
                      "conda", "env_vars", "container", "image_uri", "config", "java_jars",
                      "worker_process_setup_hook")


def check_runtime_env(env: dict, where: str) -> dict:
    """``env`` when every field is one Ray knows and local paths exist (InputError naming
    ``where`` and the field otherwise): a misspelt field would silently do nothing."""
    unknown = sorted(set(env) - set(RUNTIME_ENV_FIELDS))
    if unknown:
        raise InputError(f"{where}: unknown field(s) {', '.join(map(repr, unknown))}; Ray "
                         f"knows {', '.join(RUNTIME_ENV_FIELDS)}")
    paths = [("working_dir", env.get("working_dir"))]
    modules = env.get("py_modules")
    if modules is not None and not isinstance(modules, list):
        raise InputError(f"{where}: py_modules must be a list, got {modules!r}")
    paths += [("py_modules", m) for m in modules or ()]
    for name, value in paths:
        if value is None:
            continue
        if not isinstance(value, str):
            raise InputError(f"{where}: {name} must be a path or URI, got {value!r}")
        if "://" not in value and not Path(value).exists():
            raise InputError(f"{where}: {name} {value} does not exist")
    env_vars = env.get("env_vars")
    if env_vars is not None and not (isinstance(env_vars, dict) and all(
            isinstance(k, str) and isinstance(v, str) for k, v in env_vars.items())):
        raise InputError(f"{where}: env_vars must map names to strings, got {env_vars!r}")
    return env


CONNECT_TIMEOUT_S = 60.0  # joining a cluster; past it the driver exits 2 naming the address
UPLOAD_TIMEOUT_S = 600.0  # ... when a runtime_env (a working_dir to upload) comes along
CONNECT_TIMEOUT_ENV = "OCCGRASP_RAY_CONNECT_TIMEOUT_S"  # overrides both (seconds)
PROBE_TIMEOUT_S = 5.0  # the TCP probe of HOST:PORT before Ray is asked to join it


def check_address(address: str | None) -> tuple[str, int] | None:
    """(host, port) of ``HOST:PORT`` / ``ray://HOST:PORT`` (None for ``auto`` or no address);
    InputError for anything else."""
    if address is None or address == "auto":
        return None
    rest = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--address {address!r}: expected auto, HOST:PORT or "
                         "ray://HOST:PORT (e.g. 10.0.0.5:6379 or ray://10.0.0.5:10001)")
    return host.strip("[]"), int(port)


def probe_address(address: str | None, timeout_s: float = PROBE_TIMEOUT_S) -> None:
    """InputError naming ``address`` when nothing listens at its HOST:PORT (a bounded TCP
    connect: Ray's own join retries for minutes and ignores Ctrl-C)."""
    target = check_address(address)
    if target is None:
        return
    try:
        with socket.create_connection(target, timeout=timeout_s):
            pass
    except OSError as err:
        reason = (f"no answer within {timeout_s:g} s" if isinstance(err, TimeoutError)
                  else err.strerror or str(err))
        raise InputError(f"--address {address}: no Ray cluster reachable there ({reason}); "
                         "start one with `ray start --head` or check the address") from None


@functools.lru_cache(maxsize=8)
def _episode_fn(spec: str) -> tuple[Any, type]:
    return resolve_episode_fn(spec)  # once per worker process (Ray reuses workers)


@functools.lru_cache(maxsize=8)
def _log_warnings(path: str) -> None:
    log_warnings_to(path)  # once per worker process (Ray reuses workers)


def episode_task(spec: str, scenario: str | None, job: dict[str, Any], sys_path: list[str],
                 tracker: Any, token: int, warnings_log: str | None = None,
                 scenario_text: str | None = None) -> tuple[str, Any]:
    """Body of one Ray task: ``("record", record)`` or ``("init_error", message)``. On the
    driver's machine (where the batch folder is) log warnings go to ``warnings_log``. A
    worker on a machine without the driver's ``scenario`` file (an object set's scenario
    lives in the driver's cache) loads the same ``scenario_text`` from its own cache."""
    limit_threads()
    if scenario and scenario_text is not None and not os.path.isfile(scenario):
        from station.sim.object_sets import scenario_text_file

        scenario = str(scenario_text_file(scenario_text))
    if warnings_log and os.path.isdir(os.path.dirname(warnings_log)):
        _log_warnings(warnings_log)
    sys.path.extend(p for p in sys_path if p not in sys.path and os.path.isdir(p))
    try:
        fn, config_cls = _episode_fn(spec)
    except BaseException as err:  # reported to the driver, which stops the batch
        return "init_error", f"{type(err).__name__}: {err}"
    host = socket.gethostname()
    tracker.started.remote(token, host)
    record = run_job(fn, config_cls, job, scenario)
    record["host"] = host
    return "record", record


class StartTracker:
    """Actor (``num_cpus=0``) that collects ``(token, host)`` of tasks whose episode started."""

    def __init__(self) -> None:
        self._started: list[tuple[int, str]] = []

    def started(self, token: int, host: str) -> None:
        """Called by a task as its episode starts."""
        self._started.append((token, host))

    def drain(self) -> list[tuple[int, str]]:
        """The starts reported since the last call."""
        out, self._started = self._started, []
        return out


@dataclass
class _Task:
    job: dict[str, Any]
    attempt: int
    token: int
    retried: str | None = None  # why the previous attempt failed
    started: float | None = None  # driver's clock when the start was seen
    host: str | None = None
    submitted: float = field(default_factory=time.monotonic)


class RayPool:
    """Backend that runs each episode as a Ray task; see the module docstring."""

    def __init__(self, config: EvaluationConfig, address: str | None = None,
                 runtime_env: str | dict | None = None) -> None:
        check_address(address)  # both checked before Ray is imported (it reads its
        self.runtime_env = parse_runtime_env(runtime_env)  # environment at import)
        self.ray = import_ray()
        self.config, self.address = config, address
        self.tracker: Any = None
        self.tasks: dict[Any, _Task] = {}
        self._sys_path = [os.path.abspath(p) for p in sys.path]  # '' is the driver's cwd
        scenario = self.config.scenario  # its text travels with every task (remote workers)
        self._scenario_text = (Path(scenario).read_text() if scenario and
                               Path(scenario).is_file() else None)
        self._owns_session = False
        self.warnings_log: str | None = None  # set by run_batch: OUT/log.txt
        self._tokens = count()
        self._capacity, self._capacity_at, self._no_cpu_since = 0, -1e9, None

    def connect(self) -> None:
        """Join the cluster (or start the local instance) and start the tracker actor: an
        unreachable address is InputError within ``PROBE_TIMEOUT_S``; a join that does not
        finish within ``CONNECT_TIMEOUT_S`` (``UPLOAD_TIMEOUT_S`` with a runtime_env to ship)
        ends the process with exit 2 naming the address
        (Ray's join cannot be interrupted)."""
        if self.tracker is not None:
            return
        ray = self.ray
        if not ray.is_initialized():  # else: reuse this process's session (tests, notebooks)
            probe_address(self.address)
            local = {"num_cpus": self.config.workers, "include_dashboard": False}
            limit = float(os.environ.get(CONNECT_TIMEOUT_ENV) or (
                UPLOAD_TIMEOUT_S if self.runtime_env else CONNECT_TIMEOUT_S))
            watchdog = threading.Timer(limit, _give_up, (self.address, limit))
            watchdog.daemon = True
            watchdog.start()
            try:
                ray.init(address=self.address or "local", runtime_env=self.runtime_env,
                         logging_level=logging.WARNING, **({} if self.address else local))
            except (ConnectionError, ValueError, RuntimeError, TimeoutError) as err:
                raise InputError(f"--address {self.address or 'local'}: Ray could not start or "
                                 f"join a cluster: {_summary(err)}") from None
            finally:
                watchdog.cancel()
            self._owns_session = True
        self._remote = ray.remote(num_cpus=1, max_retries=0,
                                  max_calls=WORKER_MAX_JOBS)(episode_task)
        self._crash_types = tuple(getattr(ray.exceptions, name) for name in _CRASH_ERRORS)
        self._new_tracker()

    def _new_tracker(self) -> None:
        """The tracker actor, on the driver's node where Ray can say which that is."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        try:
            here = NodeAffinitySchedulingStrategy(self.ray.get_runtime_context().get_node_id(),
                                                  soft=True)
        except Exception:  # e.g. through Ray Client
            here = "DEFAULT"
        self.tracker = self.ray.remote(num_cpus=0, scheduling_strategy=here)(
            StartTracker).remote()

    def run(self, jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        """Yield one record per job as its task finishes (or times out, or dies twice)."""
        if not jobs:
            return  # nothing to do: no Ray session needed
        self.connect()
        pending = deque((job.as_dict(), 1, None) for job in jobs)
        while pending or self.tasks:
            while pending and len(self.tasks) < self._slots():
                self._submit(*pending.popleft())
            for ref in self._wait():
                yield from self._finish(ref, self.tasks.pop(ref), pending)
            self._note_starts()
            yield from self._expire()

    def _submit(self, job: dict[str, Any], attempt: int, retried: str | None) -> None:
        task = _Task(job, attempt, next(self._tokens), retried)
        ref = self._remote.remote(self.config.episode_fn, self.config.scenario, job,
                                  self._sys_path, self.tracker, task.token, self.warnings_log,
                                  self._scenario_text)
        self.tasks[ref] = task

    def _slots(self) -> int:
        """Tasks to keep in flight: the cluster's CPUs (re-read every few seconds) + LOOKAHEAD."""
        now = time.monotonic()
        if now - self._capacity_at > CAPACITY_REFRESH_S:
            self._capacity = int(self.ray.cluster_resources().get("CPU", 0))
            self._capacity_at = now
            if self._capacity > 0:
                self._no_cpu_since = None
            elif self._no_cpu_since is None:
                self._no_cpu_since = now
            elif now - self._no_cpu_since > STARTUP_TIMEOUT_S:
                raise RuntimeError(f"the Ray cluster has had no CPU for {STARTUP_TIMEOUT_S:g} s")
        return self._capacity + LOOKAHEAD if self._capacity else 0

    def _wait(self) -> list[Any]:
        """Refs of finished tasks, after waiting up to the next poll or deadline."""
        if not self.tasks:
            time.sleep(POLL_S)  # no CPU in the cluster right now
            return []
        now, wait_s = time.monotonic(), 1.0
        for task in self.tasks.values():
            if task.started is None:
                wait_s = min(wait_s, POLL_S)
            else:
                wait_s = min(wait_s, task.started + self.config.timeout_s - now)
        refs = list(self.tasks)
        ready, _ = self.ray.wait(refs, num_returns=1, timeout=max(0.0, wait_s))
        if ready:
            ready, _ = self.ray.wait(refs, num_returns=len(refs), timeout=0)
        return ready

    def _note_starts(self) -> None:
        """Start the clock of tasks whose episode began (reported to the tracker)."""
        waiting = {t.token: t for t in self.tasks.values() if t.started is None}
        if not waiting:
            return
        now = time.monotonic()
        try:
            started = self.ray.get(self.tracker.drain.remote(), timeout=30)
        except self.ray.exceptions.RayError:  # tracker lost: count the waiting ones from now
            started = [(token, None) for token in waiting]
            self._new_tracker()
        for token, host in started:
            if token in waiting:
                waiting[token].started, waiting[token].host = now, host

    def _expire(self) -> Iterator[dict[str, Any]]:
        """Cancel and record the tasks that ran past the timeout."""
        now = time.monotonic()
        for ref, task in list(self.tasks.items()):
            if task.started is not None and now - task.started > self.config.timeout_s:
                self._cancel(ref)
                del self.tasks[ref]
                yield self._finalize(timeout_record(task.job, self.config.timeout_s,
                                                    now - task.started), task)

    def _finish(self, ref: Any, task: _Task, pending: deque) -> Iterator[dict[str, Any]]:
        """The record of a finished task; a task whose worker died goes back to ``pending``."""
        ray = self.ray
        elapsed = time.monotonic() - (task.started or task.submitted)
        try:
            kind, payload = ray.get(ref)
        except ray.exceptions.RayTaskError as err:  # raised outside run_job's own handler
            yield self._finalize(failure_record(task.job, "error", f"error: {err}"[:500],
                                                elapsed, str(err)[-4000:]), task)
            return
        except self._crash_types as err:
            reason = f"crashed: {type(err).__name__}: {_summary(err)}"[:500]
            if task.attempt < ATTEMPTS:
                pending.appendleft((task.job, task.attempt + 1, reason))
            else:
                yield self._finalize(failure_record(
                    task.job, "crashed", f"{reason} (after {task.attempt} attempts)",
                    elapsed), task)
            return
        except ray.exceptions.RuntimeEnvSetupError as err:  # the user's --runtime-env
            raise InputError(f"--runtime-env: Ray could not set it up for a worker: "
                             f"{_summary(err)}") from None
        except ray.exceptions.RayError as err:  # the cluster failed: stop the batch
            raise RuntimeError(f"Ray failed episode {record_key(task.job)}: "
                               f"{type(err).__name__}: {err}") from err
        if kind == "init_error":
            raise InputError(f"cannot load episode function {self.config.episode_fn!r} on a "
                             f"Ray worker: {payload}")
        yield self._finalize(payload, task)

    @staticmethod
    def _finalize(record: dict[str, Any], task: _Task) -> dict[str, Any]:
        record.setdefault("host", task.host)
        if task.retried:
            record["retried_after"] = task.retried
        return record

    def _cancel(self, ref: Any) -> None:
        try:
            self.ray.cancel(ref, force=True)
        except Exception as err:  # already finished or its node is gone
            print(f"warning: cancelling a Ray task failed: {err}", file=sys.stderr)

    def close(self) -> None:
        """Cancel the tasks in flight and leave the Ray session this pool opened."""
        for ref in self.tasks:
            self._cancel(ref)
        self.tasks.clear()
        if self.tracker is not None:
            try:
                self.ray.kill(self.tracker)
            except Exception:  # the session may already be gone
                pass
            self.tracker = None
        if self._owns_session:
            self._owns_session = False
            self.ray.shutdown()


def _give_up(address: str | None, limit: float) -> None:
    """The connect watchdog: Ray's join is stuck in native code; say so and exit 2."""
    print(f"occgrasp evaluate: error: --address {address or 'local'}: no Ray cluster answered "
          f"within {limit:g} s", file=sys.stderr, flush=True)
    os._exit(2)


def _summary(err: BaseException) -> str:
    """The first three non-empty lines of an error message, on one line."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return " ".join(lines[:3])
