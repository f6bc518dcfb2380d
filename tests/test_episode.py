"""Whole pick episodes with the paper's pipeline (real diagrams, real renders, real OpenCV)."""

from __future__ import annotations

from station.tasks.single import EpisodeConfig, run_episode

TIMING_KEYS = ("wall_seconds",)


def _without_timings(record: dict) -> dict:
    out = {k: v for k, v in record.items() if k not in TIMING_KEYS and k != "stages"}
    out["stage_grasps"] = record["stages"]["perceive"].get("grasps")
    return out


def test_ours_picks_the_occluded_target_into_the_bin():
    """The `ours` matcher on the shipped library picks seed 1's half-hidden target."""
    record = run_episode(EpisodeConfig(method="ours", visible_fraction=0.5), seed=1)
    assert 0.4 <= record["visible_fraction"] <= 0.6
    assert record["occluders"], "the target is covered by an object resting on it"
    assert record["pick_success"], record["reason"]
    assert record["detection_success"] is True
    assert record["failure"] is None and record["looks"] >= 1
    assert len(record["misses"]) == record["retries"]  # each retried grasp says how it missed
    assert not record["occluder_lifted"]
    assert record["stages"]["perceive"]["grasps"] > 0


def test_same_seed_gives_identical_episode_records():
    """Determinism of the real pipeline: everything but wall-clock timings repeats."""
    config = EpisodeConfig(method="ours", visible_fraction=0.7)
    first, second = run_episode(config, seed=4), run_episode(config, seed=4)
    assert _without_timings(first) == _without_timings(second)


BLIND_SOURCE = '''
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from perception.observation import GraspObservation


class Blind(LeafSystem):
    def __init__(self):
        super().__init__()
        self.DeclareAbstractOutputPort("observation", lambda: AbstractValue.Make(
            GraspObservation()), lambda c, o: o.set_value(GraspObservation((), "target_absent")))


def make(ctx):
    return Blind()
'''


def test_a_failed_record_names_its_failure_and_the_look_it_ended_at(tmp_path, monkeypatch):
    """One vocabulary: ``failure`` is the cycle's typed code and ``looks`` counts the looks,
    so ``detection_success`` (the first look) never reads against a later look's reason."""
    (tmp_path / "blind_source.py").write_text(BLIND_SOURCE)
    monkeypatch.syspath_prepend(str(tmp_path))
    record = run_episode(EpisodeConfig(method="blind_source:make", visible_fraction=0.7), seed=4)
    assert not record["pick_success"]
    assert record["failure"] == "perception" and record["looks"] == 1
    assert record["detection_success"] is False  # the first look perceived nothing


def test_episode_failure_codes_every_way_an_episode_ends():
    from planning.pick_modes import PickStatus
    from planning.refusals import Failure
    from station.tasks.single import episode_failure

    relook = PickStatus("FAILED", retries=1, failure=Failure.PERCEPTION, perceptions=2)
    judged = {"in_bin": False}
    assert episode_failure(False, relook, judged) == "perception"
    assert episode_failure(True, PickStatus("DONE"), {"in_bin": True}) is None
    assert episode_failure(False, PickStatus("DONE"), judged) == "target_not_in_bin"
    assert episode_failure(False, PickStatus("DONE"), {"in_bin": True}) == "collateral"
    assert episode_failure(False, PickStatus("LIFT"), judged) == "timeout"
