"""Scene families (lean / pile / packed): determinism, contacts, graspability, look-alikes."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from core.errors import InputError
from station.sim.scenario import load_scenario, replace_scene

WIDE = (0.3, 1.0)  # a visible range every family reaches on the first settle
PILE_SEEDS = (3, 6, 9)  # a fixed handful: at least 2 objects touch the target in each


@cache
def _scene(family: str, seed: int, visible: tuple[float, float] = WIDE,
           target: str | None = None):
    from station.scenes import generate_scene

    return generate_scene(load_scenario(), seed, visible, target, family=family)


@pytest.mark.parametrize("family", ["lean", "pile", "packed"])
def test_each_family_is_deterministic_for_a_seed(family):
    from station.scenes import generate_scene

    visible = (0.4, 0.6) if family == "lean" else WIDE
    first = _scene(family, 3, visible)
    again = generate_scene(load_scenario(), 3, visible, family=family)
    assert again.to_dict() == first.to_dict()
    assert first.family == family and isinstance(first.graspable, bool)
    assert first.graspable == (first.clear_grasps > 0)
    assert visible[0] - 0.05 <= first.visible_fraction <= visible[1] + 0.05
    other = _scene(family, 5, visible)
    assert other.to_dict() != first.to_dict()


def test_pile_puts_objects_on_and_against_the_target():
    center = np.asarray(load_scenario().scene.workspace_center)
    offsets = []
    for seed in PILE_SEEDS:
        spec = _scene("pile", seed)
        assert 5 <= len(spec.objects) <= 9  # the target and 4-8 others
        assert len(spec.touching) >= 2, (seed, spec.touching)
        assert set(spec.touching) <= {o.name for o in spec.objects} - {spec.target}
        assert 1 <= len(spec.occluders) <= 4
        target = next(o for o in spec.objects if o.name == spec.target)
        offsets.append(np.abs(np.asarray(target.position[:2]) - center).max())
    assert max(offsets) <= 0.15 + 0.03  # anywhere in the workspace (settling may shift it)
    assert max(offsets) > 0.05  # ... not only near its centre


def test_packed_objects_touch_side_by_side():
    spec = _scene("packed", 2)
    assert spec.occluders == [] and len(spec.touching) >= 1
    heights = [o.position[2] for o in spec.objects]
    assert max(heights) < 0.1  # standing or lying on the table, nothing stacked


def test_pile_and_packed_draw_the_lookalike_and_the_category():
    from station.sim.catalog import get_object

    for family in ("pile", "packed"):
        spec = _scene(family, 2, (0.6, 1.0), "cereal_box")
        names = [o.name for o in spec.objects]
        assert "cereal_box_lite" in names
        assert sum(get_object(n).category == "box" for n in names) >= 3


def test_lookalike_is_rendered_and_the_detector_picks_the_right_box():
    from perception.templates import TemplateLibrary
    from perception.transfer import detect
    from station.sim.builder import build_station
    from station.sim.camera_io import capture
    from station.sim.paths import DEFAULT_LIBRARY

    spec = _scene("pile", 2, (0.6, 1.0), "cereal_box")
    station = build_station(load_scenario(), spec)
    frame = capture(station, station.diagram.CreateDefaultContext())
    lib = TemplateLibrary.load(DEFAULT_LIBRARY)
    for name in ("cereal_box", "cereal_box_lite"):
        assert np.count_nonzero(frame.label == station.object_label(name)) > 3000
        det = detect(lib.get(name), frame.color, frame.depth, "ours")
        assert det.reason is None and det.grasps
        best = det.grasps[0].grasp
        assert frame.label[int(round(best.y)), int(round(best.x))] == station.object_label(name)


def test_unreachable_level_says_why():
    from station.scenes import generate_scene

    scenario = replace_scene(load_scenario(), max_subseeds=2)
    with pytest.raises(RuntimeError) as err:
        generate_scene(scenario, 1, (0.3, 0.3), family="packed")
    message = str(err.value)
    assert "nan" not in message and "sub-seed 1:" in message
    assert "visible" in message  # e.g. "with the most cover tried the target stays 0.97 visible"


def test_family_comes_from_the_scenario_and_is_checked():
    scenario = load_scenario(overrides="scene: {family: pile}")
    assert scenario.scene.family == "pile"
    assert load_scenario().scene.family == "lean"
    with pytest.raises(InputError, match="family"):
        load_scenario(overrides="scene: {family: heap}")
    from station.scenes import generate_scene

    with pytest.raises(InputError, match="scene family"):
        generate_scene(scenario, 1, family="heap")


def test_rig_visible_fraction_equals_the_station_measure():
    """The rig's kept "alone" context gives the measure of ``station.truth.occlusion`` (a copy of
    the scene context per call), for each object in turn (the last target parked again)."""
    from station.scenes.rig import scene_rig
    from station.truth.occlusion import visible_fraction

    scene = _scene("pile", PILE_SEEDS[0])
    rig = scene_rig(load_scenario())
    context = rig.context_with(scene.objects)
    measured = []
    for obj in scene.objects:
        fraction, seen, alone, label = rig.visible_fraction(obj.name, context)
        assert (fraction, seen, alone) == visible_fraction(rig, context, obj.name)
        assert np.array_equal(label, rig.label(context))
        measured.append(fraction)
    assert 0.0 < min(measured) < 1.0


def test_pile_scenes_are_at_rest():
    """A pile is kept only once everything has come to rest: started again from its saved
    poses (velocities zero) at the station's step, no object moves 1 cm (objects dropped on
    the target used to be saved mid-tumble after 1 s, and some slid 2-17 cm further)."""
    from station.scenes.rig import scene_rig

    rig = scene_rig(load_scenario(), station_step=True)
    for seed in PILE_SEEDS:
        spec = _scene("pile", seed)
        _, settled, _ = rig.settle(spec.objects, 1.0)
        moved = {a.name: float(np.linalg.norm(a.pose().translation() - b.pose().translation()))
                 for a, b in zip(spec.objects, settled, strict=True)}
        assert max(moved.values()) < 0.01, (seed, moved)


def test_a_can_rolling_on_its_side_counts_as_at_rest_a_slide_does_not():
    from pydrake.math import RigidTransform, RotationMatrix

    from station.scenes.rig import _moving

    r, phi = 0.033, 0.3
    lying = RotationMatrix.MakeYRotation(0.5 * np.pi)  # the can's axis (body z) along x
    then = RigidTransform(lying, [0.6, 0.0, r])
    rolled = RigidTransform(RotationMatrix.MakeXRotation(phi) @ lying, [0.6, r * phi, r])
    slid = RigidTransform(lying, [0.6, 0.0, r + 0.004])
    standing = RigidTransform([0.6, 0.0, r])
    history = [[then, standing], [then, standing], [rolled, RigidTransform([0.6, 0.01, r])]]
    assert _moving(history, ["can", "box"], [True, False]) == ["box"]
    assert _moving(history, ["can", "box"], [False, False]) == ["can", "box"]
    assert _moving([[then], [then], [slid]], ["can"], [True]) == ["can"]  # it rose: no roll
    assert _moving(history[:2], ["can", "box"], [True, False]) == ["can", "box"]  # too short
    upright = [[standing], [standing], [RigidTransform([0.6, 0.01, r])]]
    assert _moving(upright, ["can"], [True]) == ["can"]  # a standing can slides, not rolls


def test_the_rig_watch_looks_once_after_the_drop_and_can_stop_the_settle():
    """``settle(..., watch=...)`` calls the watch once, at ``WATCH_AT`` s, on the simulated
    context; True stops the settle there (the generator then measures that look)."""
    from station.scenes.rig import WATCH_AT, scene_rig

    rig = scene_rig(load_scenario(), station_step=True)
    spec = _scene("pile", PILE_SEEDS[0])
    lifted = [type(o)(o.name, [*o.position[:2], o.position[2] + 0.05], o.quaternion)
              for o in spec.objects]  # dropped again from 5 cm
    seen = []

    def watch(context, stop):
        seen.append(context.get_time())
        return stop

    context, _, moving = rig.settle(lifted, 3.0, True, lambda c: watch(c, True))
    assert seen == [pytest.approx(WATCH_AT)] and context.get_time() == pytest.approx(WATCH_AT)
    assert moving == [o.name for o in lifted]  # stopped mid-settle: nothing is taken as at rest
    seen.clear()
    context, _, _ = rig.settle(lifted, 3.0, True, lambda c: watch(c, False))
    assert seen == [pytest.approx(WATCH_AT)] and context.get_time() > WATCH_AT


def test_a_pile_composition_far_too_visible_is_dropped_after_one_look(caplog):
    """A cereal box under one tuna can cannot get near 0.1 visible: each composition is
    dropped after its first settle for the next sub-seed (one settle each, not a search of
    the cover), and the error says so for every sub-seed tried."""
    import logging

    from station.scenes import SceneUnreachable, generate_scene

    scenario = replace_scene(load_scenario(), objects=["cereal_box", "tuna_can"],
                             max_subseeds=2)
    with caplog.at_level(logging.DEBUG, logger="station.scenes"), \
            pytest.raises(SceneUnreachable) as err:
        generate_scene(scenario, 11, (0.1, 0.1), "cereal_box", family="pile")
    message = str(err.value)
    assert message.count("dropped for a new composition") == 2, message
    assert "sub-seed 1:" in message and "sub-seed 2:" not in message
    attempts = [r.getMessage() for r in caplog.records if " attempt " in r.getMessage()]
    assert len(attempts) == 2, attempts
