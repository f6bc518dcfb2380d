"""The oracle pick on real diagrams: a grasp that holds through the lift, and the success rate."""

from __future__ import annotations

import numpy as np
import pytest

from station.sim.catalog import get_object
from station.tasks.single import EpisodeConfig, run_episode
from station.testing import place, run_cycle, staged_station

TARGET = "mustard_bottle"
LIFT = 0.15  # m
FIXED_SEEDS = range(1, 11)


def test_gripper_closes_on_the_object_and_holds_it_through_a_15cm_lift(scenario):
    station = staged_station(place(TARGET, (0.6, 0.0), yaw=0.4), place("sponge", (0.6, 0.2)),
                             scenario=scenario)
    body = station.object_body(TARGET)
    z0 = body.EvalPoseInWorld(station.plant.CreateDefaultContext()).translation()[2]
    out = run_cycle(station, "oracle", pick={"planner": {"lift_height": LIFT}}, timeout=15.0,
                    chunk=0.1, stop=lambda s: s.mode == "PLACE")
    status, plant_ctx = out.status, station.plant.GetMyContextFromRoot(out.context)
    assert status.mode == "PLACE", status.reason  # LIFT ended with the target in the hand
    assert status.retries == 0 and not status.misses
    held = body.EvalPoseInWorld(plant_ctx).translation()
    assert held[2] - z0 > LIFT - 0.01, held
    opening = station.diagram.GetOutputPort("wsg.state_measured").Eval(
        station.diagram.GetMyContextFromRoot(out.context))[0]
    width = min(get_object(TARGET).extents())
    assert 0.5 * width < opening < get_object(TARGET).extents()[1] + 0.005, opening
    grasp = station.plant.GetFrameByName("grasp_frame", station.gripper)
    p_G = grasp.CalcPoseInWorld(plant_ctx).translation()
    assert np.linalg.norm(held - p_G) < 0.05  # between the fingers
    assert not status.misses  # the opening says the object is in the hand


@pytest.mark.slow
def test_oracle_pick_succeeds_on_6_of_10_fixed_seeds():
    """The floor measured on 2026-12-16 with strict success, re-perception after a miss and
    the current `lean` scene generator (6 of 10; it was 9 of 10 with the previous generator
    and the in-the-bin success): a regression below it fails."""
    records = [run_episode(EpisodeConfig(method="oracle"), seed) for seed in FIXED_SEEDS]
    ok = [r["seed"] for r in records if r["pick_success"] and not r["occluder_lifted"]]
    summary = {r["seed"]: (r["target"], r["pick_success"], r["occluder_lifted"], r["reason"])
               for r in records}
    assert len(ok) >= 6, summary
    for r in records:
        if r["pick_success"]:  # 12 s a look: a retry goes home and looks again
            assert r["sim_seconds"] < 12.0 * (1 + r["retries"]), (r["seed"], r["sim_seconds"],
                                                                 r["retries"])
