"""Clear-the-table summary (``station.evaluation.clear_summary``): rates, ends, table, plot."""

from __future__ import annotations

import pytest


def _round(method: str, family: str, picks: list[bool], n: int = 5, status: str = "ok",
           wall: float = 60.0, index: int = 0) -> dict:
    attempts = [{"object": f"o{i}", "success": s, "reason": None if s else "missed",
                 "collateral": {}, "wall_s": 10.0, "sim_s": 5.0} for i, s in enumerate(picks)]
    return {"method": method, "index": index, "status": status, "task": "clear",
            "family": family, "n_objects": n, "attempts": attempts,
            "in_bin": [a["object"] for a in attempts if a["success"]],
            "table_clear": sum(picks) == n, "wall_seconds": wall}


def test_clear_summary(tmp_path):
    from station.evaluation.clear_summary import format_clear_table, plot_clear, summarize_clear

    skipped = _round("ours", "pile", [True] * 5, index=0)
    skipped["attempts"].append({"object": "o9", "success": False, "executed": False,
                                "pushes": ["pushed 80 mm from (0.5, 0.0) towards (0.58, 0.0)"]})
    records = [skipped,
               _round("ours", "packed", [True, False, True, False, False], index=1),
               _round("oracle", "pile", [True] * 4 + [False, True], index=0),
               {"method": "oracle", "index": 1, "status": "timeout", "wall_seconds": 900.0}]
    records[0]["end_reason"] = "table clear"
    records[1]["end_reason"] = ("nothing left to try: the planner refused every grasp of o1, "
                                "unknown (perception: nothing_detected on the rest)")
    summary = summarize_clear(records, methods=("oracle", "ours"))
    ours, oracle = summary["methods"]["ours"], summary["methods"]["oracle"]
    assert ours["ends"] == {"table clear": 1, "grasps refused": 1}
    assert oracle["ends"] == {"other": 1, "failed": 1}
    assert list(summary["methods"]) == ["oracle", "ours"]
    assert ours["attempts"] == 10 and ours["grasp_success_rate"] == 0.7
    assert ours["skipped"] == 1 and ours["pushes"] == 1
    assert ours["percent_cleared"] == 70.0 and ours["rounds_cleared"] == 1
    assert ours["picks_per_min"] == pytest.approx(60.0 * 7 / 120.0)
    assert ours["by_family"]["packed"]["percent_cleared"] == 40.0
    assert oracle["failed"] == 1 and oracle["percent_cleared"] == 50.0  # timeout: 0 of 5
    assert list(oracle["by_family"]) == ["pile"]
    retried = _round("sift", "pile", [True, False])
    retried["attempts"][0]["grasps"] = 3  # two missed grasps retried inside the attempt
    sift = summarize_clear([retried])["methods"]["sift"]
    assert (sift["attempts"], sift["grasps"], sift["grasp_success_rate"]) == (2, 4, 0.25)
    table = format_clear_table(summary)
    assert "grasp SR" in table and "packed" in table
    assert "ours rounds ended: 1 table clear, 1 grasps refused" in table
    assert plot_clear(summary, tmp_path / "c.png").stat().st_size > 0


def test_every_end_a_round_writes_has_its_kind():
    """The end reasons ``clear_task.Round`` writes map onto ``END_KINDS``: the two modules
    spell the texts apart, and a reworded end would otherwise count as ``other``."""
    from station.evaluation.clear_summary import end_kind
    from station.tasks.clear import GRASPS_REFUSED, EpisodeConfig, Round

    def ended(attempts: list[dict], left: list[str]) -> str:
        book = Round(EpisodeConfig(objects=2))
        for attempt in attempts:
            book.add(attempt)
        assert not book.go_on(left)
        return end_kind({"status": "ok", "end_reason": book.end})

    missed = {"success": False, "placed": False, "executed": True, "target": "o1"}
    assert ended([], []) == "table clear"
    assert ended([missed, missed], ["o1"]) == "failed grasps in a row"
    assert ended([missed, {**missed, "success": True, "placed": True}] * 3, ["o1"]) == \
        "attempt limit"
    refused = f"{GRASPS_REFUSED}: the planner refused every grasp of o1 (none on the rest)"
    assert end_kind({"end_reason": refused}) == "grasps refused"
