"""Batch evaluation: seeds, determinism, resume, failure isolation, report numbers, CLI."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from core.errors import InputError
from station.cli import main
from station.evaluation.config import EvaluationConfig
from station.evaluation.records import read_records, record_key, strip_timings
from station.evaluation.report import summarize, write_report
from station.evaluation.runner import run_batch
from station.evaluation.seeds import episode_seed, job_list
from station.evaluation.stats import bin_index, wilson_interval

TESTS = Path(__file__).resolve().parent
FIXTURE = TESTS / "data" / "episodes_fixture.jsonl"
FN = "episode_fixtures:"


def _config(episodes: int = 3, methods: tuple[str, ...] = ("oracle", "ours"),
            fn: str = "deterministic", **kw) -> EvaluationConfig:
    kw.setdefault("seed", 11)
    kw.setdefault("timeout_s", 30.0)
    kw.setdefault("workers", 2)
    return EvaluationConfig(episodes=episodes, methods=methods, episode_fn=FN + fn, **kw)


def _run(config: EvaluationConfig, out: Path):
    return run_batch(config, out, command=["pytest"], progress=False)


def _keys(path: Path) -> list[tuple[str, int]]:
    return [record_key(r) for r in read_records(path)]


def test_seeds_depend_only_on_batch_seed_and_index():
    assert episode_seed(5, 3) == episode_seed(5, 3)
    assert len({episode_seed(5, 3), episode_seed(6, 3), episode_seed(5, 4)}) == 3
    small = job_list(5, 3, ("a", "b"), (0.3, 1.0))
    big = job_list(5, 4, ("a", "b"), (0.3, 1.0))
    assert big[:6] == small
    assert [(j.method, j.index) for j in small[:3]] == [("a", 0), ("b", 0), ("a", 1)]
    assert small[0].seed == small[1].seed and small[0].visible_target == small[1].visible_target
    assert all(0.3 <= j.visible_target <= 1.0 for j in big)
    assert len({j.visible_target for j in big}) == 4


def test_wilson_interval_and_bins():
    lo, hi = wilson_interval(7, 10)
    assert (round(lo, 3), round(hi, 3)) == (0.397, 0.892)
    assert wilson_interval(0, 0) is None
    assert wilson_interval(0, 1)[0] == 0.0 and wilson_interval(2, 2)[1] == 1.0
    assert [bin_index(v) for v in (0.1, 0.3, 0.4999, 0.5, 0.7, 0.9, 1.0)] == [0, 1, 1, 2, 3, 4, 4]


def test_same_seed_gives_identical_records(tmp_path):
    first = _run(_config(episodes=4), tmp_path / "a")
    second = _run(_config(episodes=4, workers=1), tmp_path / "b")
    assert first.ran == second.ran == 8 and first.status_counts == {"ok": 8}
    assert [strip_timings(r) for r in first.records] == [strip_timings(r) for r in second.records]
    assert first.records != [strip_timings(r) for r in first.records]  # timings were stripped
    on_disk = {record_key(r): r for r in read_records(tmp_path / "a" / "episodes.jsonl")}
    assert on_disk == {record_key(r): r for r in first.records}
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    assert config["command"] == ["pytest"] and "--episodes 4" in config["canonical_command"]
    assert {"occgrasp", "drake", "torch", "opencv", "numpy", "python"} <= set(config["versions"])
    assert config["seeds"]["episode_seeds"] == [episode_seed(11, i) for i in range(4)]
    other = _run(_config(episodes=4, seed=12), tmp_path / "c")
    assert [strip_timings(r) for r in other.records] != [strip_timings(r) for r in first.records]


def test_resume_runs_only_missing_episodes(tmp_path):
    log = tmp_path / "episodes.jsonl"
    assert _run(_config(episodes=2), tmp_path).ran == 4  # "interrupted" after 2 scenes
    result = _run(_config(episodes=5), tmp_path)
    assert (result.ran, result.skipped) == (6, 4)
    assert len(_keys(log)) == len(set(_keys(log))) == 10
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join(lines[:-1]) + '{"method": "oracle", "ind')  # lost + torn last line
    result = _run(_config(episodes=5), tmp_path)
    assert result.ran == 1 and len(result.records) == 10
    assert sorted(_keys(log)) == sorted(set(_keys(log))) and len(_keys(log)) == 10


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_kill_9_of_parent_loses_only_episodes_in_flight(tmp_path):
    out = tmp_path / "run"
    argv = ["evaluate", "--episodes", "16", "--methods", "ours", "--workers", "2", "--seed", "3",
            "--out", str(out), "--episode-fn", FN + "slow", "--no-progress", "--no-plots"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), str(TESTS.parent)])}
    proc = subprocess.Popen([sys.executable, "-c", "from station.cli import main; main()", *argv],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = out / "episodes.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not log.exists() or log.read_text().count("\n") < 2):
        time.sleep(0.05)
    workers = _children(proc.pid)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(_keys(log))
    assert 2 <= done < 16
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers), "workers outlived their parent"
    assert main(argv) == 0
    assert sorted(_keys(log)) == [("ours", i) for i in range(16)]


def test_raise_timeout_and_dead_workers_are_recorded_and_batch_completes(tmp_path):
    methods = ("ok", "raise", "hang", "die", "kill")
    result = _run(_config(episodes=2, methods=methods, fn="chaos", timeout_s=1.0), tmp_path)
    by_method: dict[str, list[dict]] = {}
    for record in result.records:
        by_method.setdefault(record["method"], []).append(record)
    assert len(result.records) == 10 and result.ran == 10
    expected = {"ok": "ok", "raise": "error", "hang": "timeout", "die": "crashed",
                "kill": "crashed"}
    assert {m: {r["status"] for r in rs} for m, rs in by_method.items()} == {
        m: {s} for m, s in expected.items()}
    assert all(r["pick_success"] is False for m in methods[1:] for r in by_method[m])
    assert all("RuntimeError: boom" in r["reason"] and "raising" in r["traceback"]
               for r in by_method["raise"])
    assert all(r["reason"].startswith("timeout") and r["wall_seconds"] >= 1.0
               for r in by_method["hang"])
    assert all("code 7" in r["reason"] for r in by_method["die"])
    assert all("SIGKILL" in r["reason"] for r in by_method["kill"])
    summary = write_report(tmp_path, plots=False, echo=False)
    assert summary["methods"]["hang"]["status"]["timeout"] == 2


def test_a_worker_is_replaced_after_its_share_of_episodes(tmp_path):
    """pydrake leaks each episode's diagram, so no worker runs more than WORKER_MAX_JOBS."""
    from station.evaluation.jobs import WORKER_MAX_JOBS

    episodes = WORKER_MAX_JOBS + 5
    result = _run(_config(episodes=episodes, methods=("ours",), fn="worker_pid", workers=1),
                  tmp_path)
    assert result.ran == episodes and {r["status"] for r in result.records} == {"ok"}
    per_worker = Counter(r["worker_pid"] for r in result.records)
    assert len(per_worker) == 2 and max(per_worker.values()) == WORKER_MAX_JOBS


