"""Clear-the-table: the no-target detector, the attempt judge and a full round."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.errors import InputError


def _box():
    from planning.cell_model import BinBox

    return BinBox(center=np.array([0.1, -0.6]), half=np.array([0.15, 0.1]), floor_z=0.02,
                  top_z=0.2)


def test_judge_attempt():
    from station.truth.clear_judge import judge_attempt, on_table

    box = _box()
    start = {"a": np.array([0.6, 0.0, 0.03]), "b": np.array([0.6, 0.1, 0.03]),
             "c": np.array([0.1, -0.6, 0.05])}  # c already in the bin
    ok = judge_attempt(start, {**start, "a": np.array([0.12, -0.62, 0.05])}, box)
    assert ok["success"] and ok["picked"] == "a" and ok["reason"] is None
    assert on_table({**start, "a": np.array([0.12, -0.62, 0.05])}, box) == ["b"]
    piled = judge_attempt(start, {**start, "a": np.array([0.12, -0.62, 0.32])}, box)
    assert piled["success"] and piled["picked"] == "a"  # on the bin's contents, above its rim
    held = judge_attempt(start, {**start, "a": np.array([0.12, -0.62, 0.4])}, box)
    assert not held["success"] and held["collateral"]["lifted"] == ["a"]
    both = judge_attempt(start, {"a": np.array([0.12, -0.62, 0.05]),
                                 "b": np.array([0.08, -0.58, 0.08]), "c": start["c"]}, box)
    assert not both["success"] and both["picked"] is None
    assert both["collateral"]["in_bin"] == ["a", "b"] and "together" in both["reason"]
    lifted = judge_attempt(start, {**start, "a": np.array([0.12, -0.62, 0.05]),
                                   "b": np.array([0.6, 0.1, 0.2])}, box)
    assert not lifted["success"] and lifted["collateral"]["lifted"] == ["b"]
    miss = judge_attempt(start, {**start, "b": np.array([0.65, 0.1, 0.03]),
                                 "a": np.array([0.6, 0.0, -0.4])}, box)
    assert not miss["success"] and miss["reason"] == "nothing went into the bin"
    assert miss["collateral"]["moved"] == ["a", "b"] and miss["collateral"]["fallen"] == ["a"]
    assert on_table({**start, "a": np.array([0.6, 0.0, -0.4])}, box) == ["b"]


def test_round_settings(scenario):
    from station.evaluation.runner import resolve_episode_fn
    from station.tasks.clear import EPISODE_FN, EpisodeConfig, clear_scenario, task_params

    two = clear_scenario(scenario, 2, seed=5)
    assert len(two.scene.objects) == 2 and two.scene.objects == clear_scenario(
        scenario, 2, seed=5).scene.objects
    five = clear_scenario(scenario, 5, seed=5).scene
    assert (five.min_objects, five.max_objects) == (5, 5)
    for bad in (0, 10):
        with pytest.raises(InputError, match="1..9 objects"):
            task_params(bad)
    fn, config_cls = resolve_episode_fn(EPISODE_FN)
    assert fn.__name__ == "run_round" and config_cls is EpisodeConfig
    assert task_params(3) == {"objects": 3, "retries": 0, "pushes": 1}
    assert EpisodeConfig(**task_params(3)).objects == 3
    with pytest.raises(AttributeError):  # the invented names of before are gone
        resolve_episode_fn("station.tasks.clear:clear_round_3_pushes_1")


def test_round_stop_rule():
    """Two executed misses in a row end a round; a failed plan skips its object instead."""
    from station.tasks.clear import EpisodeConfig, Round

    book = Round(EpisodeConfig(objects=2))
    miss = {"success": False, "placed": False, "executed": True, "target": "a"}
    book.add(miss)
    book.add({"success": False, "placed": False, "executed": False, "target": "b"})  # refused
    assert book.skip == ["b"] and book.go_on(["a", "b"])
    book.add({"success": True, "placed": True, "executed": True, "target": "a"})
    assert book.skip == [] and book.failures == 0
    book.add(miss)
    book.add(miss)
    assert not book.go_on(["b"]) and book.end == "2 consecutive failed attempts"
    assert not Round(EpisodeConfig(objects=2)).go_on([])


def test_an_attempt_is_one_grasp_by_default():
    """Rounds count grasps as VGN does: a missed grasp ends its attempt (no retry inside it)
    unless ``retries`` or the pick overrides say otherwise."""
    from planning.pick_modes import pick_config
    from station.tasks.clear import EpisodeConfig, attempt_pick

    assert pick_config(attempt_pick(EpisodeConfig())).max_retries == 0
    assert pick_config(attempt_pick(EpisodeConfig(retries=2))).max_retries == 2
    assert pick_config(attempt_pick(EpisodeConfig())).firm_under_cover  # all goes in the bin
    assert attempt_pick(EpisodeConfig(pick={"max_retries": 1}))["max_retries"] == 1


def test_a_retry_whose_grasps_were_all_refused_skips_its_object():
    """A missed grasp counts as a failure; the object the look after it found, with every
    grasp refused by the planner, is skipped by the next looks (cleared by a pick)."""
    from planning.pick_modes import PickStatus
    from station.tasks.attempts import attempt_entry, plan_failed
    from station.tasks.clear import EpisodeConfig, Round

    looks = ["HOME", "PERCEIVE", "PLAN", "APPROACH", "CLOSE", "RETREAT", "RESET", "PERCEIVE",
             "PLAN", "FAILED"]
    retry = PickStatus("FAILED", retries=1, reason="no feasible grasp: #0: ...",
                       history=[(m, float(i)) for i, m in enumerate(looks)],
                       last_target="water_bottle")
    assert plan_failed(retry)
    missed = PickStatus("FAILED", retries=2, reason="missed grasp: ...",
                        history=[(m, float(i)) for i, m in enumerate([*looks[:-1], "APPROACH",
                                                                       "CLOSE", "FAILED"])],
                        last_target="scissors")
    assert not plan_failed(missed)
    judged = {"success": False, "reason": "nothing went into the bin", "picked": None,
              "collateral": {}}
    entry = attempt_entry(judged, retry, "scissors", 1.0, 6.0)
    assert (entry["executed"], entry["target"], entry["blocked"]) == (True, "scissors",
                                                                      "water_bottle")
    assert entry["grasps"] == 1
    again = attempt_entry(judged, missed, "scissors", 1.0, 6.0)
    assert again["blocked"] is None and again["grasps"] == 2
    assert not entry["placed"] and not again["placed"]
    book = Round(EpisodeConfig(objects=3))
    book.add(entry)
    assert book.failures == 1 and book.skip == ["water_bottle"] and book.go_on(["a"])
    book.add({"success": True, "placed": True, "executed": True, "target": "scissors"})
    assert book.skip == [] and book.failures == 0


def test_the_next_attempt_follows_the_cycle_not_the_judge():
    """The judge only scores: a grasp the cycle placed resets the skip list and the failure
    count even when the judge failed it (e.g. two objects went in together), and one the
    cycle did not place counts as a failure even when the judge found an object in the bin."""
    from station.tasks.clear import EpisodeConfig, Round

    book = Round(EpisodeConfig(objects=3))
    book.add({"success": False, "placed": False, "executed": False, "target": "b"})
    book.add({"success": False, "placed": True, "executed": True, "target": "a"})
    assert book.skip == [] and book.failures == 0
    book.add({"success": True, "placed": False, "executed": True, "target": "c"})
    book.add({"success": True, "placed": False, "executed": True, "target": "c"})
    assert book.failures == 2 and not book.go_on(["c"])


def _rendered(scenario, objects):
    """A station of ``objects`` (name, xy, yaw) resting on the table, and its camera frame."""
    from station.scenes.geometry import resting
    from station.sim.builder import build_station
    from station.sim.catalog import get_object
    from station.sim.scene_spec import SceneSpec
    from station.testing import capture_frame

    placed = [resting(get_object(n), xy, yaw) for n, xy, yaw in objects]
    station = build_station(scenario, SceneSpec(seed=0, target=objects[0][0], objects=placed))
    return station, capture_frame(station)


@pytest.fixture(scope="module")
def library():
    from perception.templates import TemplateLibrary
    from station.sim.paths import DEFAULT_LIBRARY

    return TemplateLibrary.load(DEFAULT_LIBRARY)


@pytest.mark.parametrize("box", ["tea_box_mint", "tea_box"])
def test_detect_any_picks_the_right_lookalike(scenario, library, box):
    """A box and a can, the box's look-alike template in the library: the detector names
    the box that is there and its best grasp lies on it."""
    from perception.detect_any import detect_any
    from station.sim.catalog import lookalikes

    twin = lookalikes(box, library.names())
    assert twin, f"{box} has no look-alike template"
    station, frame = _rendered(scenario, [(box, (0.6, -0.06), 0.4),
                                          ("soda_can", (0.62, 0.1), 0.0)])
    out = detect_any(library, frame.color, frame.depth, frame.K, frame.X_WC, "ours")
    assert out.reason is None and out.candidates
    diag = out.diagnostics
    assert diag["target"] == box and diag["templates"] == len(library.names())
    scores = {row["name"]: row["score"] for row in diag["ranking"]}
    assert scores[box] == diag["score"] > scores.get(twin[0], 0.0)
    g = out.candidates[0].image_grasp
    assert frame.label[int(round(g.y)), int(round(g.x))] == station.object_label(box)


def test_detect_any_picks_the_object_on_top_first(scenario, library):
    """A tuna can lying on a cracker box: the box's outline is partly covered (the depth
    shows something above it where its texture is hidden), the can's is not, so the can is
    picked first (lifting the box would carry the can into the bin). Both have 61 inliers
    here: without the cover factor the box came first."""
    from pydrake.math import RigidTransform

    from perception.detect_any import detect_any
    from perception.features import extract
    from perception.transfer import covered_fraction, detect, matched_view
    from station.scenes.geometry import resting, yawed
    from station.sim.builder import build_station
    from station.sim.catalog import get_object
    from station.sim.scene_spec import PlacedObject, SceneSpec
    from station.testing import capture_frame

    under = resting(get_object("cracker_box"), (0.6, 0.0), 0.3)
    top = get_object("tuna_can")
    z = 2 * get_object("cracker_box").resting_height() + top.resting_height() + 1e-3
    on_top = PlacedObject.from_pose(top.name, RigidTransform(yawed(top, -0.2), [0.63, 0.0, z]))
    station = build_station(scenario, SceneSpec(seed=0, target="cracker_box",
                                                objects=[under, on_top]))
    frame = capture_frame(station)
    fs = extract(frame.color)
    covered = {}
    for name in ("cracker_box", "tuna_can"):
        det = detect(library.get(name), frame.color, frame.depth, "ours", scene_features=fs)
        assert det.reason is None, (name, det.reason)
        mask = matched_view(library.get(name), det).mask
        covered[name] = covered_fraction(det.match, fs, mask, frame.depth)
    assert covered["cracker_box"] > 0.1 and covered["tuna_can"] < 0.02, covered
    out = detect_any(library, frame.color, frame.depth, frame.K, frame.X_WC, "ours")
    assert out.diagnostics["target"] == "tuna_can", out.diagnostics["ranking"]


def test_detect_any_defers_an_object_whose_free_grasps_are_at_its_ends(scenario, library,
                                                                       monkeypatch):
    """Scissors with a tea box alongside their middle (dev packed round 2657: such end grasps
    pivoted and slid out): only grasps near their ends are free, so a soda can whose grasps
    straddle its centre is picked first, though the scissors have more inliers (without the
    centring factor they came first)."""
    import perception.detect_any as detect_any_module
    from perception.detect_any import detect_any
    from perception.transfer import detect

    _, frame = _rendered(scenario, [("scissors", (0.6, -0.05), 0.0),
                                    ("tea_box", (0.6, 0.0245), 0.0),
                                    ("soda_can", (0.55, 0.17), 0.0)])
    names = ["scissors", "soda_can"]
    best = {n: max(g.centring for g in detect(library.get(n), frame.color, frame.depth,
                                              "ours").grasps) for n in names}
    assert best["scissors"] < 0.7 < 0.95 < best["soda_can"], best
    picked = detect_any(library, frame.color, frame.depth, frame.K, frame.X_WC, "ours", names)
    assert picked.diagnostics["target"] == "soda_can", picked.diagnostics["ranking"]
    monkeypatch.setattr(detect_any_module, "CENTRING_POWER", 0.0)
    before = detect_any(library, frame.color, frame.depth, frame.K, frame.X_WC, "ours", names)
    assert before.diagnostics["target"] == "scissors", before.diagnostics["ranking"]


def test_grasp_detector_any_target(scenario, library):
    from pydrake.systems.framework import DiagramBuilder

    from perception.detector_system import GraspDetector
    from station.sim.camera_io import connect_camera

    station, _ = _rendered(scenario, [("tea_box_mint", (0.6, -0.06), 0.4),
                                      ("soda_can", (0.62, 0.1), 0.0)])
    builder = DiagramBuilder()
    st = builder.AddSystem(station.diagram)
    detectors = [builder.AddSystem(GraspDetector(library, intrinsics=station.intrinsics(),
                                                 any_target=flag)) for flag in (True, False)]
    for det in detectors:
        connect_camera(builder, st, det)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    any_out, none_out = (d.GetOutputPort("candidates").Eval(d.GetMyContextFromRoot(context))
                         for d in detectors)
    assert any_out.candidates and any_out.diagnostics["target"] == "tea_box_mint"
    assert none_out.candidates == [] and none_out.reason == "no_template"  # unchanged
    any_ctx = detectors[0].GetMyContextFromRoot(context)
    detectors[0].GetInputPort("exclude").FixValue(any_ctx, ["tea_box_mint"])
    other = detectors[0].GetOutputPort("candidates").Eval(any_ctx)
    assert other.diagnostics["target"] == "soda_can"
    assert other.diagnostics["templates"] == len(library.names()) - 1
    named = detectors[0]
    named.GetInputPort("target").FixValue(named.GetMyContextFromRoot(context), "soda_can")
    out = named.GetOutputPort("candidates").Eval(named.GetMyContextFromRoot(context))
    assert out.candidates and out.diagnostics["target"] == "soda_can"


def test_round_scenes_keep_every_object_in_view(scenario):
    """dev seed 10: the pile generator alone lets an object come to rest outside the camera's
    view (the scissors on one machine, the water bottle on another: floating-point rounding
    differs between CPUs and the tumbling objects amplify it); the round's scene
    (``in_view``) keeps every object's centre inside it."""
    from station.scenes import generate_scene
    from station.scenes.rig import scene_rig
    from station.tasks.clear import VISIBLE, EpisodeConfig, clear_scenario, round_scene
    from station.truth.scene_measure import out_of_view

    rig = scene_rig(scenario)
    free = generate_scene(clear_scenario(scenario, 5, 10), 10, VISIBLE, None, "pile")
    assert out_of_view(rig, free.objects)
    scene = round_scene(EpisodeConfig(method="ours", scene_family="pile"), scenario, 10)
    assert len(scene.objects) == 5 and out_of_view(rig, scene.objects) == []
    assert scene == round_scene(EpisodeConfig(method="ours", scene_family="pile"), scenario, 10)


