"""The object catalog (models/objects/catalog.yaml): shape, size, mass, category and texture
family of each object (a look-alike names the object whose artwork it shares)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import yaml

from perception.errors import InputError
from station.sim.paths import MODELS_DIR

CATALOG_FILE = MODELS_DIR / "objects" / "catalog.yaml"


@dataclass(frozen=True)
class ObjectInfo:
    """Geometry of one catalog object; the body frame is the centre of its primitive."""

    name: str
    shape: str  # "box" | "cylinder"
    size: tuple[float, ...]  # box: (x, y, z) extents; cylinder: (radius, length)
    mass: float
    category: str = ""
    family: str = ""  # texture family: a look-alike names the object whose artwork it shares

    @property
    def model_url(self) -> str:
        """The object's model file (URDF: Drake parses it ~50x faster than SDFormat)."""
        return f"package://occgrasp/objects/{self.name}/{self.name}.urdf"

    def extents(self) -> np.ndarray:
        """Full extents of the primitive along its body x, y, z axes."""
        if self.shape == "box":
            return np.array(self.size, dtype=float)
        r, length = self.size
        return np.array([2 * r, 2 * r, length], dtype=float)

    def resting_rotation(self) -> np.ndarray:
        """Rotation (3x3, R_WO at zero yaw) of the object's most natural resting pose.

        Boxes lie on their largest face (shortest extent vertical); long cylinders lie on
        their side (axis along world x), short ones stand upright.
        """
        if self.shape == "cylinder":
            r, length = self.size
            if length > 3.0 * r:
                return np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # body z -> world x
            return np.eye(3)
        ext = self.extents()
        order = np.argsort(ext)  # shortest axis goes to world z
        rot = np.zeros((3, 3))
        rot[2, order[0]] = 1.0
        rot[0, order[2]] = 1.0  # longest along world x
        rot[1, order[1]] = 1.0
        if np.linalg.det(rot) < 0:
            rot[1, order[1]] = -1.0
        return rot

    def resting_height(self) -> float:
        """Height of the body origin above the table in the resting pose."""
        return 0.5 * float(np.abs(self.resting_rotation() @ self.extents())[2])


@lru_cache(maxsize=1)
def load_catalog() -> dict[str, ObjectInfo]:
    """All catalog objects by name (validated)."""
    if not CATALOG_FILE.exists():
        raise InputError(f"object catalog not found: {CATALOG_FILE}")
    data = yaml.safe_load(CATALOG_FILE.read_text())
    objects: dict[str, ObjectInfo] = {}
    for entry in data.get("objects", []):
        info = ObjectInfo(name=entry["name"], shape=entry["shape"],
                          size=tuple(float(s) for s in entry["size"]),
                          mass=float(entry["mass"]), category=entry.get("category", ""),
                          family=entry.get("family", entry["name"]))
        if info.shape not in ("box", "cylinder"):
            raise InputError(f"{CATALOG_FILE}: object {info.name}: unknown shape {info.shape!r}")
        objects[info.name] = info
    return objects


def base_objects() -> list[str]:
    """Names of the catalog objects that are not look-alikes of another (sorted)."""
    return sorted(n for n, info in load_catalog().items() if info.family == n)


def lookalikes(name: str, names: list[str] | None = None) -> list[str]:
    """Other objects (of ``names``, default all) sharing ``name``'s texture family (sorted)."""
    family = get_object(name).family
    pool = load_catalog() if names is None else names
    return sorted(n for n in pool if n != name and get_object(n).family == family)


def get_object(name: str) -> ObjectInfo:
    """One catalog object; InputError listing the known names when it does not exist."""
    catalog = load_catalog()
    if name not in catalog:
        raise InputError(f"unknown object {name!r}; known: {', '.join(sorted(catalog))}")
    return catalog[name]
