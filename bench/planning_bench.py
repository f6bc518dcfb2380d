"""Planning benchmark: seconds per candidate in the sensed (camera) scene vs the truth scene.

The same `ours` candidates of the same rendered scenes are planned twice in one run: in the
ground-truth ``PlanningScene`` (the oracle's) and in the ``SensedPlanningScene`` built from the
depth image; the ratio is the sensed scene's cost, and the agreement how often both scenes
accept or reject the same candidate.
"""

from __future__ import annotations

import time

import numpy as np

SEEDS = (3, 5, 8)
PER_SCENE = 4  # candidates planned per scene


def bench_planning_scenes(seeds=SEEDS, per_scene: int = PER_SCENE) -> dict:
    """Mean wall seconds per planned candidate (truth, sensed), their ratio and agreement."""
    import torch

    from perception.detection import detect_candidates
    from perception.scene_cloud import sense_cloud
    from planning.grasp_planner import GraspPlan, plan_grasp
    from planning.planning_scene import PlanningScene
    from planning.run_pick import station_workspace
    from planning.sensed_scene import SensedPlanningScene
    from station.scenes import generate_scene
    from station.sim.builder import build_station
    from station.sim.camera_io import capture
    from station.sim.paths import DEFAULT_LIBRARY
    from station.sim.scenario import load_scenario
    from station.tasks.single import worker_library

    torch.set_num_threads(1)
    scenario = load_scenario()
    library = worker_library(DEFAULT_LIBRARY)
    times = {"truth": [], "sensed": []}
    build, agree = [], []
    for seed in seeds:
        spec = generate_scene(scenario, seed)
        station = build_station(scenario, spec)
        root = station.diagram.CreateDefaultContext()
        frame = capture(station, root)
        det = detect_candidates(library.get(spec.target), frame.color, frame.depth, frame.K,
                                frame.X_WC, "ours")
        if not det.candidates:
            continue
        d = det.diagnostics
        q0 = station.plant.GetDefaultPositions(station.arm)
        t0 = time.perf_counter()
        cloud = sense_cloud(frame.depth, frame.K, frame.X_WC, station_workspace(station),
                            np.asarray(d["target_outline"]), d["target_depth"],
                            seeds=np.asarray(d["target_pixels"]))
        sensed = SensedPlanningScene(station.diagram, station.plant, station.scene_graph, q0,
                                     cloud)
        build.append(time.perf_counter() - t0)
        truth = PlanningScene(station.diagram, station.plant, station.scene_graph, root,
                              station.object_body(spec.target))
        for candidate in det.candidates[:per_scene]:
            ok = {}
            for name, scene in (("truth", truth), ("sensed", sensed)):
                t0 = time.perf_counter()
                ok[name] = isinstance(plan_grasp(scene, candidate, q0), GraspPlan)
                times[name].append(time.perf_counter() - t0)
            agree.append(ok["truth"] == ok["sensed"])
    truth_s, sensed_s = float(np.mean(times["truth"])), float(np.mean(times["sensed"]))
    return {"truth_plan_s_per_candidate": truth_s, "sensed_plan_s_per_candidate": sensed_s,
            "sensed_vs_truth": sensed_s / truth_s, "sensed_scene_build_s": float(np.mean(build)),
            "same_verdict_fraction": float(np.mean(agree)), "candidates": len(agree)}