def test_seeds_without_a_scene_are_recorded_and_scored_for_no_method(tmp_path):
    _run(_config(episodes=6, fn="sceneless"), tmp_path)
    records = read_records(tmp_path / "episodes.jsonl")
    unscored = [r for r in records if r["status"] == "no_scene"]
    assert unscored and all(r["seed"] % 2 == 0 and "no_scene" in r["reason"]
                            and "traceback" not in r for r in unscored)
    summary = write_report(tmp_path, plots=False, echo=False)
    for method in ("oracle", "ours"):
        m = summary["methods"][method]
        rs = [r for r in records if r["method"] == method and r["status"] == "ok"]
        assert m["episodes"] == len(rs) == 6 - m["status"]["no_scene"]
        assert m["pick_success"] == pytest.approx(
            sum(r["pick_success"] for r in rs) / len(rs), abs=1e-4)


def test_summary_counts_graspable_scenes_apart():
    from station.evaluation.report import format_table, summarize_method

    def rec(i, picked, graspable):
        return {"method": "ours", "index": i, "seed": i, "status": "ok",
                "pick_success": picked, "graspable": graspable, "wall_seconds": 1.0}

    records = [rec(0, True, True), rec(1, False, True), rec(2, True, False),
               rec(3, False, False), rec(4, False, False)]
    m = summarize_method(records)
    assert (m["episodes"], m["pick_success"]) == (5, 0.4)
    assert (m["graspable"], m["pick_success_graspable"]) == (2, 0.5)
    assert "2 of 5 scenes graspable" in format_table({"methods": {"ours": m}})
    unknown = summarize_method([{**r, "graspable": None} for r in records])
    assert unknown["graspable"] is None and unknown["pick_success_graspable"] is None


