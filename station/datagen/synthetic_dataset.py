"""Drake-rendered Cornell-format grasp dataset with analytic antipodal labels.

Each image shows one bundled object alone on the table in a random resting pose, seen by the
station camera with jittered height, tilt and position; photometric jitter (exposure, white
balance, noise) varies the lighting and the table's colour is shifted through the label
mask. Positive/negative rectangles come from ``perception.labeler.AntipodalLabeler`` on the
object's known primitive and pose. Files: Cornell's ``pcdXXXXr.png``, ``pcdXXXXd.tiff``
(metres), ``pcdXXXXcpos.txt``, ``pcdXXXXcneg.txt`` and a ``z.txt`` image->object mapping.
A ``procedural`` fraction of the images shows instead a new procedural object
(``station.sim.procedural_objects``: mugs, L-shapes, tools, rings, shoes, plain primitives),
labelled on its compound geometry and named ``proc_<family>_<index>`` in ``z.txt``.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from tqdm import tqdm

from core.atomic_io import output_folder
from core.errors import InputError
from perception.compound_primitive import CompoundPrimitive
from perception.cornell import (
    MAPPING_FILE,
    CornellSample,
    dataset_files,
    next_image_id,
    read_mapping,
    write_mapping,
    write_sample,
)
from perception.labeler import AntipodalLabeler, Primitive
from station.datagen.domain_randomization import look_at_camera, randomize_frame
from station.sim.catalog import ObjectInfo, get_object, load_catalog
from station.sim.procedural_objects import FAMILIES, make_object, parse_object_name
from station.sim.procedural_render import ProceduralRenderer
from station.sim.resting import resting_rotations
from station.sim.scenario import Scenario, load_scenario
from station.sim.single_object import SingleObjectRenderer

MAX_EMPTY_DRAWS = 50  # consecutive poses without a positive before giving up on an object
POSITIVES_PER_IMAGE = 20  # dense labels: fewer graspable spots are trained as background
PLAIN_FRACTION = 0.2  # of randomized datasets: station-camera renders (the templates' look)
PROC_REDRAW = 5  # misses in a row after which a procedural image draws a new object
STAGING = ".synth-staging-"  # hidden: CornellDataset skips it


def _draw_rest(options, rng: np.random.Generator,
               center: np.ndarray) -> tuple[RotationMatrix, np.ndarray]:
    """(R_WO, xy) of a random resting pose: one of ``options`` (R, weight), a random yaw and
    a position near ``center``."""
    weights = np.array([w for _, w in options])
    R0 = options[int(rng.choice(len(options), p=weights / weights.sum()))][0]
    yaw = float(rng.uniform(-math.pi, math.pi))
    R = RotationMatrix(RollPitchYaw(0, 0, yaw)) @ RotationMatrix(R0)
    return R, center + rng.uniform(-0.08, 0.08, size=2)


def _random_pose(info: ObjectInfo, rng: np.random.Generator, center: np.ndarray) -> RigidTransform:
    R, xy = _draw_rest(resting_rotations(info), rng, center)
    height = 0.5 * float(np.abs(R.matrix() @ info.extents())[2])
    return RigidTransform(R, [xy[0], xy[1], height])


def _camera_pose(scenario: Scenario, rng: np.random.Generator) -> RigidTransform:
    """The station camera pose with height (0.65-0.95 m), tilt (<= 8 deg) and shift jitter."""
    X = scenario.camera.X_PB.GetDeterministicValue()
    tilt = RollPitchYaw(*np.radians(rng.uniform(-8, 8, size=2)), 0.0)
    spin = RollPitchYaw(0, 0, float(rng.uniform(-0.3, 0.3)))
    R = RotationMatrix(spin) @ X.rotation() @ RotationMatrix(tilt)
    p = X.translation() + [*rng.uniform(-0.03, 0.03, size=2), 0.0]
    p[2] = rng.uniform(0.65, 0.95)
    return RigidTransform(R, p)


def _photometric_jitter(rgb: np.ndarray, label: np.ndarray, object_label: int,
                        rng: np.random.Generator) -> np.ndarray:
    img = rgb.astype(np.float32)
    background = label != object_label
    img[background] *= rng.uniform(0.8, 1.2, size=3)  # table colour
    img *= rng.uniform(0.75, 1.25)  # exposure
    img = 255.0 * (np.clip(img, 0, 255) / 255.0) ** rng.uniform(0.8, 1.25)  # gamma
    img *= rng.uniform(0.92, 1.08, size=3)  # white balance
    img += rng.normal(0.0, rng.uniform(1.0, 4.0), size=img.shape)  # sensor noise
    return np.clip(img, 0, 255).astype(np.uint8)


@dataclass
class _Draw:
    """One drawn subject: its z.txt name, labeler shape, pose, camera aim and renderer."""

    name: str
    key: str  # what misses are counted by: catalog name or procedural family
    shape: Primitive | CompoundPrimitive
    X_WO: RigidTransform
    aim: np.ndarray
    render: Callable
    procedural: bool = False


class _Subjects:
    """What each image shows: the catalog objects in turn, or for an evenly spread
    ``procedural`` fraction of the images a new procedural object, the families in turn
    (one object per image; a pose without positives redraws the pose, every
    ``PROC_REDRAW``-th miss the object)."""

    def __init__(self, names: list[str], procedural: float, scenario: Scenario,
                 kept: dict[int, str]) -> None:
        self.infos = [get_object(n) for n in names]
        self.procedural, self.scenario = procedural, scenario
        self.center = np.asarray(scenario.scene.workspace_center, dtype=float)
        self.renderer = SingleObjectRenderer(scenario)
        self.n_catalog = self.n_procedural = 0
        self.proc_renderer = None
        self.obj = None  # the procedural object of the image being drawn
        self.next_index = _next_procedural_index(kept)

    def draw(self, image: int, rng: np.random.Generator) -> _Draw:
        """The subject of the ``image``-th image of this run, at a random resting pose."""
        if math.floor((image + 1) * self.procedural) > math.floor(image * self.procedural):
            return self._procedural(rng)
        info = self.infos[self.n_catalog % len(self.infos)]
        X_WO = _random_pose(info, rng, self.center)
        return _Draw(info.name, info.name, info.labeler_shape(), X_WO,
                     X_WO.translation(), lambda X_WC: self.renderer.render(info.name, X_WO, X_WC))

    def _procedural(self, rng: np.random.Generator) -> _Draw:
        if self.obj is None:
            family = FAMILIES[self.n_procedural % len(FAMILIES)]
            self.obj = make_object(family, np.random.default_rng(int(rng.integers(2**31))),
                                   self.next_index.get(family, 0))
        obj = self.obj
        self.proc_renderer = self.proc_renderer or ProceduralRenderer(self.scenario)
        R, xy = _draw_rest(obj.rests, rng, self.center)
        X_WO = RigidTransform(R, [xy[0], xy[1], obj.resting_height(R.matrix())])
        return _Draw(obj.name, obj.family, obj.compound(), X_WO, X_WO.multiply(obj.centre()),
                     lambda X_WC: self.proc_renderer.render(obj, X_WO, X_WC), procedural=True)

    def drop(self, name: str) -> bool:
        """Leave catalog object ``name`` out; whether any catalog object is left."""
        self.infos = [i for i in self.infos if i.name != name]
        return bool(self.infos)

    def missed(self, draw: _Draw, misses: int) -> None:
        """A draw without positives (``misses`` in a row for its key)."""
        if draw.procedural and misses % PROC_REDRAW == 0:
            self.obj = None

    def written(self, draw: _Draw) -> None:
        """The draw became an image."""
        if not draw.procedural:
            self.n_catalog += 1
            return
        self.n_procedural += 1
        self.next_index[draw.key] = self.next_index.get(draw.key, 0) + 1
        self.obj = None


def _next_procedural_index(kept: dict[int, str]) -> dict[str, int]:
    """Per family, one past the highest procedural object index among the names ``kept``."""
    nxt: dict[str, int] = {}
    for family, index in filter(None, map(parse_object_name, kept.values())):
        nxt[family] = max(nxt.get(family, 0), index + 1)
    return nxt


MODES = ("new", "overwrite", "append")


def prepare_output(out_dir: str | Path, mode: str = "new") -> tuple[Path, int, dict[int, str]]:
    """(folder, first image id, mapping kept) for writing a dataset into ``out_dir``.

    ``new`` refuses a non-empty folder; ``overwrite`` will replace the dataset there (only its
    ``pcdXXXX*`` files and ``z.txt``); ``append`` continues after its last image id."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}")
    out = output_folder(out_dir, "--out", create=False)
    entries = [e for e in out.iterdir() if not e.name.startswith(STAGING)] if out.is_dir() else []
    if mode == "new" and entries:
        count = f"{len(entries)} entr{'y' if len(entries) == 1 else 'ies'}"
        raise InputError(f"--out {out} is not empty ({count}): pass --overwrite to replace "
                         "the dataset there or --append to add images to it")
    if mode != "append":
        return out, 0, {}
    kept = read_mapping(out / MAPPING_FILE) if (out / MAPPING_FILE).is_file() else {}
    return out, next_image_id(out), kept


