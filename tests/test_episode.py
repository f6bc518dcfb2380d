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
    assert not record["occluder_lifted"]
    assert record["stages"]["perceive"]["grasps"] > 0


def test_same_seed_gives_identical_episode_records():
    """Determinism of the real pipeline: everything but wall-clock timings repeats."""
    config = EpisodeConfig(method="ours", visible_fraction=0.7)
    first, second = run_episode(config, seed=4), run_episode(config, seed=4)
    assert _without_timings(first) == _without_timings(second)
