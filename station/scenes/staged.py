"""Hand-placed scenes for tests and figures (not generated, not settled): each returns a
``SceneSpec`` whose objects rest where they are put."""

from __future__ import annotations

import math

from pydrake.math import RigidTransform, RollPitchYaw

from station.scenes.geometry import resting
from station.sim.catalog import get_object
from station.sim.scene_spec import PlacedObject, SceneSpec

JELLO_ON_BOOK_YAW = 0.3  # rad: the book's and the jello box's heading


def jello_on_book(*others: PlacedObject) -> SceneSpec:
    """A jello box stood on a long side (a face no template view holds) lying on a book at
    the workspace centre, plus ``others``; the book is the target."""
    book = resting(get_object("book"), (0.6, 0.0), JELLO_ON_BOOK_YAW)
    jello = get_object("jello_box")
    z = 2 * book.position[2] + 0.5 * jello.extents()[1] + 1e-3
    on = PlacedObject.from_pose(jello.name, RigidTransform(
        RollPitchYaw(math.pi / 2, 0, JELLO_ON_BOOK_YAW), [0.6, 0.0, z]))
    return SceneSpec(0, "book", [book, on, *others])
