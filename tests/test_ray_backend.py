"""The Ray backend: same records as ``local``, failures recorded, a killed node survived.

Every Ray instance here runs on this machine (at most 2 CPUs) and is stopped by its own process
ids, also when a test fails. Token authentication uses a token file made for the test session.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from station.cli import main
from station.evaluation.config import EvaluationConfig
from station.evaluation.records import read_records, record_key, strip_timings
from station.evaluation.runner import run_batch

needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason="Ray not installed (pip install 'occgrasp[ray]')")
TESTS = Path(__file__).resolve().parent
FN = "episode_fixtures:"
RAY = str(Path(sys.executable).with_name("ray"))


def _comparable(record: dict) -> dict:
    """A record without timings and where it ran (host, retry note)."""
    return {k: v for k, v in strip_timings(record).items() if k not in ("host", "retried_after")}


@pytest.fixture(scope="module")
def ray_env(tmp_path_factory):
    """Environment for Ray processes: token auth with a fresh token file, test fixtures
    importable, no usage stats; also applied to this process while the module runs."""
    token = tmp_path_factory.mktemp("ray_auth") / "token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    env = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token),
           "RAY_USAGE_STATS_ENABLED": "0",
           "PYTHONPATH": os.pathsep.join([str(TESTS), str(TESTS.parent)])}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update({k: v for k, v in env.items() if k != "PYTHONPATH"})
    yield {**os.environ, **env}
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _descendants(pid: int) -> list[int]:
    """Process ids below ``pid`` (from /proc), children first."""
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        parents.setdefault(ppid, []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def _sigkill(pids) -> None:
    """SIGKILL each of ``pids``, skipping those already gone."""
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)


def _name(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode()
    except OSError:
        return ""


class RayNode:
    """One ``ray start --block`` process (a Ray node) with its own temp dir and log."""

    def __init__(self, args: list[str], temp_dir: Path, env: dict) -> None:
        temp_dir.mkdir(parents=True)
        self.log_path = temp_dir / "ray_start.log"
        with open(self.log_path, "w") as log:
            self.proc = subprocess.Popen(
                [RAY, "start", "--block", "--num-cpus", "1", "--temp-dir", str(temp_dir),
                 "--object-store-memory", str(100 * 2**20), "--disable-usage-stats", *args],
                env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.pids: set[int] = set()

    def wait_started(self, timeout_s: float = 120.0) -> None:
        deadline = time.monotonic() + timeout_s
        while "Ray runtime started" not in self.log_path.read_text():
            assert self.proc.poll() is None, self.log_path.read_text()[-3000:]
            assert time.monotonic() < deadline, "ray start timed out"
            time.sleep(0.2)
        self.remember()

    def remember(self) -> None:
        """Note the node's processes now, so ``stop`` finds them after re-parenting."""
        self.pids.update(_descendants(self.proc.pid))

    def raylet(self) -> int:
        pids = [p for p in _descendants(self.proc.pid) if _name(p).endswith("/raylet")]
        assert len(pids) == 1, pids
        return pids[0]

    def stop(self) -> None:
        """SIGTERM ``ray start`` (it stops its processes), then SIGKILL any left, by pid."""
        self.remember()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists()
                                                  for p in self.pids):
            time.sleep(0.2)
        _sigkill(self.pids)


@pytest.fixture
def two_node_cluster(ray_env):
    """A head and a second node on this machine, 1 CPU each; yields (address, head, worker).

    Temp dirs are short (Ray's socket paths must fit in 107 bytes) and removed afterwards."""
    port, nodes = _free_port(), []
    root = Path(tempfile.mkdtemp(prefix="ogray-", dir="/tmp"))
    try:
        head = RayNode(["--head", "--port", str(port), "--include-dashboard", "false",
                        "--ray-client-server-port", str(_free_port())], root / "h", ray_env)
        nodes.append(head)
        head.wait_started()
        worker = RayNode(["--address", f"127.0.0.1:{port}"], root / "w", ray_env)
        nodes.append(worker)
        worker.wait_started()
        yield f"127.0.0.1:{port}", head, worker
    finally:
        for node in reversed(nodes):
            node.stop()
        shutil.rmtree(root, ignore_errors=True)


def _config(**kw) -> EvaluationConfig:
    kw.setdefault("seed", 11)
    kw.setdefault("timeout_s", 60.0)
    kw.setdefault("workers", 2)
    kw.setdefault("methods", ("oracle", "ours"))
    return EvaluationConfig(**kw)


@needs_ray
def test_local_and_ray_give_identical_records(tmp_path, ray_env, capsys):
    local = run_batch(_config(episodes=4, episode_fn=FN + "deterministic"), tmp_path / "local",
                      command=["pytest"], progress=False)
    argv = ["evaluate", "--episodes", "4", "--methods", "oracle,ours", "--workers", "2",
            "--seed", "11", "--timeout", "60", "--out", str(tmp_path / "ray"),
            "--episode-fn", FN + "deterministic", "--no-progress", "--no-plots",
            "--backend", "ray"]
    assert main(argv) == 0
    assert "8 episodes run, 0 resumed" in capsys.readouterr().out
    records = read_records(tmp_path / "ray" / "episodes.jsonl")
    assert sorted(record_key(r) for r in records) == sorted(record_key(r) for r in local.records)
    by_key = {record_key(r): r for r in records}
    assert [_comparable(by_key[record_key(r)]) for r in local.records] == [
        _comparable(r) for r in local.records]
    assert all(r["host"] == socket.gethostname() for r in records)
    assert main(argv) == 0  # resume on ray: nothing left to run
    assert "0 episodes run, 8 resumed" in capsys.readouterr().out


