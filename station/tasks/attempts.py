"""One pick attempt in a running simulator: advance until the cycle ends, and its record entry.

Shared by the multi-attempt tasks (``station.tasks.clear``, ``station.tasks.retrieve``): an
attempt advances the simulator in ``CHUNK_S`` steps until the ``PickCycle`` is DONE/FAILED
(a non-finite plant state is ``SimulationDiverged``), then the judge's verdict
(``station.truth.clear_judge.judge_attempt``) and the cycle's status make one ``attempt_entry``.

The judge only scores. What the task does next is decided from what the cycle knows
(``placed``: it ended DONE, the gripper's measured opening having held the object through
PLACE; ``plan_failed``; ``nothing_detected``; the observation's target and outline); the
judge may only end an episode whose score can no longer change (the table is clear, the
target is in the bin).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder

from planning.refusals import Failure

CHUNK_S = 0.25  # sim seconds per AdvanceTo between status checks


class SimulationDiverged(RuntimeError):
    """The plant's state became non-finite during an attempt: the round ends there, keeping
    the attempts before it (what they put in the bin still counts)."""


def sensed_simulator(scenario, station, detector, pick: dict | None = None, planner=None):
    """(initialized simulator, cycle) of ``station`` with ``detector`` (a grasp source not
    yet in a diagram, fed by the station camera) and a sensed ``PickCycle`` on its
    ``observation`` (``pick``: ``PickConfig`` overrides, ``planner``: the cycle's
    ``GraspPlanner``, None for ``plan_pick``): the one simulator of a multi-attempt task's
    perception methods."""
    from planning.pick_modes import pick_config
    from planning.run_pick import add_pick_cycle
    from station.tasks.methods import connect_source_camera

    builder = DiagramBuilder()
    station_system = builder.AddSystem(station.diagram)
    builder.AddSystem(detector)
    connect_source_camera(builder, station_system, detector)
    cycle = add_pick_cycle(builder, station, station_system=station_system,
                           config=pick_config(pick), planner=planner)
    builder.Connect(detector.GetOutputPort("observation"), cycle.GetInputPort("observation"))
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.Initialize()
    return simulator, cycle


def truth_attempt(scenario, station, target: str, library: str | None,
                  pick: dict | None, until: float):
    """The oracle's attempt on ``target``: a fresh simulator of ``station`` (built from the
    objects' current poses) with the truth ``PickCycle``, advanced to its end or sim time
    ``until``. Returns (status, root context); ``SimulationDiverged`` as ``advance_attempt``."""
    from station.tasks.single import build_episode_diagram

    diagram, _, _, cycle = build_episode_diagram(station, "oracle", target, library, pick)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.Initialize()
    return advance_attempt(simulator, cycle, until), simulator.get_context()


def placed_objects(station, plant_context) -> list:
    """Every object of ``station`` as a ``PlacedObject`` at its pose in ``plant_context``
    (the scene the next attempt's station is built from)."""
    from station.sim.scene_spec import PlacedObject

    return [PlacedObject.from_pose(n, station.object_pose(plant_context, n))
            for n in station.objects]


def advance_attempt(simulator: Simulator, cycle, until: float):
    """Advance ``simulator`` until ``cycle`` is DONE/FAILED or sim time ``until``; returns
    the cycle's status. A non-finite state is ``SimulationDiverged``."""
    context = simulator.get_mutable_context()
    cycle_ctx = cycle.GetMyContextFromRoot(context)
    status = cycle.GetOutputPort("status").Eval(cycle_ctx)
    while not status.done and context.get_time() < until:
        try:
            simulator.AdvanceTo(min(until, context.get_time() + CHUNK_S))
        except RuntimeError as err:
            if state_is_finite(context):  # decided on the state, not the error's wording
                raise
            raise SimulationDiverged(f"at {context.get_time():.2f} s simulated: the state is "
                                     f"non-finite ({str(err).splitlines()[0]})") from err
        status = cycle.GetOutputPort("status").Eval(cycle_ctx)
    return status


def state_is_finite(context) -> bool:
    """Whether every continuous and discrete state value of ``context`` is finite."""
    values = [context.get_continuous_state_vector().CopyToVector()]
    values += [context.get_discrete_state(i).value()
               for i in range(context.num_discrete_state_groups())]
    return bool(all(np.all(np.isfinite(v)) for v in values))


def attempt_entry(judged: dict, status, target: str | None, wall: float, sim: float) -> dict:
    """One attempt's entry of the record."""
    reason = judged["reason"]
    nothing_in = judged["picked"] is None and not judged["collateral"].get("in_bin")
    if not judged["success"] and status.reason:
        reason = status.reason if nothing_in else f"{status.reason}; {reason}"
    if not status.done:
        reason = f"sim time limit in {status.mode}" + (f"; {reason}" if reason else "")
    grasps = sum(mode == "APPROACH" for mode, _ in status.history)
    return {"object": judged["picked"] or target, "target": target, "executed": grasps > 0,
            "grasps": grasps,
            "blocked": status.last_target if plan_failed(status) else None,
            "success": bool(judged["success"]), "reason": None if judged["success"] else reason,
            "collateral": judged["collateral"], "final_mode": status.mode,
            "placed": placed(status),
            "grasp_source": status.grasp_source, "retries": int(status.retries),
            "misses": list(status.misses),
            "candidates": int(status.n_candidates), "pushes": list(status.pushes),
            "firm_grips": int(status.firm_grips),
            "raised_carries": int(status.raised_carries),
            "released_over_bin": bool(status.released_over_bin),
            "perceive_wall_s": float(status.perceive_wall_s),
            "plan_wall_s": float(status.plan_wall_s), "wall_s": wall, "sim_s": sim}


def plan_failed(status) -> bool:
    """The cycle ended because PLAN found no executable grasp among its last look's
    candidates (that look's object is ``status.last_target``)."""
    modes = [mode for mode, _ in status.history]
    return len(modes) >= 2 and modes[-1] == "FAILED" and modes[-2] == "PLAN"


def nothing_detected(status) -> bool:
    """The cycle stopped because the first look found nothing to pick."""
    return status.mode == "FAILED" and status.n_candidates == 0 and status.retries == 0 \
        and status.failure is Failure.PERCEPTION


def placed(status) -> bool:
    """The cycle's own verdict: it ended DONE (the measured opening held the object through
    LIFT and PLACE, then it opened over the bin)."""
    return status.mode == "DONE"
