"""Point-contact spheres of a model (Drake's YCB boxes have 1e-7 m ones on their corners) do
not meet the gripper: against a compliant pad such a sphere makes no force, so a corner
pressed into a pad passed through it and caught on the finger behind, and the open hand
kept the object (a YCB gelatin box, "nothing went into the bin"). The spheres still meet
the table, the bin and the other objects, and the object's box still meets the fingers."""

from __future__ import annotations

from ycb_marks import needs_ycb

from station.scenes.geometry import resting
from station.sim.builder import build_station
from station.sim.catalog import get_object
from station.sim.model_reader import exclude_point_contacts_from, is_point_contact
from station.sim.scenario import load_scenario, with_object_set
from station.sim.scene_spec import SceneSpec

GELATIN = "009_gelatin_box"


def _geometries(station, instance) -> list:
    plant = station.plant
    return [gid for i in plant.GetBodyIndices(instance)
            for gid in plant.GetCollisionGeometriesForBody(plant.get_body(i))]


@needs_ycb
def test_the_corner_spheres_miss_the_fingers_and_still_meet_the_table():
    scenario = with_object_set(load_scenario(), "ycb")
    station = build_station(scenario, SceneSpec(0, GELATIN, [
        resting(get_object(GELATIN), (0.6, 0.0), 0.0)]))
    plant, inspector = station.plant, station.scene_graph.model_inspector()
    own = plant.GetCollisionGeometriesForBody(station.object_body(GELATIN))
    points = [g for g in own if is_point_contact(inspector.GetShape(g))]
    shape = [g for g in own if g not in points]
    assert len(points) == 8 and len(shape) == 1  # its corners and its box
    fingers = _geometries(station, station.gripper)
    table = _geometries(station, plant.GetModelInstanceByName("table"))
    assert len(fingers) >= 4 and table
    assert all(inspector.CollisionFiltered(p, f) for p in points for f in fingers)
    assert not any(inspector.CollisionFiltered(shape[0], f) for f in fingers)
    assert not any(inspector.CollisionFiltered(p, t) for p in points for t in table)


def test_a_model_without_point_spheres_filters_nothing():
    station = build_station(load_scenario(), SceneSpec(0, "jello_box", [
        resting(get_object("jello_box"), (0.6, 0.0), 0.0)]))
    body = station.object_body("jello_box")
    assert exclude_point_contacts_from(station.scene_graph, station.plant, [body],
                                       station.gripper) == 0
