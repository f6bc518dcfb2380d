"""Seeded procedural objects beyond the catalog's boxes and cylinders.

Each object is a rigid compound of primitive parts (boxes, cylinders) posed in the object
frame (origin at the footprint centre, z = 0 at the bottom of the unrotated object). Its
URDF has one link with one ``<visual>`` (flat colour) and one ``<collision>`` per part:
compound collision geometry, with the inertia of the union (uniform density). Sizes keep a
grasp within the station gripper's 110 mm opening (incl. 2 x 8 mm clearance): every family
has a part or a side narrower than about 90 mm, and at least 15 mm tall where the pads reach.

Families (metres):
  * ``mug``: cylinder body (r 0.030-0.042, h 0.07-0.11) and a handle loop: a vertical bar
    (box or cylinder, 8-14 mm thick) 12-30 mm off the body on two connector boxes.
  * ``l_shape``: two boxes meeting at a corner (arms 0.09-0.16 and 0.06-0.12 long,
    25-45 mm wide, 20-40 mm thick).
  * ``tool``: cylinder handle (r 18-24 mm, 0.08-0.12 long) with a thin blade box: a knife
    blade (14-24 x 2-4 mm, 0.08-0.14 long) or a screwdriver shaft (5-8 mm square). Lying
    handles thinner than ~36 mm have no labelled grasp: the labeler closes at the pad
    centre height (>= 25.5 mm), above such a handle's widest line (friction cone).
  * ``ring``: a torus of 10-16 boxes around a circle (mid radius 0.030-0.048, wall 8-16 mm,
    height 15-35 mm); the hole (>= 44 mm) takes a finger.
  * ``shoe``: low, long blob: sole box, toe and heel cylinders, upper box and sometimes a
    sloped vamp box (0.15-0.22 long, 60-85 mm wide, 50-75 mm tall).
  * ``plain_box`` / ``plain_cylinder``: one textureless primitive in a flat colour.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from perception.compound_primitive import CompoundPrimitive, primitive_volume
from perception.labeler import Primitive
from station.sim.catalog import ObjectInfo
from station.sim.resting import resting_rotations

Rgb = tuple[float, float, float]
Vec3 = tuple[float, float, float]
DENSITY = (300.0, 900.0)  # kg/m^3, drawn per object
MASS_RANGE = (0.03, 0.6)  # kg
NAME_PREFIX = "proc_"  # z.txt names: proc_<family>_<index>; a family's images share a prefix


def rpy_matrix(rpy: Vec3) -> np.ndarray:
    """Rotation matrix of URDF/Drake roll-pitch-yaw angles."""
    return RotationMatrix(RollPitchYaw(*rpy)).matrix()


@dataclass(frozen=True)
class Part:
    """One primitive of an object: box (x, y, z extents) or cylinder (radius, length)."""

    shape: str
    size: tuple[float, ...]
    xyz: Vec3
    rpy: Vec3 = (0.0, 0.0, 0.0)
    colour: Rgb = (0.5, 0.5, 0.5)

    def primitive(self) -> Primitive:
        """The part's ``Primitive`` (in its own frame)."""
        return Primitive(self.shape, self.size)

    def pose(self) -> np.ndarray:
        """X_OP (4x4): the part's frame in the object frame."""
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = rpy_matrix(self.rpy), self.xyz
        return X

    def moments(self) -> np.ndarray:
        """Inertia (3x3) per kg about the part's centre, in its own frame."""
        if self.shape == "box":
            x, y, z = np.square(self.size)
            return np.diag([y + z, x + z, x + y]) / 12.0
        r2, h2 = self.size[0] ** 2, self.size[1] ** 2
        return np.diag([(3 * r2 + h2) / 12.0, (3 * r2 + h2) / 12.0, r2 / 2.0])


