"""Catalog entries read from model files (SDFormat / URDF) with Drake's parser.

``read_model`` parses one model alone and reads what the station needs: its name (the
model's name in the file), its one body, the collision primitives (boxes, cylinders,
spheres and compounds of them; Drake's tiny point-contact spheres, radius below
``POINT_CONTACT_RADIUS``, are not the object's shape), mass, inertia and the visual mesh with
its texture. A model the station cannot use is refused with an ``InputError`` naming the
file and the problem.
``add_object`` adds a catalog object to a plant, giving a model without contact properties
the station's defaults (``STATION_CONTACT``, as the bundled objects' URDFs have).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from core.errors import InputError
from station.sim.catalog import Matrix, ObjectInfo, Part

POINT_CONTACT_RADIUS = 0.002  # m: a collision sphere smaller than this is a contact point
# The bundled objects' proximity properties: Coulomb friction (static, dynamic), Hunt-Crossley
# dissipation (s/m), point-contact stiffness (N/m), compliant hydroelastic modulus (Pa).
STATION_CONTACT = {"mu_static": 0.6, "mu_dynamic": 0.5, "dissipation": 5.0,
                   "stiffness": 1e5, "hydroelastic_modulus": 5e6}
CONTACT_KEYS = ("point_contact_stiffness", "hunt_crossley_dissipation")
FRICTION_TAGS = re.compile(r"mu_static|mu_dynamic|<mu>|<mu2>")  # friction the file gives


def _matrix(X) -> Matrix:
    return tuple(tuple(float(v) for v in row) for row in np.asarray(X.GetAsMatrix4()))


def _is_identity(X) -> bool:
    return bool(np.array_equal(np.asarray(X.GetAsMatrix4()), np.eye(4)))


def _add_packages(package_map, packages) -> None:
    """Point ``package_map`` at each (name, folder), replacing an entry elsewhere."""
    for name, folder in packages:
        if package_map.Contains(name):
            package_map.Remove(name)  # (never GetPath: a remote package would download)
        package_map.Add(name, str(folder))


def _parse(parser, model: str):
    if model.startswith("package://"):
        return parser.AddModels(url=model)
    return parser.AddModels(file_name=model)


def _check_source(model: str, package_map, where: str) -> Path:
    """The model's file; InputError for a missing file or an unknown package, before Drake
    parses."""
    if model.startswith("package://"):
        package = model[len("package://"):].split("/", 1)[0]
        if not package_map.Contains(package):
            raise InputError(f"{where}: unknown package {package!r} in {model} (give its "
                             "folder in the object set's package_paths: or with "
                             f"--package-path {package}=DIR)")
        try:
            root = package_map.GetPath(package)
        except RuntimeError as err:  # a remote package (drake_models) that cannot download
            raise InputError(f"{where}: package {package!r} is not available here "
                             f"({' '.join(str(err).split())[:160]}); give a local copy with "
                             f"--package-path {package}=DIR") from err
        path = Path(root) / model[len("package://"):].split("/", 1)[1]
    else:
        path = Path(model)
    if not path.is_file():
        raise InputError(f"{where}: model file not found: {path}")
    return path


def _texture_of(mesh: Path) -> str:
    """The texture image a visual mesh names ("" when none); InputError when it is named
    but missing."""
    names: list[str] = []
    if mesh.suffix.lower() == ".obj":
        for line in mesh.read_text(errors="replace").splitlines():
            if line.startswith("mtllib "):
                mtl = mesh.parent / line.split(None, 1)[1].strip()
                if mtl.is_file():
                    names += [m.split(None, 1)[1].strip() for m in mtl.read_text(
                        errors="replace").splitlines() if re.match(r"\s*map_Kd\s", m)]
    elif mesh.suffix.lower() == ".gltf":
        images = json.loads(mesh.read_text()).get("images", [])
        names += [im["uri"] for im in images if "uri" in im and not im["uri"].startswith("data:")]
    if not names:
        return ""
    return str(mesh.parent / names[0].split()[-1])


def _check_texture(texture: str, where: str) -> None:
    import cv2

    if not Path(texture).is_file():
        raise InputError(f"{where}: texture not found: {texture}")
    if cv2.imread(texture, cv2.IMREAD_UNCHANGED) is None:
        raise InputError(f"{where}: unreadable texture {texture} (not an image OpenCV reads)")


def _parts(plant, inspector, body, where: str) -> tuple[list[tuple[Part, object]], int, bool]:
    """(collision primitives with X_BP, point-contact spheres ignored, whether the model
    gives contact properties)."""
    from pydrake.geometry import Box, Cylinder, Sphere

    parts, points, has_contact = [], 0, False
    for gid in plant.GetCollisionGeometriesForBody(body):
        shape, name = inspector.GetShape(gid), inspector.GetName(gid)
        props = inspector.GetProximityProperties(gid)
        has_contact |= props is not None and (props.HasGroup("hydroelastic") or any(
            props.HasProperty("material", k) for k in CONTACT_KEYS))
        X_BP = inspector.GetPoseInFrame(gid)
        if is_point_contact(shape):
            points += 1
        elif isinstance(shape, Box):
            parts.append((Part("box", (shape.width(), shape.depth(), shape.height()), ()), X_BP))
        elif isinstance(shape, Cylinder):
            parts.append((Part("cylinder", (shape.radius(), shape.length()), ()), X_BP))
        elif isinstance(shape, Sphere):
            parts.append((Part("sphere", (shape.radius(),), ()), X_BP))
        else:
            kind = type(shape).__name__.lower()
            detail = (" (a non-convex collision mesh)" if kind == "mesh" else "")
            raise InputError(f"{where}: collision geometry {name!r} is a {kind}{detail}; the "
                             "station needs box, cylinder or sphere collision primitives")
    if not parts:
        raise InputError(f"{where}: no collision geometry (box, cylinder or sphere) on body "
                         f"{body.name()!r}" + (f" ({points} point-contact spheres only)"
                                               if points else ""))
    return parts, points, has_contact


def _frame(parts: list[tuple[Part, object]]):
    """(X_BO, shape, size, parts in O): one primitive's own frame, or a compound's bounding
    box (body axes) with its parts."""
    from pydrake.math import RigidTransform

    from perception.compound_primitive import CompoundPrimitive
    from perception.labeler import Primitive

    if len(parts) == 1:
        part, X_BP = parts[0]
        return X_BP, part.shape, part.size, ()
    corners = CompoundPrimitive([(Primitive(p.shape, p.size), X.GetAsMatrix4())
                                 for p, X in parts]).corners()
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    X_BO = RigidTransform(0.5 * (lo + hi))
    X_OB = X_BO.inverse()
    inside = tuple(Part(p.shape, p.size, _matrix(X_OB @ X)) for p, X in parts)
    return X_BO, "box", tuple(float(v) for v in hi - lo), inside


def _visual(plant, inspector, body, where: str) -> tuple[str, str]:
    """(visual mesh file, texture file) of the body's perception geometry ("" for none)."""
    from pydrake.geometry import Mesh, Role

    frame = plant.GetBodyFrameIdOrThrow(body.index())
    seen = inspector.GetGeometries(frame, Role.kPerception)
    if not seen:
        raise InputError(f"{where}: no visual geometry on body {body.name()!r}: the camera "
                         "would not see it")
    for gid in seen:
        shape = inspector.GetShape(gid)
        if isinstance(shape, Mesh):
            mesh = Path(shape.source().path())
            if not mesh.is_file():
                raise InputError(f"{where}: visual mesh not found: {mesh}")
            if mesh.suffix.lower() == ".obj" and not re.search(
                    r"^vn\s", mesh.read_text(errors="replace"), re.MULTILINE):
                raise InputError(f"{where}: visual mesh {mesh} has no normals (vn lines); "
                                 "Drake's renderer needs them")
            texture = _texture_of(mesh)
            if texture:
                _check_texture(texture, where)
            return str(mesh), texture
    return "", ""