def test_oracle_round_runs_to_the_end_and_resumes(tmp_path):
    """A 2-object round with the oracle through the runner; a torn last line (kill -9 in a
    write) is repaired and the finished round is not run again; the report summarises it."""
    from station.evaluation.config import EvaluationConfig
    from station.evaluation.report import write_report
    from station.evaluation.runner import run_batch
    from station.tasks.clear import EPISODE_FN, task_params

    scenario = tmp_path / "two.yaml"
    scenario.write_text("scene:\n  family: pile\n  objects: [soda_can, toothpaste_box]\n")
    config = EvaluationConfig(episodes=1, methods=("oracle",), episode_fn=EPISODE_FN,
                              params=task_params(2), scenario=str(scenario), scenes="pile",
                              timeout_s=900.0)
    out = tmp_path / "eval"
    first = run_batch(config, out, progress=False)
    (record,) = first.records
    assert record["status"] == "ok", record.get("traceback")
    assert record["task"] == "clear" and record["family"] == "pile"
    assert sorted(record["objects"]) == ["soda_can", "toothpaste_box"]
    assert record["end_reason"] and 1 <= len(record["attempts"]) <= 6
    for attempt in record["attempts"]:
        assert {"object", "success", "reason", "collateral", "wall_s", "sim_s"} <= set(attempt)
    assert record["cleared"] == len(record["in_bin"]) / 2
    assert set(record["left_on_table"]) <= set(record["objects"]) - set(record["in_bin"])
    assert record["table_clear"] == (not record["left_on_table"])
    assert record["grasp_success_rate"] == pytest.approx(
        sum(a["success"] for a in record["attempts"]) / len(record["attempts"]))

    log = out / "episodes.jsonl"
    lines = log.read_bytes()
    log.write_bytes(lines + b'{"method": "oracle", "index": 1, "att')  # torn by kill -9
    again = run_batch(config, out, progress=False)
    assert (again.ran, again.skipped) == (0, 1) and log.read_bytes() == lines
    assert again.records == first.records
    summary = write_report(out, echo=False)
    assert summary["task"] == "clear"
    assert summary["methods"]["oracle"]["attempts"] == len(record["attempts"])
    assert json.loads((out / "summary.json").read_text()) == summary
    assert (out / "clear_vs_family.png").is_file()


