"""Small SDFormat text builders shared by every generated model.

Everything returns plain strings so the output is stable byte-for-byte; numbers are formatted
with :func:`fmt` (at most 9 significant digits, no trailing zeros).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

Vec3 = Sequence[float]


def fmt(x: float) -> str:
    """Format a number compactly and deterministically (9 significant digits)."""
    if abs(x) < 1e-12:
        return "0"
    return f"{x:.9g}"


def vec(v: Iterable[float]) -> str:
    """Space-separated numbers."""
    return " ".join(fmt(x) for x in v)


def pose(xyz: Vec3 = (0, 0, 0), rpy: Vec3 = (0, 0, 0), relative_to: str | None = None) -> str:
    """A `<pose>` element (rpy in radians)."""
    rel = f' relative_to="{relative_to}"' if relative_to else ""
    return f"<pose{rel}>{vec(xyz)} {vec(rpy)}</pose>"


def indent(text: str, n: int) -> str:
    """Indent every non-empty line of `text` by n spaces."""
    pad = " " * n
    return "\n".join(pad + line if line else line for line in text.splitlines())


# ---------------------------------------------------------------- inertia of solid primitives


def box_inertia(mass: float, size: Vec3) -> tuple[float, float, float]:
    """Principal moments (ixx, iyy, izz) of a solid box with full extents `size`."""
    x, y, z = size
    k = mass / 12.0
    return k * (y * y + z * z), k * (x * x + z * z), k * (x * x + y * y)


def cylinder_inertia(mass: float, radius: float, length: float) -> tuple[float, float, float]:
    """Principal moments of a solid cylinder whose axis is z."""
    i_xy = mass * (3 * radius * radius + length * length) / 12.0
    return i_xy, i_xy, 0.5 * mass * radius * radius


def inertial(mass: float, moments: Vec3, com: Vec3 = (0, 0, 0)) -> str:
    """An `<inertial>` element with a diagonal inertia at `com`."""
    ixx, iyy, izz = moments
    return (
        "<inertial>\n"
        f"  {pose(com)}\n"
        f"  <mass>{fmt(mass)}</mass>\n"
        "  <inertia>\n"
        f"    <ixx>{fmt(ixx)}</ixx><ixy>0</ixy><ixz>0</ixz>\n"
        f"    <iyy>{fmt(iyy)}</iyy><iyz>0</iyz><izz>{fmt(izz)}</izz>\n"
        "  </inertia>\n"
        "</inertial>"
    )


# ---------------------------------------------------------------- geometry


def box(size: Vec3) -> str:
    """Box geometry."""
    return f"<box><size>{vec(size)}</size></box>"


def cylinder(radius: float, length: float) -> str:
    """Cylinder geometry (axis z)."""
    return f"<cylinder><radius>{fmt(radius)}</radius><length>{fmt(length)}</length></cylinder>"


def capsule(radius: float, length: float) -> str:
    """Capsule geometry (axis z); `length` excludes the caps."""
    return f"<capsule><radius>{fmt(radius)}</radius><length>{fmt(length)}</length></capsule>"


def mesh(uri: str) -> str:
    """Mesh geometry by URI (relative paths resolve next to the SDF)."""
    return f"<mesh><uri>{uri}</uri></mesh>"


@dataclass(frozen=True)
class Contact:
    """Drake proximity properties for a collision geometry."""

    mu_static: float = 0.6
    mu_dynamic: float = 0.5
    dissipation: float = 2.0  # Hunt-Crossley, s/m
    stiffness: float | None = None  # point-contact stiffness, N/m
    hydro_modulus: float | None = None  # compliant hydroelastic modulus, Pa
    resolution_hint: float | None = None
    rigid_hydroelastic: bool = False  # static fixtures: rigid, so object contacts stay cheap

    def properties(self) -> list[tuple[str, float | None]]:
        """(drake tag, value) pairs in document order; None = an empty flag element."""
        props: list[tuple[str, float | None]] = [
            ("mu_static", self.mu_static), ("mu_dynamic", self.mu_dynamic),
            ("hunt_crossley_dissipation", self.dissipation)]
        if self.stiffness is not None:
            props.append(("point_contact_stiffness", self.stiffness))
        if self.rigid_hydroelastic:
            props.append(("rigid_hydroelastic", None))
        elif self.hydro_modulus is not None:
            props += [("compliant_hydroelastic", None),
                      ("hydroelastic_modulus", self.hydro_modulus)]
        if self.resolution_hint is not None:
            props.append(("mesh_resolution_hint", self.resolution_hint))
        return props

    def xml(self, urdf: bool = False) -> str:
        """The `<drake:proximity_properties>` element (SDFormat, or URDF's value attributes)."""
        lines = []
        for tag, value in self.properties():
            if value is None:
                lines.append(f"<drake:{tag}/>")
            elif urdf:
                lines.append(f'<drake:{tag} value="{fmt(value)}"/>')
            else:
                lines.append(f"<drake:{tag}>{fmt(value)}</drake:{tag}>")
        body = "\n".join("  " + x for x in lines)
        return f"<drake:proximity_properties>\n{body}\n</drake:proximity_properties>"


def geometry_element(tag: str, name: str, geometry: str, at: str, extra: str | None) -> str:
    """A `<collision>`/`<visual>` element: optional `<pose>`, geometry, then ``extra``."""
    parts = [f'<{tag} name="{name}">']
    if at:
        parts.append("  " + at)
    parts.append(f"  <geometry>{geometry}</geometry>")
    if extra:
        parts.append(indent(extra, 2))
    parts.append(f"</{tag}>")
    return "\n".join(parts)


def collision(name: str, geometry: str, contact: Contact | None = None, at: str = "") -> str:
    """A `<collision>` element; `at` is an optional `<pose>`."""
    return geometry_element("collision", name, geometry, at,
                             contact.xml() if contact is not None else None)


def visual(name: str, geometry: str, rgba: Vec3 | None = None, at: str = "") -> str:
    """A `<visual>` element with an optional diffuse colour."""
    material = f"<material><diffuse>{vec(rgba)}</diffuse></material>" if rgba is not None else None
    return geometry_element("visual", name, geometry, at, material)


def link(name: str, body: Sequence[str], at: str = "") -> str:
    """A `<link>` element holding the given child elements."""
    inner = [at] if at else []
    inner.extend(body)
    return f'<link name="{name}">\n' + indent("\n".join(inner), 2) + "\n</link>"


def model(name: str, body: Sequence[str]) -> str:
    """A complete SDF 1.9 document with one model."""
    inner = "\n".join(body)
    return (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by tools/generate_models.py; do not edit by hand. -->\n"
        '<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n'
        f'  <model name="{name}">\n' + indent(inner, 4) + "\n  </model>\n</sdf>\n"
    )


def filter_group(name: str, members: Sequence[str]) -> str:
    """A collision filter group whose members never collide with each other."""
    lines = [f'<drake:collision_filter_group name="{name}">']
    lines += [f"  <drake:member>{m}</drake:member>" for m in members]
    ignored = "drake:ignored_collision_filter_group"
    lines.append(f"  <{ignored}>{name}</{ignored}>")
    lines.append("</drake:collision_filter_group>")
    return "\n".join(lines)


def deg(x: float) -> float:
    """Degrees to radians."""
    return math.radians(x)
