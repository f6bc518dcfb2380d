"""Extending the station: the grasp-source contract, the method registry, a user's detector
and planner (``examples/``) in real cycles, and the testing harness they use."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from core.errors import InputError
from perception.grasp import GraspDetections
from perception.observation import GraspObservation, as_observation, target_region
from station.testing import capture_frame, place, run_cycle, source_output, staged_station

ROOT = Path(__file__).resolve().parents[1]
TARGET = "mustard_bottle"


@pytest.fixture
def lone_target(occgrasp_scenario):
    """The mustard bottle alone at the workspace centre, a sponge 20 cm away."""
    return staged_station(place(TARGET, (0.6, 0.0)), place("sponge", (0.6, 0.2)),
                          scenario=occgrasp_scenario)


def test_observation_lifts_the_target_out_of_the_diagnostics():
    det = GraspDetections([], "too_few_matches", {"target": "a", "target_outline": [
        [0, 0], [4, 0], [4, 4]], "target_pixels": [[1, 1]], "target_depth": 0.7,
                                                  "wall_s": 0.5, "matcher": "ours"})
    obs = GraspObservation.from_detections(det)
    assert (obs.target, obs.depth, obs.wall_s, obs.reason) == ("a", 0.7, 0.5, "too_few_matches")
    assert obs.outline.shape == (3, 2) and obs.pixels.shape == (1, 2)
    assert obs.diagnostics == {"matcher": "ours"}  # the rest stays free-form
    assert as_observation(obs) is obs and as_observation(None).reason == "no_candidates"


def test_a_source_without_an_outline_is_marked_from_its_candidates(lone_target):
    obs = source_output("ours", lone_target)
    assert obs.target == TARGET and obs.outline is not None and obs.candidates
    bare = GraspObservation(obs.candidates)  # candidates only: no outline, pixels or depth
    frame = capture_frame(lone_target)
    outline, pixels, depth = target_region(bare, frame.K, frame.X_WC)
    assert outline is not None and len(pixels) == len(obs.candidates) and depth is None
    on_target = frame.label[pixels[:, 1].astype(int), pixels[:, 0].astype(int)]
    assert np.all(on_target == lone_target.object_label(TARGET))
    out = run_cycle(lone_target, bare)  # the camera-only cycle plans and picks with that
    assert out.mode == "DONE" and TARGET in out.in_bin, out.reason


def test_methods_resolve_by_name_matcher_or_factory(monkeypatch):
    from perception.matching import MATCHERS, SiftMatcher
    from station.tasks.methods import builtin_methods, check_methods, resolve_method

    assert builtin_methods()[:4] == ("oracle", "sift", "paper", "ours")
    assert resolve_method("oracle").truth and resolve_method("ours").matcher == "ours"
    monkeypatch.setitem(MATCHERS, "another", SiftMatcher)  # e.g. xfeat: no more code needed
    assert resolve_method("another").matcher == "another"
    mine = resolve_method("examples.custom_detector:make")
    assert not mine.truth and mine.matcher is None and mine.name == "examples.custom_detector:make"
    for bad, match in (("nope", "unknown method 'nope'"),
                       ("examples.custom_detector:missing", "cannot load 'missing'"),
                       ("no_such_module:make", "cannot load 'make'")):
        with pytest.raises(InputError, match=match):
            check_methods(["ours", bad])


def test_a_factory_without_an_observation_port_is_refused(lone_target):
    from pydrake.systems.framework import LeafSystem

    from station.tasks.methods import Method, build_source

    with pytest.raises(InputError, match="output port named 'observation'"):
        build_source(Method("x:y", lambda ctx: LeafSystem()), lone_target.intrinsics(), ".",
                     None, lone_target.scenario)


def test_bad_method_exits_2_before_any_episode(tmp_path, capsys):
    from station.cli import main

    out = tmp_path / "out"
    assert main(["evaluate", "--episodes", "1", "--methods", "ours,nope", "--out",
                 str(out)]) == 2
    assert "nope" in capsys.readouterr().err and not out.exists()


def test_the_custom_detector_picks_in_the_full_cycle(lone_target):
    from examples.custom_detector import BlobGrasp

    obs = source_output(BlobGrasp(lone_target.intrinsics()), lone_target)
    assert len(obs.candidates) == 1 and obs.outline is not None and obs.depth > 0.5
    out = run_cycle(lone_target, BlobGrasp(lone_target.intrinsics()))
    assert out.mode == "DONE" and out.in_bin == [TARGET], out.reason
    assert out.status.grasp_source == "blob"


def test_the_planner_hook_is_called_in_a_real_cycle(lone_target):
    from examples.custom_planner import CentreFirst

    planner = CentreFirst()
    out = run_cycle(lone_target, "ours", planner=planner)
    assert planner.calls >= 1 and out.cycle.planner is planner
    assert out.mode == "DONE" and TARGET in out.in_bin, out.reason


def test_evaluate_runs_a_user_method_from_the_repo_root(tmp_path, monkeypatch):
    """``--methods examples.custom_detector:make`` as the README gives it: workers import
    the module from the current directory; records carry the method string as given."""
    from station.cli import main

    monkeypatch.chdir(ROOT)
    out = tmp_path / "mine"
    assert main(["evaluate", "--methods", "examples.custom_detector:make", "--episodes", "1",
                 "--out", str(out), "--no-progress", "--no-plots"]) in (0, 1)
    (record,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert record["status"] == "ok", record.get("traceback")
    assert record["method"] == "examples.custom_detector:make"
    assert os.getcwd() == str(ROOT)


def test_params_name_fields_of_the_episode_config(tmp_path, capsys):
    from station.cli import main

    out = tmp_path / "out"
    assert main(["evaluate", "--episodes", "1", "--methods", "ours", "--out", str(out),
                 "--episode-fn", "station.tasks.clear:run_round",
                 "--params", '{"objectz": 3}']) == 2
    assert "objectz not a field" in capsys.readouterr().err and not out.exists()
    assert main(["evaluate", "--episodes", "1", "--methods", "ours", "--out", str(out),
                 "--params", "[1]"]) == 2
    assert "--params must be a JSON object" in capsys.readouterr().err


def test_an_episode_plans_with_the_planner_its_config_names(monkeypatch):
    """``--planner module:factory`` reaches the cycle: run_episode builds the planner from
    the config's spec and PLAN calls it (a probe subclass of the example counts)."""
    import examples.custom_planner as custom
    from station.tasks.single import EpisodeConfig, run_episode

    calls = []

    class Probe(custom.CentreFirst):
        def __call__(self, *args, **kw):
            calls.append(1)
            return super().__call__(*args, **kw)

    monkeypatch.setattr(custom, "Probe", Probe, raising=False)
    record = run_episode(EpisodeConfig(method="ours", visible_fraction=0.5,
                                       planner="examples.custom_planner:Probe"), 1)
    assert calls, record.get("reason")
    assert record["final_mode"] in ("DONE", "FAILED")


def test_evaluate_and_demo_refuse_a_planner_that_does_not_load(tmp_path, capsys):
    from station.cli import main

    out = tmp_path / "out"
    assert main(["evaluate", "--episodes", "1", "--planner", "examples.custom_planner:Nope",
                 "--out", str(out)]) == 2
    assert "planner 'examples.custom_planner:Nope'" in capsys.readouterr().err
    assert not out.exists()
    assert main(["demo", "--headless", "--planner", "plan_pick", "--out", str(out)]) == 2
    assert "module:factory" in capsys.readouterr().err and not out.exists()
