"""Scenes cached on disk for the methods of a batch: the same scene, the same record."""

from __future__ import annotations

import json

import pytest

from station.scenes import SceneUnreachable
from station.scenes.cache import cached_scene, scene_key

SEED, VISIBLE = 3, (0.45, 0.55)


def test_a_cached_scene_is_the_generated_one_and_is_read_back(scenario, tmp_path, monkeypatch):
    import station.scenes as generator

    first = cached_scene(tmp_path, scenario, SEED, VISIBLE)
    assert first.to_dict() == generator.generate_scene(scenario, SEED, VISIBLE).to_dict()
    (stored,) = tmp_path.glob("*.json")

    def no_generation(*args, **kwargs):
        raise AssertionError("generated again")

    monkeypatch.setattr(generator, "generate_scene", no_generation)
    again = cached_scene(tmp_path, scenario, SEED, VISIBLE)
    assert json.loads(json.dumps(again.to_dict())) == json.loads(json.dumps(first.to_dict()))
    assert again.objects[0].pose().IsExactlyEqualTo(first.objects[0].pose())
    stored.write_text("{not json")  # unreadable: generated again (here: refused loudly)
    with pytest.raises(AssertionError, match="generated again"):
        cached_scene(tmp_path, scenario, SEED, VISIBLE)


def test_a_seed_without_a_scene_is_remembered(scenario, tmp_path, monkeypatch):
    import station.scenes as generator

    calls = []

    def unreachable(*args, **kwargs):
        calls.append(args)
        raise SceneUnreachable("scene seed 7 (lean): no composition reached 0.30")

    monkeypatch.setattr(generator, "generate_scene", unreachable)
    for _ in range(2):
        with pytest.raises(SceneUnreachable, match="no composition reached 0.30"):
            cached_scene(tmp_path, scenario, 7, (0.25, 0.35))
    assert len(calls) == 1


def test_the_key_names_everything_the_scene_depends_on(scenario):
    from station.sim.scenario import replace_scene

    base = scene_key(scenario, SEED, VISIBLE, None, None)
    assert base == scene_key(scenario, SEED, VISIBLE, None, None)
    assert len({base, scene_key(scenario, SEED + 1, VISIBLE, None, None),
                scene_key(scenario, SEED, (0.4, 0.5), None, None),
                scene_key(scenario, SEED, VISIBLE, "book", None),
                scene_key(scenario, SEED, VISIBLE, None, "pile"),
                scene_key(replace_scene(scenario, max_objects=3), SEED, VISIBLE, None, None)}) == 6


def test_an_episode_from_the_cache_has_the_same_record(tmp_path, monkeypatch):
    import station.scenes
    import station.tasks.single as single

    calls = []

    def counting(*args, **kw):
        calls.append(args[1])
        return station.scenes.generate_scene.__wrapped__(*args, **kw)

    counting.__wrapped__ = station.scenes.generate_scene
    monkeypatch.setattr(station.scenes, "generate_scene", counting)  # the cache's lookup
    monkeypatch.setattr(single, "generate_scene", counting)  # the episode without a cache
    config = single.EpisodeConfig(method="oracle", visible_fraction=0.5)
    cached = single.EpisodeConfig(method="oracle", visible_fraction=0.5,
                                  scene_cache=str(tmp_path))
    plain = single.run_episode(config, SEED)
    first = single.run_episode(cached, SEED)
    assert len(calls) == 2  # generated without a cache, and once into it
    second = single.run_episode(cached, SEED)
    assert len(calls) == 2  # read back: the generator is not called again
    timing = ("stages", "wall_seconds", "cpu_seconds")
    for record in (first, second):
        assert {k: v for k, v in record.items() if k not in timing} == \
            {k: v for k, v in plain.items() if k not in timing}
