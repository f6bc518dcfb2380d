"""The scene generator's entry point (kept for existing imports): see ``station.scenes``.

``generate_scene(scenario, seed, visible, target, family)`` composes, settles and measures a
scene of the family given (default: the scenario's ``scene.family``).
"""

from __future__ import annotations

from station.scenes import FAMILIES, generate_scene, get_family
from station.scenes.geometry import has_free_end

__all__ = ["FAMILIES", "generate_scene", "get_family", "has_free_end"]