def test_resume_with_different_settings_is_refused(tmp_path):
    _run(_config(episodes=2), tmp_path)
    for changed in ({"seed": 12}, {"visible": (0.5, 1.0)}, {"timeout_s": 5.0},
                    {"fn": "slow"}):
        with pytest.raises(InputError, match="different settings"):
            _run(_config(episodes=2, **changed), tmp_path)
    assert _run(_config(episodes=3, workers=1, methods=("ours",)), tmp_path).ran == 1
    stray = tmp_path / "stray"
    stray.mkdir()
    shutil.copy(FIXTURE, stray / "episodes.jsonl")
    with pytest.raises(InputError, match="config.json"):
        _run(_config(), stray)


def test_report_numbers_from_fixture(tmp_path, capsys):
    summary = summarize(read_records(FIXTURE), workers=2, methods=("ours", "sift"))
    ours, sift = summary["methods"]["ours"], summary["methods"]["sift"]
    assert (ours["episodes"], ours["pick_success"], ours["detection_success"]) == (10, 0.7, 0.8889)
    assert ours["pick_success_ci95"] == pytest.approx([0.397, 0.892], abs=5e-4)
    assert ours["by_visible"] == {
        "0.3-0.5": {"n": 3, "pick_success": 0.6667, "ci95": [0.2077, 0.9385]},
        "0.5-0.7": {"n": 3, "pick_success": 0.6667, "ci95": [0.2077, 0.9385]},
        "0.7-0.9": {"n": 2, "pick_success": 0.5, "ci95": [0.0945, 0.9055]},
        "0.9-1.0": {"n": 2, "pick_success": 1.0, "ci95": [0.3424, 1.0]},
    }
    assert ours["episodes_per_min"] == pytest.approx(60 * 2 / 2.8, abs=1e-3)
    assert ours["mean_stage_wall_s"] == {"perceive": 0.2333, "plan": 0.4, "execute": 1.0}
    assert (ours["occluder_disturbed"], ours["mean_retries"]) == (0.1111, 0.2222)
    assert ours["status"] == {"ok": 9, "error": 0, "timeout": 1, "crashed": 0, "no_scene": 0}
    # sift's sixth episode raised (status error): shown as an error, outside the pick rate
    assert (sift["episodes"], sift["pick_success"], sift["detection_success"]) == (5, 0.6, 0.6)
    assert sift["errors"] == sift["status"]["error"] == 1
    assert sift["by_visible"]["0.3-0.5"] == {"n": 3, "pick_success": 0.3333,
                                             "ci95": [0.0615, 0.7923]}
    assert list(sift["by_visible"]) == ["0.3-0.5", "0.9-1.0"]
    assert sift["episodes_per_min"] == pytest.approx(80.0)  # the error's 0.5 s not counted
    shutil.copy(FIXTURE, tmp_path / "episodes.jsonl")
    written = write_report(tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text()) == written
    assert written["methods"]["ours"]["by_visible"] == ours["by_visible"]
    table = capsys.readouterr().out
    assert "ours" in table and "[0.397, 0.892]" in table and "0.67 (3) [0.21, 0.94]" in table
    for name in ("pick_success_vs_visible.png", "stage_times.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_evaluate_then_report(tmp_path):
    out = tmp_path / "cli"
    argv = ["evaluate", "--episodes", "3", "--methods", "oracle,ours", "--workers", "2",
            "--seed", "4", "--out", str(out), "--episode-fn", FN + "deterministic",
            "--no-progress"]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["methods"]) == ["oracle", "ours"]
    assert summary["methods"]["ours"]["episodes"] == 3
    assert {"pick_success", "by_visible", "episodes_per_min", "mean_stage_wall_s"} <= set(
        summary["methods"]["ours"])
    for name in ("pick_success_vs_visible.png", "stage_times.png"):
        assert (out / name).stat().st_size > 1000
    (out / "summary.json").unlink()
    assert main(["report", str(out)]) == 0 and (out / "summary.json").exists()