@dataclass(frozen=True)
class ProceduralObject:
    """A procedural object: name (``proc_<family>_<index>``), parts, mass, resting poses."""

    name: str
    family: str
    parts: tuple[Part, ...]
    mass: float
    rests: tuple[tuple[np.ndarray, float], ...] = field(compare=False, default=())

    def compound(self) -> CompoundPrimitive:
        """The labeler's shape of the object (object frame)."""
        return CompoundPrimitive([(p.primitive(), p.pose()) for p in self.parts])

    def corners(self) -> np.ndarray:
        """Points bounding the object (object frame)."""
        return self.compound().corners()

    def centre(self) -> np.ndarray:
        """Centre of the object's bounding box (object frame)."""
        c = self.corners()
        return (c.min(axis=0) + c.max(axis=0)) / 2

    def resting_height(self, R_WO: np.ndarray) -> float:
        """Height of the object origin above the table when rotated by ``R_WO``."""
        return float(-(self.corners() @ np.asarray(R_WO).T)[:, 2].min())

    def inertia(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre of mass, 3x3 rotational inertia about it) of the union, uniform density
        (overlapping volume counted twice: parts overlap little)."""
        vol = np.array([primitive_volume(p.primitive()) for p in self.parts])
        m = self.mass * vol / vol.sum()
        com = sum(mk * np.asarray(p.xyz) for mk, p in zip(m, self.parts, strict=True)) / self.mass
        inertia = np.zeros((3, 3))
        for mk, p in zip(m, self.parts, strict=True):
            R, c = rpy_matrix(p.rpy), np.asarray(p.xyz) - com
            inertia += mk * (R @ p.moments() @ R.T + (c @ c) * np.eye(3) - np.outer(c, c))
        return com, inertia

    def urdf(self) -> str:
        """URDF text: one link ``base_link``, a visual and a collision per part."""
        com, inertia = self.inertia()
        elements = []
        for k, p in enumerate(self.parts):
            origin = f'<origin xyz="{_vec(p.xyz)}" rpy="{_vec(p.rpy)}"/>'
            geometry = (f'<box size="{_vec(p.size)}"/>' if p.shape == "box" else
                        f'<cylinder radius="{_num(p.size[0])}" length="{_num(p.size[1])}"/>')
            elements.append(
                f'    <visual name="visual_{k}">{origin}<geometry>{geometry}</geometry>'
                f'<material name="{self.name}_part{k}"><color rgba="{_vec(p.colour)} 1"/>'
                f'</material></visual>\n'
                f'    <collision name="collision_{k}">{origin}<geometry>{geometry}</geometry>'
                f'{_contact(p)}</collision>')
        i = inertia
        return (f'<?xml version="1.0"?>\n<robot name="{self.name}" '
                f'xmlns:drake="http://drake.mit.edu">\n  <link name="base_link">\n'
                f'    <inertial><origin xyz="{_vec(com)}" rpy="0 0 0"/>'
                f'<mass value="{_num(self.mass)}"/><inertia ixx="{_num(i[0, 0])}" '
                f'ixy="{_num(i[0, 1])}" ixz="{_num(i[0, 2])}" iyy="{_num(i[1, 1])}" '
                f'iyz="{_num(i[1, 2])}" izz="{_num(i[2, 2])}"/></inertial>\n'
                + "\n".join(elements) + "\n  </link>\n</robot>\n")

    def write_urdf(self, path: str | Path) -> Path:
        """Write ``urdf()`` to ``path``; returns the path."""
        path = Path(path)
        path.write_text(self.urdf())
        return path


def _num(v: float) -> str:
    return f"{float(v):.9g}"


def _vec(v) -> str:
    return " ".join(_num(x) for x in v)


def _contact(p: Part) -> str:
    """Proximity properties as for the catalog objects (compliant hydroelastic, 5 MPa)."""
    hint = "" if p.shape == "box" else \
        f'<drake:mesh_resolution_hint value="{_num(min(0.02, max(0.004, p.size[0])))}"/>'
    return ('<drake:proximity_properties><drake:mu_static value="0.6"/>'
            '<drake:mu_dynamic value="0.5"/><drake:hunt_crossley_dissipation value="5"/>'
            '<drake:point_contact_stiffness value="100000"/><drake:compliant_hydroelastic/>'
            f'<drake:hydroelastic_modulus value="5000000"/>{hint}</drake:proximity_properties>')


_UPRIGHT, _FLIPPED = np.eye(3), np.diag([1.0, -1.0, -1.0])


def _colour(rng: np.random.Generator, lo: float = 0.08, hi: float = 0.92) -> Rgb:
    return tuple(float(c) for c in rng.uniform(lo, hi, size=3))


def _grey(rng: np.random.Generator, lo: float, hi: float) -> Rgb:
    v = float(rng.uniform(lo, hi))
    return (v, v, min(1.0, 1.03 * v))


def _mug(rng: np.random.Generator):
    r, h = rng.uniform(0.030, 0.042), rng.uniform(0.07, 0.11)
    gap, bar, width = rng.uniform(0.012, 0.03), rng.uniform(0.008, 0.014), rng.uniform(0.012, 0.02)
    tall, zc = h * rng.uniform(0.5, 0.75), h * rng.uniform(0.45, 0.55)
    thick = rng.uniform(0.007, 0.012)
    c = _colour(rng)
    xb = r + gap + bar / 2
    handle = (Part("box", (bar, width, tall), (xb, 0, zc), colour=c) if rng.uniform() < 0.5
              else Part("cylinder", (bar / 2, tall), (xb, 0, zc), colour=c))
    x0 = r - 0.004  # connectors start inside the body
    links = [Part("box", (xb - x0, width, thick), ((x0 + xb) / 2, 0, zc + s * (tall - thick) / 2),
                  colour=c) for s in (-1, 1)]
    return [Part("cylinder", (r, h), (0, 0, h / 2), colour=c), handle, *links], \
        [(_UPRIGHT, 0.75), (_FLIPPED, 0.25)]


def _l_shape(rng: np.random.Generator):
    t, wa, wb = rng.uniform(0.02, 0.04), rng.uniform(0.025, 0.045), rng.uniform(0.025, 0.045)
    la, lb = rng.uniform(0.09, 0.16), rng.uniform(0.06, 0.12)
    c = _colour(rng)
    return [Part("box", (la, wa, t), (la / 2, wa / 2, t / 2), colour=c),
            Part("box", (wb, lb, t), (wb / 2, lb / 2, t / 2), colour=c)], \
        [(_UPRIGHT, 0.5), (_FLIPPED, 0.5)]


def _tool(rng: np.random.Generator):
    rh, lh = rng.uniform(0.018, 0.024), rng.uniform(0.08, 0.12)  # thinner: pads too high
    if rng.uniform() < 0.5:  # knife blade
        lb, wb, tb = rng.uniform(0.08, 0.14), rng.uniform(0.014, 0.024), rng.uniform(0.002, 0.004)
    else:  # screwdriver shaft
        lb = rng.uniform(0.06, 0.12)
        wb = tb = rng.uniform(0.005, 0.008)
    handle = Part("cylinder", (rh, lh), (lh / 2, 0, rh), (0, math.pi / 2, 0), _colour(rng))
    blade = Part("box", (lb + 0.01, wb, tb), (lh + lb / 2 - 0.005, 0, rh),  # 1 cm in the handle
                 colour=_grey(rng, 0.55, 0.85))
    return [handle, blade], [(_UPRIGHT, 1.0)]  # on the handle, the light blade cantilevered


def _ring(rng: np.random.Generator):
    k, radius = int(rng.integers(10, 17)), rng.uniform(0.03, 0.048)
    wall, h = rng.uniform(0.008, 0.016), rng.uniform(0.015, 0.035)
    chord = 2 * (radius + wall / 2) * math.tan(math.pi / k)  # outer corners meet
    phase, c = rng.uniform(0, 2 * math.pi / k), _colour(rng)
    angles = phase + 2 * math.pi * np.arange(k) / k
    return [Part("box", (wall, chord, h), (radius * math.cos(a), radius * math.sin(a), h / 2),
                 (0, 0, float(a)), c) for a in angles], [(_UPRIGHT, 1.0)]


def _shoe(rng: np.random.Generator):
    length, w, sole = rng.uniform(0.15, 0.22), rng.uniform(0.06, 0.085), rng.uniform(0.015, 0.025)
    tall, toe_h = rng.uniform(0.05, 0.075), rng.uniform(0.03, 0.045)
    upper_len = length * rng.uniform(0.45, 0.6) - w / 2
    upper_c, sole_c = _colour(rng), _grey(rng, 0.1, 0.95)
    toe_x, heel_x = length / 2 - w / 2, -(length / 2 - w / 2)
    parts = [Part("box", (length - w, w, sole), (0, 0, sole / 2), colour=sole_c),
             Part("cylinder", (w / 2, toe_h), (toe_x, 0, toe_h / 2), colour=upper_c),
             Part("cylinder", (w / 2 * rng.uniform(0.85, 1.0), tall), (heel_x, 0, tall / 2),
                  colour=upper_c),
             Part("box", (upper_len, w * rng.uniform(0.85, 0.95), tall),
                  (heel_x + upper_len / 2, 0, tall / 2), colour=upper_c)]
    if rng.uniform() < 0.5:  # sloped vamp from the upper's front top down to the toe's top
        a, b = np.array([heel_x + upper_len, tall]), np.array([toe_x, toe_h])
        pitch, thick = math.atan2(a[1] - b[1], b[0] - a[0]), 0.015
        mid = (a + b) / 2 - thick / 2 * np.array([math.sin(pitch), math.cos(pitch)])
        parts.append(Part("box", (float(np.linalg.norm(b - a)), 0.85 * w, thick),
                          (mid[0], 0, mid[1]), (0, pitch, 0), upper_c))
    return parts, [(_UPRIGHT, 1.0)]


def _plain(shape: str, size: tuple[float, ...], rng: np.random.Generator):
    rests = resting_rotations(ObjectInfo("plain", shape, size, 0.1))
    return [Part(shape, size, (0, 0, 0), colour=_colour(rng, 0.03, 0.97))], rests


def _plain_box(rng: np.random.Generator):
    size = (rng.uniform(0.05, 0.16), rng.uniform(0.04, 0.085), rng.uniform(0.025, 0.08))
    return _plain("box", tuple(float(s) for s in size), rng)


def _plain_cylinder(rng: np.random.Generator):
    return _plain("cylinder", (float(rng.uniform(0.02, 0.04)), float(rng.uniform(0.05, 0.15))),
                  rng)


FAMILY_BUILDERS: dict[str, Callable] = {
    "mug": _mug, "l_shape": _l_shape, "tool": _tool, "ring": _ring, "shoe": _shoe,
    "plain_box": _plain_box, "plain_cylinder": _plain_cylinder}
FAMILIES: tuple[str, ...] = tuple(FAMILY_BUILDERS)


def object_name(family: str, index: int) -> str:
    """The dataset name of a procedural object: ``proc_<family>_<index:03d>``."""
    return f"{NAME_PREFIX}{family}_{index:03d}"


def parse_object_name(name: str) -> tuple[str, int] | None:
    """(family, index) of a procedural object's name, None for any other name."""
    stem, _, index = name.rpartition("_")
    family = stem[len(NAME_PREFIX):]
    ok = stem.startswith(NAME_PREFIX) and family in FAMILY_BUILDERS and index.isdigit()
    return (family, int(index)) if ok else None


def make_object(family: str, rng: np.random.Generator, index: int = 0) -> ProceduralObject:
    """A random object of ``family`` (deterministic for the generator's state), recentred so
    its footprint is centred on the origin and, unrotated, it stands on z = 0."""
    if family not in FAMILY_BUILDERS:
        raise ValueError(f"unknown procedural family {family!r}; known: {', '.join(FAMILIES)}")
    raw, rests = FAMILY_BUILDERS[family](rng)
    density = rng.uniform(*DENSITY)
    parts = tuple(Part(p.shape, tuple(float(s) for s in p.size), tuple(float(v) for v in p.xyz),
                       tuple(float(v) for v in p.rpy), p.colour) for p in raw)
    corners = CompoundPrimitive([(p.primitive(), p.pose()) for p in parts]).corners()
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    parts = tuple(Part(p.shape, p.size, tuple(float(v) for v in np.asarray(p.xyz) + shift),
                       p.rpy, p.colour) for p in parts)
    volume = sum(primitive_volume(p.primitive()) for p in parts)
    mass = float(np.clip(density * volume, *MASS_RANGE))
    return ProceduralObject(object_name(family, index), family, parts, mass,
                            tuple((np.asarray(R, dtype=float), float(w)) for R, w in rests))