@pytest.mark.parametrize(("extra", "match"), [
    ("--task clear --objects 12", "1..9 objects"),
    ("--task clear --objects x", "--objects must be an integer"),
    ("--task clear --scenes lean", "pile or packed"),
    ("--task clear --episode-fn tests.episode_fixtures:deterministic", "drop --episode-fn"),
    ("--rounds 2", "--rounds needs --task clear"),
    ("--retries 1", "--retries needs --task clear"),
    ("--task clear --retries 7", "--retries takes 0..3"),
    ("--task clear --retries x", "--retries must be an integer"),
])
def test_evaluate_clear_bad_input(tmp_path, capsys, extra, match):
    from station.cli import main

    out = tmp_path / "eval"
    argv = ["evaluate", "--methods", "oracle", "--out", str(out), "--no-progress",
            *extra.split()]
    assert main(argv) == 2
    assert match in capsys.readouterr().err and not out.exists()


def test_a_diverging_simulation_ends_the_round_and_keeps_its_attempts(scenario):
    """A non-finite plant state (here: an object's position set to NaN in a real station's
    context) is ``SimulationDiverged``, which ends a round with the reason, not an error."""
    from pydrake.systems.analysis import Simulator

    from station.tasks.attempts import SimulationDiverged, advance_attempt
    from station.tasks.clear import EpisodeConfig, Round, _diverged
    from station.tasks.single import build_episode_diagram

    station, _ = _rendered(scenario, [("cracker_box", (0.6, 0.0), 0.3),
                                      ("soda_can", (0.6, 0.15), 0.0)])
    diagram, _, _, cycle = build_episode_diagram(station, "oracle", "cracker_box")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_ctx = station.plant.GetMyMutableContextFromRoot(context)
    body = station.object_body("soda_can")
    state = plant_ctx.get_mutable_discrete_state_vector()  # (SetPositions refuses a NaN)
    state.SetAtIndex(body.floating_positions_start() + 4, float("nan"))  # the can's x
    with pytest.raises(SimulationDiverged, match="non-finite"):
        advance_attempt(simulator, cycle, 1.0)
    book = Round(EpisodeConfig(objects=2))
    book.add({"success": True, "placed": True, "executed": True, "target": "soda_can"})
    try:
        advance_attempt(simulator, cycle, 1.0)
    except SimulationDiverged as err:
        _diverged(book, err)
    assert book.end.startswith("simulation diverged (at ") and len(book.attempts) == 1


