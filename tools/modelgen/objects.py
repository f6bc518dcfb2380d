"""Household objects: sizes, masses, SDF + textured OBJ, and the catalog.

Boxes are listed with their smallest extent as z, so the identity orientation is their most
stable resting pose; cylinders stand upright (axis z). In that pose every object has a horizontal
extent <= 0.09 m (graspable by the 0.110 m gripper) and a height >= 0.02 m.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from . import mesh, sdf, texture, urdf

TEXTURE_SIDE = 512


@dataclass(frozen=True)
class ObjectSpec:
    """One catalog entry: box size = full extents, cylinder size = (radius, length)."""

    name: str
    shape: str
    size: tuple[float, ...]
    mass: float
    category: str
    mu: float = 0.6
    modulus: float = 5e6  # compliant hydroelastic modulus, Pa
    family: str = ""  # a look-alike: the object whose background and bands it shares


OBJECTS = [
    ObjectSpec("cracker_box", "box", (0.18, 0.085, 0.055), 0.30, "box"),
    ObjectSpec("cereal_box", "box", (0.19, 0.08, 0.05), 0.22, "box"),
    ObjectSpec("tea_box", "box", (0.14, 0.075, 0.065), 0.12, "box"),
    ObjectSpec("jello_box", "box", (0.089, 0.073, 0.028), 0.10, "box"),
    ObjectSpec("toothpaste_box", "box", (0.19, 0.045, 0.038), 0.12, "box"),
    ObjectSpec("mustard_bottle", "box", (0.175, 0.08, 0.055), 0.40, "bottle"),
    ObjectSpec("book", "box", (0.15, 0.085, 0.028), 0.25, "book"),
    ObjectSpec("remote_control", "box", (0.18, 0.05, 0.025), 0.12, "remote"),
    ObjectSpec("scissors", "box", (0.20, 0.07, 0.02), 0.08, "tool", mu=0.7),
    ObjectSpec("spatula", "box", (0.28, 0.065, 0.02), 0.07, "tool", mu=0.7),
    ObjectSpec("sponge", "box", (0.11, 0.07, 0.035), 0.05, "sponge", mu=0.7, modulus=1e6),
    ObjectSpec("soup_can", "cylinder", (0.0335, 0.10), 0.35, "can"),
    ObjectSpec("soda_can", "cylinder", (0.033, 0.122), 0.37, "can"),
    ObjectSpec("tuna_can", "cylinder", (0.043, 0.033), 0.17, "can"),
    ObjectSpec("water_bottle", "cylinder", (0.033, 0.18), 0.45, "bottle"),
    # Look-alikes: same category and texture family (colours, bands, brand word) as another.
    ObjectSpec("cereal_box_lite", "box", (0.18, 0.075, 0.05), 0.2, "box", family="cereal_box"),
    ObjectSpec("tea_box_mint", "box", (0.14, 0.07, 0.06), 0.11, "box", family="tea_box"),
    ObjectSpec("soup_can_lowsalt", "cylinder", (0.0335, 0.1), 0.35, "can", family="soup_can"),
]


def moments(spec: ObjectSpec) -> tuple[float, float, float]:
    """Solid-primitive principal moments for the spec's mass and size."""
    if spec.shape == "box":
        return sdf.box_inertia(spec.mass, spec.size)
    return sdf.cylinder_inertia(spec.mass, spec.size[0], spec.size[1])


def object_urdf(spec: ObjectSpec) -> str:
    """URDF with one link `base_link` at the primitive's centre, textured OBJ visual."""
    hint = None if spec.shape == "box" else 0.02
    contact = sdf.Contact(spec.mu, spec.mu - 0.1, 5.0, 1e5, spec.modulus, resolution_hint=hint)
    geom = urdf.box(spec.size) if spec.shape == "box" else urdf.cylinder(*spec.size)
    return urdf.robot(spec.name, "base_link", [
        urdf.inertial(spec.mass, moments(spec)),
        urdf.visual("visual", urdf.mesh(f"{spec.name}.obj")),
        urdf.collision("collision", geom, contact),
    ])


def seed_for(name: str, seed: int) -> int:
    """Stable per-name seed (independent of Python's hash randomisation)."""
    return (zlib.crc32(name.encode()) ^ (seed * 2654435761)) & 0xFFFFFFFF


def _faces(spec: ObjectSpec) -> list[mesh.Face]:
    if spec.shape == "box":
        return mesh.box_faces(spec.size)  # type: ignore[arg-type]
    return mesh.cylinder_faces(*spec.size)


def _family_states(parent: ObjectSpec, seed: int) -> tuple[str, list[dict]]:
    """The parent's brand word and generator state at the start of each face's artwork."""
    rng = np.random.default_rng(seed_for(parent.name, seed))
    faces = _faces(parent)
    brand, states = texture.word(rng), []
    texture.atlas(faces, mesh.pack(faces, TEXTURE_SIDE), TEXTURE_SIDE, rng, brand,
                  record=states)
    return brand, states


def textured_mesh(spec: ObjectSpec, seed: int) -> tuple[str, np.ndarray]:
    """OBJ text and BGR texture for an object (a look-alike shares its family's base art)."""
    rng = np.random.default_rng(seed_for(spec.name, seed))
    faces = _faces(spec)
    rects = mesh.pack(faces, TEXTURE_SIDE)
    if spec.shape == "box":
        obj = mesh.box_obj(spec.size, rects, TEXTURE_SIDE)
    else:
        obj = mesh.cylinder_obj(spec.size[0], spec.size[1], rects, TEXTURE_SIDE)
    brand, family = texture.word(rng), None
    if spec.family:
        brand, family = _family_states(next(o for o in OBJECTS if o.name == spec.family), seed)
    tex = texture.atlas(faces, rects, TEXTURE_SIDE, rng, brand, family=family)
    return obj.text(spec.name), tex


def write_png(path: Path, img: np.ndarray) -> None:
    """Deterministic maximally compressed PNG."""
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    assert ok
    path.write_bytes(buf.tobytes())


def write_object(root: Path, spec: ObjectSpec, seed: int) -> None:
    """Write <root>/<name>/<name>.{urdf,obj,mtl,png}."""
    d = root / spec.name
    d.mkdir(parents=True, exist_ok=True)
    obj, tex = textured_mesh(spec, seed)
    (d / f"{spec.name}.urdf").write_text(object_urdf(spec))
    (d / f"{spec.name}.obj").write_text(obj)
    (d / f"{spec.name}.mtl").write_text(mesh.mtl_text(spec.name))
    write_png(d / f"{spec.name}.png", tex)


def catalog_yaml(specs: list[ObjectSpec]) -> str:
    """catalog.yaml text in the format of docs/architecture.md."""
    out = ["# Generated by tools/generate_models.py; do not edit by hand.", "objects:"]
    for s in specs:
        out += [
            f"  - name: {s.name}",
            f"    shape: {s.shape}",
            f"    size: [{', '.join(sdf.fmt(x) for x in s.size)}]",
            f"    mass: {sdf.fmt(s.mass)}",
            f"    category: {s.category}",
        ] + ([f"    family: {s.family}"] if s.family else [])
    return "\n".join(out) + "\n"
