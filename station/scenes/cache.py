"""Settled scenes cached on disk, shared by the methods of a batch.

A batch runs every method on the same seeded scene; generating it (settling, measuring the
visible fraction) is the same work each time. ``cached_scene`` keeps the ``SceneSpec`` (or
the reason a seed has no scene) in ``DIR/<key>.json``, the key hashing what the scene
depends on: the scenario's scene, camera and plant settings, the seed, the visible range,
the target, the family and the scene generator's own code and object catalog (an edited
generator never reads an old scene). Files are written atomically; an unreadable one is
generated again. Any method reading it gets the scene the generator would have returned.
"""

from __future__ import annotations

import hashlib
import json
import logging
from functools import cache
from pathlib import Path

from core.atomic_io import atomic_write_json
from station.sim.code_version import code_hash
from station.sim.scene_spec import SceneSpec

log = logging.getLogger(__name__)


@cache
def _code_hash() -> str:
    """Every module scene generation imports (``station.scenes``' import closure) and the
    object catalog's file."""
    from station.sim.catalog import CATALOG_FILE

    return code_hash(["station.scenes"], [CATALOG_FILE])


def scene_key(scenario, seed: int, visible: tuple[float, float], target: str | None,
              family: str | None) -> str:
    """The cache key of one ``generate_scene`` call."""
    from pydrake.common.yaml import yaml_dump_typed

    from station.sim.object_sets import scenario_objects

    parts = [yaml_dump_typed(scenario.scene), yaml_dump_typed(scenario.camera),
             yaml_dump_typed(scenario.plant_config), int(seed), [float(v) for v in visible],
             target, family, _code_hash()]
    objects_key = scenario_objects(scenario).key
    if objects_key:  # (the bundled set keeps its keys)
        parts.append(objects_key)
    return hashlib.sha256(json.dumps(parts).encode()).hexdigest()[:24]


def cached_scene(cache_dir: str | Path, scenario, seed: int, visible: tuple[float, float],
                 target: str | None = None, family: str | None = None) -> SceneSpec:
    """``generate_scene(scenario, seed, visible, target, family)``, read from ``cache_dir``
    when an earlier call stored it; a seed without a scene raises ``SceneUnreachable`` again
    with the stored reason."""
    from station.scenes import SceneUnreachable, generate_scene

    path = Path(cache_dir) / f"{scene_key(scenario, seed, visible, target, family)}.json"
    try:
        record = json.loads(path.read_text())
        if "unreachable" in record:
            raise SceneUnreachable(record["unreachable"])
        return SceneSpec.from_dict(record["scene"])
    except (OSError, ValueError, KeyError, TypeError):
        pass  # absent or unreadable: generate
    try:
        scene = generate_scene(scenario, seed, visible, target, family)
    except SceneUnreachable as err:
        _store(path, {"unreachable": str(err)})
        raise
    _store(path, {"scene": scene.to_dict()})
    return scene


def _store(path: Path, record: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(path, record, indent=None)
    except OSError as err:  # a read-only or remote folder: the episode goes on uncached
        log.warning("scene cache %s not written: %s", path, err)