def read_model(model: str, packages: tuple[tuple[str, str], ...] = (),
               where: str = "") -> ObjectInfo:
    """The catalog entry of the model at ``model`` (package URL or file path), parsed with
    ``packages`` registered; errors name ``where`` (the object set file) and the model."""
    from pydrake.geometry import SceneGraph
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    where = f"{where}: {model}" if where else model
    plant, scene_graph = MultibodyPlant(0.0), SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    _add_packages(parser.package_map(), packages)
    path = _check_source(model, parser.package_map(), where)
    try:
        instances = _parse(parser, model)
    except RuntimeError as err:
        raise InputError(f"{where}: Drake cannot parse it: {' '.join(str(err).split())[:300]}"
                         ) from err
    if len(instances) != 1:
        raise InputError(f"{where}: {len(instances)} models in the file; an object file "
                         "holds one")
    (instance,) = instances
    bodies = [plant.get_body(i) for i in plant.GetBodyIndices(instance)]
    if len(bodies) != 1:
        raise InputError(f"{where}: {len(bodies)} bodies; an object is one rigid body")
    (body,) = bodies
    inspector = scene_graph.model_inspector()
    parts, points, has_contact = _parts(plant, inspector, body, where)
    X_BO, shape, size, inside = _frame(parts)
    mass = float(body.default_mass())
    if not np.isfinite(mass) or mass <= 0.0:
        raise InputError(f"{where}: body {body.name()!r} has no mass (give <inertial>)")
    inertia = body.default_rotational_inertia()
    visual, texture = _visual(plant, inspector, body, where)
    name = plant.GetModelInstanceName(instance)
    notes = (f"{points} point-contact spheres ignored",) if points else ()
    return ObjectInfo(
        name=name, shape=shape, size=tuple(float(s) for s in size), mass=mass,
        category=shape if not inside else "compound", family=name, model=model,
        body=body.name(), X_BO=None if _is_identity(X_BO) else _matrix(X_BO), parts=inside,
        packages=tuple(packages), inertia=tuple(float(v) for v in (
            *inertia.get_moments(), *inertia.get_products())),
        visual=visual, texture=texture, contact_defaults=not has_contact,
        own_friction=bool(FRICTION_TAGS.search(path.read_text(errors="replace"))), notes=notes)