def commit_staged(staging: Path, out: Path, mapping: dict[int, str], replace: bool) -> None:
    """Move the staged samples into ``out`` (after removing the old dataset's files when
    ``replace``), then write ``z.txt``: until then ``out`` holds the old dataset unchanged."""
    if replace:
        for old in dataset_files(out):
            old.unlink()
    for new in sorted(staging.iterdir()):
        os.replace(new, out / new.name)
    write_mapping(out / MAPPING_FILE, mapping)
    staging.rmdir()


def generate_dataset(out_dir: str | Path, n_images: int, seed: int,
                     objects: list[str] | None = None, scenario: Scenario | None = None,
                     progress: bool = True, mode: str = "new",
                     randomize: bool = False, procedural: float = 0.0) -> dict[int, str]:
    """Render ``n_images`` labelled images to ``out_dir``; returns the image->object map of
    the whole dataset. ``randomize``: oblique look-at cameras and the domain randomization
    of ``station.datagen.domain_randomization`` instead of the station camera's jitter (for all but
    ``PLAIN_FRACTION`` of the images). ``procedural``: the fraction of the images (spread
    evenly) that shows a procedural object instead of a catalog object (0: none, and the
    images are those of the same seed without procedural objects).
    ``mode``: see ``prepare_output``. Images are rendered into a staging
    folder inside ``out_dir`` and moved in at the end, so an interrupted run leaves the old
    dataset as it was. An append draws from the seed and its first id (new images)."""
    if n_images <= 0:
        raise InputError(f"--images must be positive, got {n_images}")
    if not 0.0 <= procedural <= 1.0:
        raise InputError(f"--procedural must be a fraction in [0, 1], got {procedural}")
    out, start_id, kept = prepare_output(out_dir, mode)
    scenario = scenario or load_scenario()
    subjects = _Subjects(objects or sorted(load_catalog()), procedural, scenario, kept)
    rng = np.random.default_rng(seed if start_id == 0 else [seed, start_id])
    labeler = AntipodalLabeler()
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING, dir=out))
    misses: dict[str, int] = {}
    mapping: dict[int, str] = {}
    bar = tqdm(total=n_images, desc="rendering", unit="img", disable=not progress)
    image_id = start_id
    try:
        while len(mapping) < n_images:
            draw = subjects.draw(len(mapping), rng)
            plain = not randomize or rng.uniform() < PLAIN_FRACTION
            X_WC = _camera_pose(scenario, rng) if plain else look_at_camera(draw.aim, rng)
            frame, object_label = draw.render(X_WC)
            positives, negatives = labeler.label(
                draw.shape, draw.X_WO.GetAsMatrix4(), frame.K,
                X_WC.GetAsMatrix4(), n_samples=600, n_positive=POSITIVES_PER_IMAGE,
                seed=int(rng.integers(2**31)))
            if not positives:  # pose/camera left nothing graspable in view: draw again
                misses[draw.key] = misses.get(draw.key, 0) + 1
                if misses[draw.key] > MAX_EMPTY_DRAWS:
                    why = (f"the labeler found no graspable rectangle on {draw.key} in "
                           f"{MAX_EMPTY_DRAWS} random poses")
                    if draw.procedural:
                        raise RuntimeError(why)
                    if not subjects.drop(draw.name):  # an object no top-down grasp can hold
                        raise InputError(f"{why}; no other object is left to render")
                    logging.getLogger(__name__).warning("%s: left out of the dataset", why)
                    continue
                subjects.missed(draw, misses[draw.key])
                continue
            misses[draw.key] = 0
            if not plain:
                rgb, depth = randomize_frame(frame.color, frame.depth, frame.label,
                                             object_label, rng)
            else:
                rgb = _photometric_jitter(frame.color, frame.label, object_label, rng)
                depth = np.where(np.isfinite(frame.depth), frame.depth, 0.0).astype(np.float32)
            write_sample(staging, CornellSample(image_id, rgb, depth, positives, negatives,
                                                draw.name))
            mapping[image_id] = draw.name
            subjects.written(draw)
            image_id += 1
            bar.update(1)
        bar.close()
        commit_staged(staging, out, {**kept, **mapping}, replace=mode == "overwrite")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return {**kept, **mapping}
