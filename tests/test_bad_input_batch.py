"""Batch folders under misuse (issue 34): two writers, a dead writer's lock, an unreachable Ray
cluster, bad Ray options. Real ``occgrasp evaluate`` processes where processes matter."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from station.cli import main

ROOT = Path(__file__).resolve().parents[1]
FN = "episode_fixtures:deterministic"


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}


def _evaluate(out: Path, *extra: str, fn: str = FN, episodes: int = 2) -> list[str]:
    return [sys.executable, "-c", "from station.cli import main; main()", "evaluate",
            "--episodes", str(episodes), "--methods", "ours", "--no-progress", "--no-plots",
            "--episode-fn", fn, "--out", str(out), *extra]


def _keys(out: Path) -> list[tuple[str, int]]:
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return [(r["method"], r["index"]) for r in map(json.loads, lines)]


def test_two_writers_race_for_one_folder(tmp_path):
    """Two real `occgrasp evaluate` processes on one --out, 0.5 s apart: one runs the batch,
    the other is refused with exit 2 naming the PID that holds the folder; no episode runs
    twice."""
    out = tmp_path / "batch"
    argv = _evaluate(out, fn="episode_fixtures:slow", episodes=8)
    first = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             cwd=ROOT, env=_env())
    time.sleep(0.5)
    second = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=ROOT, env=_env())
    results = {}
    for proc in (first, second):
        stdout, stderr = proc.communicate(timeout=120)
        results[proc.pid] = (proc.returncode, stdout + stderr)
    refused = [pid for pid, (code, _) in results.items() if code == 2]
    assert len(refused) == 1, results
    (winner,) = set(results) - set(refused)
    code, text = results[refused[0]]
    assert f"PID {winner}" in text and "Traceback" not in text, text
    assert results[winner][0] in (0, 1), results[winner][1]
    keys = _keys(out)
    assert len(keys) == len(set(keys)) == 8


def test_a_dead_writers_lock_is_taken_over(tmp_path, capsys):
    out = tmp_path / "batch"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / ".lock").write_text(f"{dead.pid} somehost\n")
    argv = ["evaluate", "--episodes", "2", "--methods", "ours", "--no-progress", "--no-plots",
            "--episode-fn", FN, "--out", str(out)]
    assert main(argv) in (0, 1)
    assert f"PID {dead.pid} on somehost" in capsys.readouterr().err
    assert len(_keys(out)) == 2
    assert (out / ".lock").read_text() == ""  # released: no PID left behind


# find_spec, not importorskip: Ray read in this process before test_ray_backend's token
# environment is set would break that module's in-process sessions
needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs Ray")


@needs_ray
@pytest.mark.parametrize("address", ["127.0.0.1:1", "ray://127.0.0.1:1", "nonsense"])
def test_unreachable_ray_address_ends_fast_and_writes_nothing(tmp_path, address):
    out = tmp_path / "batch"
    start = time.monotonic()
    proc = subprocess.run(_evaluate(out, "--backend", "ray", "--address", address),
                          capture_output=True, text=True, timeout=90, cwd=ROOT, env=_env())
    assert time.monotonic() - start < 60
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2, text
    assert address in text and "Traceback" not in text
    assert not out.exists()


@needs_ray
@pytest.mark.parametrize("env, match", [
    ('{"working_dir": "/nonexistent"}', "working_dir /nonexistent does not exist"),
    ('{"workdir": "."}', "unknown field.*workdir"),
    ("{nope", "must be a JSON object"),
    ("@FILE", "env.txt"),
])
def test_bad_runtime_env_is_refused_before_any_write(tmp_path, capsys, env, match):
    import re

    bad = tmp_path / "env.txt"
    bad.write_text("{not json")
    out = tmp_path / "batch"
    argv = ["evaluate", "--episodes", "1", "--methods", "ours", "--no-progress",
            "--episode-fn", FN, "--out", str(out), "--backend", "ray",
            "--runtime-env", str(bad) if env == "@FILE" else env]
    assert main(argv) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()


def test_closed_stdout_still_writes_every_file(tmp_path):
    """`occgrasp evaluate ... | head -1`: the reader is gone before the first line; the batch's
    summary.json and plots are written all the same, and the exit is quiet (141, no trace)."""
    out = tmp_path / "batch"
    argv = _evaluate(out)
    argv.remove("--no-plots")
    read, write = os.pipe()
    os.close(read)  # every write to stdout fails with EPIPE
    proc = subprocess.run(argv, stdout=write, stderr=subprocess.PIPE, text=True, timeout=120,
                          cwd=ROOT, env=_env())
    os.close(write)
    assert proc.returncode == 141, proc.stderr
    assert "Traceback" not in proc.stderr and "Broken pipe" not in proc.stderr, proc.stderr
    assert (out / "summary.json").is_file() and (out / "pick_success_vs_visible.png").is_file()


def test_workers_are_capped_at_the_cpus_unless_forced(tmp_path, capsys):
    from station.evaluation.config import cap_workers

    argv = ["evaluate", "--episodes", "1", "--methods", "ours", "--no-progress", "--no-plots",
            "--episode-fn", FN, "--out", str(tmp_path), "--workers", "1000"]
    assert main(argv) in (0, 1)
    assert "--workers 1000 capped at" in capsys.readouterr().err
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["settings"]["workers"] == os.cpu_count()
    assert cap_workers(1000, force=True) == 1000


@pytest.mark.parametrize("error", [OSError(28, "No space left on device"),
                                   PermissionError(13, "Permission denied", "TMP")])
def test_write_errors_name_the_output_not_its_temporary_file(tmp_path, error):
    from core.atomic_io import atomic_output

    target = tmp_path / "d.json"
    with pytest.raises(OSError) as caught, atomic_output(target) as tmp:
        if error.filename == "TMP":
            error = PermissionError(13, "Permission denied", str(tmp))
        raise error
    assert caught.value.filename == str(target) and caught.value.errno == error.errno
    assert os.listdir(tmp_path) == []  # no hidden temporary file left


def test_worker_warnings_go_to_the_batch_log_not_the_terminal(tmp_path, capsys):
    argv = ["evaluate", "--episodes", "3", "--methods", "ours", "--no-progress", "--no-plots",
            "--episode-fn", "episode_fixtures:warning", "--out", str(tmp_path)]
    assert main(argv) in (0, 1)
    err = capsys.readouterr().err
    assert "a scene-generation warning" not in err
    assert f"3 warning line(s) of this run (scene generation, ...) are in {tmp_path}" in err
    lines = (tmp_path / "log.txt").read_text().splitlines()
    assert len(lines) == 3 and all("a scene-generation warning" in line for line in lines)


def test_demo_clears_only_its_own_files_and_says_when_the_viewer_closes(tmp_path, capsys,
                                                                       monkeypatch):
    import io

    from station.cli.demo import clear_demo_files, keep_viewer_up

    for name in ("perception.png", "result.json", "camera_color.png", "camera_depth.tiff",
                 "recording.html", "notes.txt", "camera.yaml"):
        (tmp_path / name).write_text("x")
    clear_demo_files(tmp_path)
    assert sorted(os.listdir(tmp_path)) == ["camera.yaml", "notes.txt"]
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))  # not a terminal: no wait
    keep_viewer_up("http://localhost:7000")
    assert "stdin is not a terminal: the viewer at http://localhost:7000 closes now" in (
        capsys.readouterr().out)


def test_full_disk_names_the_file_and_leaves_no_empty_out(tmp_path, capsys, monkeypatch):
    def no_space(fd):
        raise OSError(28, "No space left on device")

    out = tmp_path / "batch"
    monkeypatch.setattr(os, "fsync", no_space)
    argv = ["evaluate", "--episodes", "1", "--methods", "ours", "--no-progress", "--no-plots",
            "--episode-fn", FN, "--out", str(out)]
    assert main(argv) == 2
    assert f"No space left on device: {out / 'config.json'}" in capsys.readouterr().err
    assert not out.exists()


def test_bench_skips_a_level_whose_first_seeds_have_no_scene(tmp_path, capsys, monkeypatch):
    """An unreachable level (lean at 0.3 for most targets) is skipped with a message after
    LEVEL_PROBE_SEEDS seeds, not searched seed after seed."""
    from station.evaluation import occlusion_bench

    calls = []
    monkeypatch.setattr(occlusion_bench, "get_scene",
                        lambda *args, **kwargs: calls.append(args[3]) and None)
    occlusion_bench.run_occlusion_bench(tmp_path / "b", scenes=30, levels=[0.3],
                                        methods=["sift"], progress=False)
    assert len(calls) == occlusion_bench.LEVEL_PROBE_SEEDS
    assert "level 0.3 skipped: none of its first 5 seeds has a scene" in capsys.readouterr().err


@needs_ray
@pytest.mark.slow
def test_a_listening_port_that_is_no_ray_cluster_ends_in_bounded_time(tmp_path):
    """Something answers TCP at the address but speaks no Ray: Ray's join would retry for
    minutes (ignoring Ctrl-C); the watchdog ends it with exit 2 naming the address."""
    import socket

    server = socket.create_server(("127.0.0.1", 0))
    server.listen(16)
    address = f"127.0.0.1:{server.getsockname()[1]}"
    out = tmp_path / "batch"
    start = time.monotonic()
    try:
        proc = subprocess.run(_evaluate(out, "--backend", "ray", "--address", address),
                              capture_output=True, text=True, timeout=120, cwd=ROOT,
                              env={**_env(), "OCCGRASP_RAY_CONNECT_TIMEOUT_S": "15"})
    finally:
        server.close()
    assert time.monotonic() - start < 60
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2 and address in text, text[-2000:]
    assert not out.exists()


@needs_ray
@pytest.mark.slow  # starts a local Ray instance (~10-20 s)
def test_ray_worker_warnings_go_to_the_batch_log_too(tmp_path):
    out = tmp_path / "batch"
    proc = subprocess.run(_evaluate(out, "--backend", "ray", "--workers", "2",
                                    fn="episode_fixtures:warning"),
                          capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**_env(), "RAY_USAGE_STATS_ENABLED": "0"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "a scene-generation warning" not in proc.stdout + proc.stderr
    assert f"2 warning line(s) of this run (scene generation, ...) are in {out}" in proc.stderr
    assert len((out / "log.txt").read_text().splitlines()) == 2
