"""The object catalog: shape, size, mass, category and texture family of each object.

The bundled objects are listed in models/objects/catalog.yaml (a look-alike names the object
whose artwork it shares). Objects of other sets are read from their model files
(``station.sim.model_reader``) and registered here by ``station.sim.object_sets``; every
consumer asks ``get_object`` and reads geometry from the entry, never from a name.

Frames: an entry's geometry lives in its *object frame* O, the centre and axes of its
collision primitive (the bounding box of a compound's parts). A bundled object's body frame
is O; a model file's body frame B may differ: ``X_BO`` converts (``object_pose`` /
``body_pose``). Poses in a ``SceneSpec`` are X_WO.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import yaml

from core.errors import InputError
from station.sim.paths import MODELS_DIR

CATALOG_FILE = MODELS_DIR / "objects" / "catalog.yaml"
BUNDLED_BODY = "base_link"
Matrix = tuple[tuple[float, ...], ...]  # a 4x4 transform as nested tuples (hashable)


@dataclass(frozen=True)
class Part:
    """One collision primitive of a compound: shape, size (as ``ObjectInfo``), X_OP (4x4)."""

    shape: str
    size: tuple[float, ...]
    X_OP: Matrix


@dataclass(frozen=True)
class ObjectInfo:
    """Geometry of one catalog object in its object frame (the centre of its primitive)."""

    name: str
    shape: str  # "box" | "cylinder" | "sphere" (a compound: its bounding box, see ``parts``)
    size: tuple[float, ...]  # box: (x, y, z) extents; cylinder: (radius, length); sphere: (r,)
    mass: float
    category: str = ""
    family: str = ""  # texture family: a look-alike names the object whose artwork it shares
    model: str = ""  # model file (URL or path); "" = the bundled URDF
    body: str = BUNDLED_BODY  # the model's one body
    X_BO: Matrix | None = None  # object frame in the body frame; None = identity
    parts: tuple[Part, ...] = ()  # a compound's primitives (empty: the one primitive)
    packages: tuple[tuple[str, str], ...] = ()  # (name, folder) the model file needs
    inertia: tuple[float, ...] = ()  # (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) about Bcm, body frame
    visual: str = ""  # the visual mesh file ("" = a primitive or the bundled OBJ)
    texture: str = ""  # its texture image ("" = none: flat colour)
    contact_defaults: bool = False  # the station's default contact properties were applied
    own_friction: bool = False  # ... except the friction the model file gives
    notes: tuple[str, ...] = field(default=(), compare=False)  # what the reader ignored

    @property
    def model_url(self) -> str:
        """The object's model file (bundled: URDF, which Drake parses ~50x faster than SDF)."""
        return self.model or f"package://occgrasp/objects/{self.name}/{self.name}.urdf"

    def _X_BO(self):
        from pydrake.math import RigidTransform

        return RigidTransform(np.asarray(self.X_BO, dtype=float))

    def object_pose(self, X_WB):
        """X_WO from the body's pose X_WB (a RigidTransform)."""
        return X_WB if self.X_BO is None else X_WB @ self._X_BO()

    def body_pose(self, X_WO):
        """X_WB for the object pose X_WO (a RigidTransform)."""
        return X_WO if self.X_BO is None else X_WO @ self._X_BO().inverse()

    def labeler_shape(self):
        """The labeler's shape in the object frame: a ``Primitive`` or, for a compound, a
        ``CompoundPrimitive``."""
        from perception.labeler import Primitive

        if not self.parts:
            return Primitive(self.shape, self.size)
        from perception.compound_primitive import CompoundPrimitive

        return CompoundPrimitive([(Primitive(p.shape, p.size), np.asarray(p.X_OP, float))
                                  for p in self.parts])

    def extents(self) -> np.ndarray:
        """Full extents of the primitive along its body x, y, z axes."""
        if self.shape == "box":
            return np.array(self.size, dtype=float)
        if self.shape == "sphere":
            return np.full(3, 2.0 * self.size[0])
        r, length = self.size
        return np.array([2 * r, 2 * r, length], dtype=float)

    def resting_rotation(self) -> np.ndarray:
        """Rotation (3x3, R_WO at zero yaw) of the object's most natural resting pose.

        Boxes lie on their largest face (shortest extent vertical); long cylinders lie on
        their side (axis along world x), short ones stand upright.
        """
        if self.shape == "sphere":
            return np.eye(3)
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


_REGISTERED: dict[str, ObjectInfo] = {}  # objects read from model files, by name


def register_objects(infos: list[ObjectInfo], source: str) -> None:
    """Make model-file objects known to ``get_object``; InputError (naming ``source``) when
    a name is already another object's."""
    for info in infos:
        known = load_catalog().get(info.name) or _REGISTERED.get(info.name)
        if known is not None and known != info:
            raise InputError(f"{source}: duplicate object name {info.name!r} "
                             f"({info.model_url} and {known.model_url})")
        _REGISTERED[info.name] = info


def all_objects() -> dict[str, ObjectInfo]:
    """Every object known to this process: the bundled catalog and registered ones."""
    return {**load_catalog(), **_REGISTERED}


def base_objects(names: list[str] | None = None) -> list[str]:
    """Those of ``names`` (default: the bundled catalog) that are not look-alikes of
    another (sorted)."""
    return sorted(n for n in (load_catalog() if names is None else names)
                  if get_object(n).family == n)


def lookalikes(name: str, names: list[str] | None = None) -> list[str]:
    """Other objects (of ``names``, default all) sharing ``name``'s texture family (sorted)."""
    family = get_object(name).family
    pool = all_objects() if names is None else names
    return sorted(n for n in pool if n != name and get_object(n).family == family)


def get_object(name: str) -> ObjectInfo:
    """One catalog object; InputError listing the known names when it does not exist."""
    info = load_catalog().get(name) or _REGISTERED.get(name)
    if info is None:
        raise InputError(f"unknown object {name!r}; known: {', '.join(sorted(all_objects()))}")
    return info