def test_retries_and_pushes_are_config_fields_and_old_names_still_resume():
    """``--retries R`` / ``--pushes P`` are fields of the round's config (the batch's
    params); the names of before translate to them for a resume (a name without
    ``_pushes_P`` is a round of before pushes: it ran without them)."""
    import station.tasks.clear as clear
    from station.tasks.legacy import upgrade_episode_fn, upgrade_identity

    assert clear.task_params(5, 2, 0) == {"objects": 5, "retries": 2, "pushes": 0}
    assert upgrade_episode_fn("station.tasks.clear:clear_round_5_pushes_1") == (
        clear.EPISODE_FN, {"objects": 5, "retries": 0, "pushes": 1})
    assert upgrade_episode_fn("station.clear_task:clear_round_3_retries_2") == (
        clear.EPISODE_FN, {"objects": 3, "retries": 2, "pushes": 0})
    assert upgrade_episode_fn("station.retrieve_task:retrieve_4") == (
        "station.tasks.retrieve:run_retrieval", {"declutter": 4})
    assert upgrade_identity({"episode_fn": "station.episode:run_episode"}) == {
        "episode_fn": "station.tasks.single:run_episode", "params": None}
    picked = clear.attempt_pick(clear.EpisodeConfig(retries=2))
    assert (picked["max_retries"], picked["max_pushes"]) == (2, 1)
    with pytest.raises(InputError, match="--pushes takes 0..3"):
        clear.task_params(5, 0, 4)


def test_a_round_end_is_typed_and_the_summary_counts_the_type():
    """``end_kind`` (``RoundEnd``) is what the summary counts, whatever the message says."""
    from station.evaluation.clear_summary import END_KINDS, end_kind
    from station.tasks.clear import EpisodeConfig, Round, RoundEnd

    assert {k.value for k in RoundEnd} == {kind for kind, _ in END_KINDS}
    book = Round(EpisodeConfig(objects=1))
    assert not book.go_on([]) and book.end_kind is RoundEnd.TABLE_CLEAR
    assert end_kind({"status": "ok", "end_kind": "diverged", "end_reason": "reworded"}) == \
        "diverged"
    assert end_kind({"status": "ok", "end_reason": "2 consecutive failed attempts"}) == \
        "failed grasps in a row"  # records of before: by their text
