"""The oracle pick on real diagrams: a grasp that holds through the lift, and the success rate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from station.sim.builder import build_station
from station.sim.catalog import get_object
from station.sim.scene_spec import SceneSpec
from station.tasks.single import EpisodeConfig, build_episode_diagram, run_episode
from station.testing import place

TARGET = "mustard_bottle"
LIFT = 0.15  # m
FIXED_SEEDS = range(1, 11)


def test_gripper_closes_on_the_object_and_holds_it_through_a_15cm_lift(scenario):
    spec = SceneSpec(0, TARGET, [place(TARGET, (0.6, 0.0), yaw=0.4),
                                 place("sponge", (0.6, 0.2))])
    station = build_station(scenario, spec)
    diagram, station_sys, _, cycle = build_episode_diagram(station, "oracle", TARGET)
    config = cycle.config
    config.planner = dataclasses.replace(config.planner, lift_height=LIFT)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    cycle_ctx = cycle.GetMyContextFromRoot(context)
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    body = station.object_body(TARGET)
    z0 = body.EvalPoseInWorld(plant_ctx).translation()[2]
    status = cycle.GetOutputPort("status").Eval(cycle_ctx)
    while status.mode not in ("PLACE", "DONE", "FAILED") and context.get_time() < 15.0:
        simulator.AdvanceTo(context.get_time() + 0.1)
        status = cycle.GetOutputPort("status").Eval(cycle_ctx)
    assert status.mode == "PLACE", status.reason  # LIFT ended with the target in the hand
    assert status.retries == 0 and not status.misses
    held = body.EvalPoseInWorld(plant_ctx).translation()
    assert held[2] - z0 > LIFT - 0.01, held
    opening = station_sys.GetOutputPort("wsg.state_measured").Eval(
        station_sys.GetMyContextFromRoot(context))[0]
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
        if r["pick_success"]:
            assert r["sim_seconds"] < 12.0, (r["seed"], r["sim_seconds"])
