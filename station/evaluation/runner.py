"""The batch runner: per-episode timeouts, crash-safe resumable output, pluggable backends.

``run_batch(config, out_dir)`` runs every (method, index) job not yet in ``DIR/episodes.jsonl``
through ``episode_fn(episode_config, seed) -> dict``. The driver (resume, refusal of changed
settings, fsync'd JSONL lines, progress bar) is shared by the backends, which only turn jobs into
records: ``local`` (default: ``config.workers`` spawned processes, one job per worker at a time)
and ``ray`` (``station.evaluation.ray_backend``: one Ray task per episode). An episode that
raises is recorded with status ``error``; one that runs past ``timeout_s`` has its worker killed
(``timeout``); one whose worker dies is ``crashed``. Dead and killed workers are replaced and the
batch goes on; a worker is also replaced after ``WORKER_MAX_JOBS`` episodes (pydrake leaks
each episode's diagram). Only the driver writes the file, one fsync'd line per finished episode, so
``kill -9`` of it loses only the episodes in flight (workers notice its death and exit).
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing as mp
import os
import shutil
import signal
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_for
from pathlib import Path
from typing import Any, Protocol

from core.errors import InputError
from station.evaluation.batch_lock import batch_lock
from station.evaluation.config import (
    EPISODES_NAME,
    EvaluationConfig,
    check_directory,
    prepare_directory,
)
from station.evaluation.jobs import (  # also importable from here
    STARTUP_TIMEOUT_S,
    WORKER_MAX_JOBS,
    check_episode_fn,
    limit_threads,
    resolve_episode_fn,
    run_job,
    timeout_record,
)
from station.evaluation.progress import WARNINGS_LOG, Progress, count_lines, log_warnings_to
from station.evaluation.ray_backend import RayPool
from station.evaluation.records import (
    EpisodeLog,
    failure_record,
    latest_by_key,
    read_records,
    record_key,
)
from station.evaluation.seeds import Job, episode_seed, job_list, seed_table

SCENE_CACHE = "scene_cache"  # under the output folder: scenes shared by the methods
MAX_STARTUP_FAILURES = 3  # consecutive workers that die before becoming ready
_KILL_GRACE_S = 2.0
BACKENDS = ("local", "ray")


class Backend(Protocol):
    """Runs jobs somewhere and yields one record per job (in any order); the driver writes them."""

    def connect(self) -> None:
        """Reach whatever runs the jobs (InputError, in bounded time, when it cannot be)."""
        ...

    def run(self, jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        """Yield the record of every job in ``jobs``."""
        ...

    def close(self) -> None:
        """Stop whatever is still running."""
        ...


@dataclass
class BatchResult:
    """What ``run_batch`` did: records of the whole batch (resumed ones included)."""

    out_dir: Path
    ran: int
    skipped: int
    elapsed_s: float
    records: list[dict[str, Any]]

    @property
    def status_counts(self) -> dict[str, int]:
        """Number of records per status over the whole batch."""
        return dict(Counter(r["status"] for r in self.records))

    @property
    def episodes_per_min(self) -> float:
        """Episodes finished per minute of wall clock in this run."""
        return 60.0 * self.ran / self.elapsed_s if self.elapsed_s > 0 else 0.0


def _worker_main(conn: Any, spec: str, sys_path: list[str], parent_pid: int,
                 scenario: str | None, warnings_log: str | None = None) -> None:
    """Worker process: load the episode function, then run jobs until told to stop. Its
    log warnings (scene generation, ...) go to ``warnings_log``, not over the progress bar."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    limit_threads()
    if warnings_log:
        log_warnings_to(warnings_log)
    sys.path[:] = sys_path + [p for p in sys.path if p not in sys_path]
    _exit_with_parent(parent_pid)
    try:
        fn, config_cls = resolve_episode_fn(spec)
    except BaseException as err:  # reported to the parent, which stops the batch
        conn.send(("init_error", f"{type(err).__name__}: {err}"))
        return
    conn.send(("ready", os.getpid()))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        record = run_job(fn, config_cls, job, scenario)
        try:
            conn.send(("record", record))
        except OSError:
            return