@needs_ray
def test_ray_records_timeouts_errors_and_dead_workers(tmp_path, ray_env):
    methods = ("ok", "raise", "hang", "die")
    result = run_batch(_config(episodes=1, methods=methods, episode_fn=FN + "chaos",
                               timeout_s=2.0), tmp_path, command=["pytest"], progress=False,
                       backend="ray")
    status = {r["method"]: r for r in result.records}
    assert {m: r["status"] for m, r in status.items()} == {
        "ok": "ok", "raise": "error", "hang": "timeout", "die": "crashed"}
    assert "RuntimeError: boom" in status["raise"]["reason"]
    assert status["hang"]["reason"].startswith("timeout") and \
        status["hang"]["wall_seconds"] >= 2.0
    assert "WorkerCrashedError" in status["die"]["reason"]
    assert "(after 2 attempts)" in status["die"]["reason"]  # retried once, then recorded
    assert "WorkerCrashedError" in status["die"]["retried_after"]
    assert len(read_records(tmp_path / "episodes.jsonl")) == 4


@needs_ray
@pytest.mark.slow  # one real oracle and one real ours episode per backend (~1 min idle)
def test_real_episodes_same_on_both_backends(tmp_path, ray_env):
    config = _config(episodes=1, timeout_s=600.0)  # the default episode function
    local = run_batch(config, tmp_path / "local", command=["pytest"], progress=False)
    on_ray = run_batch(config, tmp_path / "ray", command=["pytest"], progress=False,
                       backend="ray")
    assert local.status_counts == {"ok": 2}, [r["reason"] for r in local.records]
    assert [_comparable(r) for r in on_ray.records] == [_comparable(r) for r in local.records]


def test_ray_backend_bad_input_exits_2(tmp_path, capsys, monkeypatch):
    base = ["evaluate", "--episodes", "1", "--methods", "ours", "--no-progress",
            "--episode-fn", FN + "deterministic"]
    cases = [(["--backend", "spark"], "unknown backend"),
             (["--address", "auto"], "need --backend ray"),
             (["--backend", "ray", "--runtime-env", "{not json"], "runtime-env")]
    if importlib.util.find_spec("ray") is None:
        cases = cases[:2]
    for n, (extra, message) in enumerate(cases):
        assert main([*base, "--out", str(tmp_path / str(n)), *extra]) == 2
        assert message in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    assert main([*base, "--out", str(tmp_path / "no_ray"), "--backend", "ray"]) == 2
    assert "pip install 'occgrasp[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "no_ray").exists()


@needs_ray
@pytest.mark.slow  # two Ray nodes, ~40 s on a busy 2-core machine
def test_batch_survives_a_killed_worker_node(tmp_path, two_node_cluster, ray_env):
    address, head, worker = two_node_cluster
    out = tmp_path / "out"
    argv = ["evaluate", "--episodes", "12", "--methods", "ours", "--seed", "5", "--out",
            str(out), "--episode-fn", FN + "paced", "--no-progress", "--no-plots",
            "--backend", "ray", "--address", address]
    log = open(tmp_path / "driver.log", "w")  # a file: a full pipe would block the driver
    driver = subprocess.Popen([sys.executable, "-c", "from station.cli import main; main()",
                               *argv], env=ray_env, stdout=log, stderr=subprocess.STDOUT,
                              start_new_session=True)
    try:
        raylet = worker.raylet()
        deadline = time.monotonic() + 180
        # kill the node while it runs an episode, after at least one episode is on file
        while not (len(read_records(out / "episodes.jsonl")) >= 1 and any(
                _name(p).startswith("ray::episode_task") for p in _descendants(raylet))):
            assert driver.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        worker.remember()
        # the node dies with its workers (a worker outliving its raylet for a moment can
        # still hand its result to the driver, so killing the raylet alone is a race)
        _sigkill([raylet, *_descendants(raylet)])
        driver.wait(timeout=300)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
        log.close()
    assert driver.returncode == 0, (tmp_path / "driver.log").read_text()[-3000:]
    records = read_records(out / "episodes.jsonl")
    assert sorted(record_key(r) for r in records) == [("ours", i) for i in range(12)]
    assert all(r["status"] == "ok" for r in records), [r["reason"] for r in records]
    retried = [r for r in records if r.get("retried_after")]
    assert retried and all(r["retried_after"].startswith("crashed") for r in retried)


class _StartNotes:
    """What ``episode_task`` tells the driver's tracker actor (``tracker.started.remote``)."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.started = self

    def remote(self, *args) -> None:
        self.calls.append(args)


def test_a_worker_without_the_drivers_scenario_file_loads_its_text(tmp_path, monkeypatch):
    """An object set's scenario is a file in the driver's cache; a worker on another
    machine (here: another cache folder, the driver's path gone) writes the same text into
    its own cache and loads that."""
    from station.evaluation.ray_backend import episode_task
    from station.sim.object_sets import scenario_text_file

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "driver"))
    text = (TESTS.parent / "station" / "scenarios" / "ycb.yaml").read_text()
    driver_path = scenario_text_file(text)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "worker"))
    shutil.rmtree(tmp_path / "driver")
    job = {"method": "ours", "index": 0, "seed": 3, "visible_target": 0.5}
    notes = _StartNotes()
    kind, record = episode_task(FN + "scenario_echo", str(driver_path), job, [str(TESTS)],
                                notes, 7, None, text)
    assert kind == "record" and record["status"] == "ok", record
    assert record["scenario_text"] == text
    assert record["scenario_path"].startswith(str(tmp_path / "worker"))
    assert notes.calls and notes.calls[0][0] == 7