@pytest.mark.parametrize("extra", [
    ["--visible", "0.9:0.3"], ["--visible", "abc"], ["--visible", "0.2:1.5"],
    ["--methods", "oracle,magic"], ["--methods", "ours,ours"], ["--episodes", "0"],
    ["--workers", "x"], ["--timeout", "-1"], ["--episode-fn", "nocolon"],
    ["--episode-fn", FN + "no_such_function"], ["--scenario", "/nonexistent.yaml"],
])
def test_cli_bad_input_exits_2(tmp_path, capsys, extra):
    argv = ["evaluate", "--episodes", "1", "--methods", "ours", "--out", str(tmp_path / "o"),
            "--episode-fn", FN + "deterministic", "--no-progress", *extra]
    assert main(argv) == 2
    assert "error:" in capsys.readouterr().err


def test_report_of_missing_directory_exits_2(tmp_path):
    assert main(["report", str(tmp_path / "nothing")]) == 2


def test_report_combines_directories_into_a_folder_of_its_own(tmp_path, capsys):
    """Two evaluation directories (the fixture's batch twice) summarised together into
    --out: every episode of both counts, the directories are left as they were, and what
    cannot be combined exits 2 naming why, writing nothing."""
    dirs = [tmp_path / "a", tmp_path / "b"]
    for d in dirs:
        d.mkdir()
        shutil.copy(FIXTURE, d / "episodes.jsonl")
    before = {p: p.read_bytes() for d in dirs for p in d.iterdir()}
    out = tmp_path / "both"
    assert main(["report", *map(str, dirs), "--out", str(out), "--no-plots"]) == 0
    single = summarize(read_records(FIXTURE), methods=("ours", "sift"))["methods"]["ours"]
    both = json.loads((out / "summary.json").read_text())["methods"]["ours"]
    assert both["episodes"] == 2 * single["episodes"] == 20
    assert both["pick_success"] == single["pick_success"]
    assert both["by_visible"]["0.3-0.5"]["n"] == 2 * single["by_visible"]["0.3-0.5"]["n"]
    assert json.loads((out / "combined_from.json").read_text())["sources"] == list(map(str, dirs))
    assert {p: p.read_bytes() for d in dirs for p in d.iterdir()} == before
    capsys.readouterr()
    assert main(["report", *map(str, dirs)]) == 2  # several, and no --out
    assert "--out" in capsys.readouterr().err
    assert main(["report", str(dirs[0]), "--out", str(dirs[1])]) == 2  # onto a batch
    assert "episodes.jsonl" in capsys.readouterr().err
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "summary.json").write_text("{}")  # a user's file of the same name
    assert main(["report", *map(str, dirs), "--out", str(mine)]) == 2
    assert "other files" in capsys.readouterr().err and (mine / "summary.json").read_text() == "{}"
    assert main(["report", *map(str, dirs), "--out", str(out), "--no-plots"]) == 0  # again
    clear = tmp_path / "clear"
    clear.mkdir()
    (clear / "episodes.jsonl").write_text(json.dumps(
        {"method": "ours", "index": 0, "task": "clear", "family": "pile", "status": "ok",
         "attempts": [], "n_objects": 5, "wall_seconds": 1.0}) + "\n")
    assert main(["report", str(dirs[0]), str(clear), "--out", str(tmp_path / "mixed")]) == 2
    assert "clear-the-table" in capsys.readouterr().err and not (tmp_path / "mixed").exists()