def _exit_with_parent(parent_pid: int) -> None:
    """Make this worker die when the parent does (even by ``kill -9``)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(3)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


class _Worker:
    """One spawned worker process and the job it is running."""

    def __init__(self, ctx: Any, spec: str, scenario: str | None,
                 warnings_log: str | None = None) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, name="occgrasp-eval-worker",
                                   args=(child, spec, list(sys.path), os.getpid(), scenario,
                                         warnings_log))
        self.process.start()
        child.close()
        self.started = time.monotonic()
        self.ready = False
        self.job: dict[str, Any] | None = None
        self.dispatched = 0.0
        self.finished = 0  # records it returned

    def dispatch(self, job: dict[str, Any]) -> bool:
        """Send ``job``; ``False`` if the worker is gone (the job was not started)."""
        try:
            self.conn.send(job)
        except OSError:
            return False
        self.job, self.dispatched = job, time.monotonic()
        return True

    def exit_reason(self) -> str:
        self.process.join(_KILL_GRACE_S)
        code = self.process.exitcode
        if code is not None and code < 0:
            try:
                return f"crashed: worker killed by {signal.Signals(-code).name} (exit code {code})"
            except ValueError:
                pass
        return f"crashed: worker exited with code {code}"

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(_KILL_GRACE_S)
        self.conn.close()

    def stop(self) -> None:
        if self.job is None and self.process.is_alive():
            try:
                self.conn.send(None)
                self.process.join(_KILL_GRACE_S)
            except OSError:
                pass
        self.kill()


class _Pool:
    """W workers fed one job at a time; yields a record per finished job."""

    def __init__(self, config: EvaluationConfig) -> None:
        self.config = config
        self.ctx = mp.get_context("spawn")
        self.workers: list[_Worker] = []
        self.startup_failures = 0
        self.warnings_log: str | None = None  # set by run_batch: OUT/log.txt

    def run(self, jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        pending = deque(job.as_dict() for job in jobs)
        while pending or any(w.job for w in self.workers):
            busy = sum(1 for w in self.workers if w.job)
            while len(self.workers) < min(self.config.workers, busy + len(pending)):
                self.workers.append(_Worker(self.ctx, self.config.episode_fn,
                                            self.config.scenario, self.warnings_log))
            for worker in self.workers:
                if pending and worker.ready and worker.job is None:
                    job = pending.popleft()
                    if not worker.dispatch(job):
                        pending.appendleft(job)  # retired by _service below
            handles = [w.conn for w in self.workers] + [w.process.sentinel for w in self.workers]
            wait_for(handles, timeout=self._wait_s())
            for worker in list(self.workers):
                yield from self._service(worker)

    def _wait_s(self) -> float:
        now, deadlines = time.monotonic(), [1.0]
        for w in self.workers:
            if w.job is not None:
                deadlines.append(w.dispatched + self.config.timeout_s - now)
            elif not w.ready:
                deadlines.append(w.started + STARTUP_TIMEOUT_S - now)
        return max(0.0, min(deadlines))

    def _service(self, worker: _Worker) -> Iterator[dict[str, Any]]:
        """Read the worker's messages, then retire it if it died or ran out of time."""
        alive = True
        try:
            while worker.conn.poll():
                kind, payload = worker.conn.recv()
                if kind == "ready":
                    worker.ready, self.startup_failures = True, 0
                elif kind == "init_error":
                    raise InputError(f"cannot load episode function "
                                     f"{self.config.episode_fn!r}: {payload}")
                elif kind == "record":
                    worker.job, worker.finished = None, worker.finished + 1
                    yield payload
        except (EOFError, OSError):
            alive = False
        if alive and worker.job is None and worker.finished >= WORKER_MAX_JOBS:
            worker.stop()  # retired: a fresh worker takes the next job
            self.workers.remove(worker)
            return
        now = time.monotonic()
        job = worker.job
        if not alive or not worker.process.is_alive():
            reason = worker.exit_reason()
            if job is not None:
                yield failure_record(job, "crashed", reason, now - worker.dispatched)
            elif not worker.ready:
                self._startup_failed(reason)
        elif job is not None and now - worker.dispatched > self.config.timeout_s:
            yield timeout_record(job, self.config.timeout_s, now - worker.dispatched)
        elif not worker.ready and now - worker.started > STARTUP_TIMEOUT_S:
            self._startup_failed(f"worker not ready after {STARTUP_TIMEOUT_S:g} s")
        else:
            return
        worker.job = None
        worker.kill()
        self.workers.remove(worker)

    def _startup_failed(self, reason: str) -> None:
        self.startup_failures += 1
        if self.startup_failures >= MAX_STARTUP_FAILURES:
            raise RuntimeError(f"{self.startup_failures} workers in a row failed to start "
                               f"({reason})")

    def connect(self) -> None:
        """Nothing to reach: workers start with the first jobs."""

    def close(self) -> None:
        """Stop every worker (idle ones cleanly, busy ones by kill)."""
        for worker in self.workers:
            worker.stop()
        self.workers.clear()