def is_point_contact(shape) -> bool:
    """Whether a collision ``shape`` is a point-contact sphere (radius below
    ``POINT_CONTACT_RADIUS``: a model's contact point, not its shape)."""
    from pydrake.geometry import Sphere

    return isinstance(shape, Sphere) and shape.radius() < POINT_CONTACT_RADIUS


def exclude_point_contacts_from(scene_graph, plant, bodies, hand) -> int:
    """Filter out the collisions between the point-contact spheres of ``bodies`` (the
    objects) and every collision geometry of the model instance ``hand``; returns how many
    spheres. Such a sphere (Drake's YCB models put 1e-7 m ones on their corners) makes no
    force against a compliant pad, so a corner pressed into a pad passes through it and
    catches on the finger behind it: the open hand keeps the object. Its box still meets the
    fingers, and the spheres still meet the table and the other objects."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    inspector = scene_graph.model_inspector()
    points = [gid for body in bodies for gid in plant.GetCollisionGeometriesForBody(body)
              if is_point_contact(inspector.GetShape(gid))]
    fingers = [gid for i in plant.GetBodyIndices(hand)
               for gid in plant.GetCollisionGeometriesForBody(plant.get_body(i))]
    if points and fingers:
        scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(
            GeometrySet(points), GeometrySet(fingers)))
    return len(points)


def station_contact(shape, friction=None):
    """The station's default ``ProximityProperties`` for a collision ``shape``: friction
    (``friction``, a ``CoulombFriction``, when the model gives its own), dissipation and
    stiffness; compliant hydroelastic unless it is a point-contact sphere."""
    from pydrake.geometry import (
        AddCompliantHydroelasticProperties,
        AddContactMaterial,
        ProximityProperties,
    )
    from pydrake.multibody.plant import CoulombFriction

    c = STATION_CONTACT
    props = ProximityProperties()
    AddContactMaterial(c["dissipation"], c["stiffness"],
                       friction or CoulombFriction(c["mu_static"], c["mu_dynamic"]), props)
    if is_point_contact(shape):
        return props
    radius = getattr(shape, "radius", lambda: 0.02)()
    AddCompliantHydroelasticProperties(min(0.02, max(0.004, radius)),
                                       c["hydroelastic_modulus"], props)
    return props


def add_object(parser, info: ObjectInfo):
    """Add ``info``'s model to ``parser``'s plant (its packages registered); returns its
    body. A model without contact properties gets ``station_contact`` on every collision
    geometry (keeping the friction it gives, if any)."""
    from pydrake.geometry import RoleAssign

    _add_packages(parser.package_map(), info.packages)
    (instance,) = _parse(parser, info.model_url)
    plant = parser.plant()
    body = plant.GetBodyByName(info.body, instance)
    if info.contact_defaults:
        scene_graph = parser.scene_graph()
        inspector = scene_graph.model_inspector()
        for gid in plant.GetCollisionGeometriesForBody(body):
            friction = (inspector.GetProximityProperties(gid).GetProperty(
                "material", "coulomb_friction") if info.own_friction else None)
            scene_graph.AssignRole(plant.get_source_id(), gid, station_contact(
                inspector.GetShape(gid), friction), RoleAssign.kReplace)
    return body