def open_backend(name: str, config: EvaluationConfig, address: str | None = None,
                 runtime_env: str | dict | None = None) -> Backend:
    """The backend ``name`` (``local`` or ``ray``) for ``config``; starts nothing yet.

    ``address`` and ``runtime_env`` are Ray's (see ``ray_backend.RayPool``). Raises
    ``InputError`` for an unknown backend, Ray options given to ``local``, or Ray missing.
    """
    if name == "ray":
        return RayPool(config, address=address, runtime_env=runtime_env)
    if name != "local":
        raise InputError(f"unknown backend {name!r} (known: {', '.join(BACKENDS)})")
    if address is not None or runtime_env is not None:
        raise InputError("--address and --runtime-env need --backend ray")
    return _Pool(config)


def run_batch(config: EvaluationConfig, out_dir: str | os.PathLike, *,
              command: Sequence[str] | None = None, progress: bool = True,
              backend: str = "local", address: str | None = None,
              runtime_env: str | dict | None = None) -> BatchResult:
    """Run (or resume) the batch ``config`` into ``out_dir``; see the module docstring.

    ``command`` is recorded in ``config.json`` (default ``sys.argv``); ``backend``, ``address``
    and ``runtime_env`` go to ``open_backend``. Raises ``InputError`` for a directory holding a
    different batch, a bad backend or an episode function that cannot be loaded.
    """
    out = Path(out_dir)
    check_directory(config, out)  # (also refuses a symlink loop and a folder of another kind)
    jobs = [dataclasses.replace(j, scene_cache=str((out / SCENE_CACHE).resolve()),
                                params=config.params)
            for j in job_list(config.seed, config.episodes, config.methods, config.visible,
                              config.split, config.scenes)]
    log_path = out / EPISODES_NAME
    _check_seeds(read_records(log_path), config.seed, log_path, config.split)
    pool = open_backend(backend, config, address, runtime_env)
    if backend == "local":  # a typo is refused before config.json is written
        check_episode_fn(config.episode_fn)
    with contextlib.ExitStack() as stack:
        stack.callback(pool.close)
        if _todo(jobs, read_records(log_path)):
            pool.connect()  # a Ray address that cannot be reached is refused before any write
        created = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        stack.enter_context(batch_lock(out))  # BatchLocked: another process writes there
        try:
            return _run_locked(config, out, jobs, pool, command, progress)
        except BaseException:
            if created and all(p.name.startswith(".") for p in out.iterdir()):
                shutil.rmtree(out, ignore_errors=True)  # e.g. a full disk: no empty --out
            raise


def _todo(jobs: Sequence[Job], records: Sequence[dict[str, Any]]) -> list[Job]:
    finished = latest_by_key(records)
    return [j for j in jobs if (j.method, j.index) not in finished]


def _run_locked(config: EvaluationConfig, out: Path, jobs: list[Job], pool: Backend,
                command: Sequence[str] | None, progress: bool) -> BatchResult:
    """``run_batch`` once the folder's lock is held: the checks again (another writer may
    have finished in between), ``config.json``, then the episodes not yet in the log."""
    log_path = out / EPISODES_NAME
    check_directory(config, out)
    _check_seeds(read_records(log_path), config.seed, log_path, config.split)
    prepare_directory(config, out, seed_table(config.seed, config.episodes, config.visible,
                                             config.split),
                      command)
    existing = read_records(log_path, repair=True)  # cuts a line torn by kill -9
    finished = latest_by_key(existing)
    batch = {(j.method, j.index): finished[(j.method, j.index)] for j in jobs
             if (j.method, j.index) in finished}
    todo = [j for j in jobs if (j.method, j.index) not in batch]
    warnings_log = out / WARNINGS_LOG
    if isinstance(pool, _Pool | RayPool):
        pool.warnings_log = str(warnings_log)
    logged = count_lines(warnings_log)
    bar = Progress(len(jobs), list(batch.values()), progress)
    start = time.monotonic()
    try:
        with EpisodeLog(log_path) as log:
            for record in pool.run(todo):
                log.append(record)
                batch[record_key(record)] = record
                bar.add(record)
    finally:
        pool.close()
        bar.close()
        new = count_lines(warnings_log) - logged
        if new > 0:
            print(f"{new} warning line(s) of this run (scene generation, ...) are in "
                  f"{warnings_log}", file=sys.stderr)
    order = {(j.method, j.index): n for n, j in enumerate(jobs)}
    return BatchResult(out, len(todo), len(jobs) - len(todo), time.monotonic() - start,
                       sorted(batch.values(), key=lambda r: order[record_key(r)]))


def _check_seeds(records: list[dict[str, Any]], batch_seed: int, path: Path,
                 split: str | None = "test") -> None:
    for record in records:
        expected = episode_seed(batch_seed, int(record["index"]), split)
        if record.get("seed") != expected:
            raise InputError(f"{path}: episode {record_key(record)} has seed {record.get('seed')}"
                             f", batch seed {batch_seed} gives {expected}; use a new --out")
