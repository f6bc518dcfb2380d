"""Drake-rendered Cornell-format grasp dataset with analytic antipodal labels.

Each image shows one bundled object alone on the table in a random resting pose, seen by the
station camera with jittered height, tilt and position; photometric jitter (exposure, white
balance, noise) varies the lighting and the table's colour is shifted through the label
mask. Positive/negative rectangles come from ``perception.labeler.AntipodalLabeler`` on the
object's known primitive and pose. Files: Cornell's ``pcdXXXXr.png``, ``pcdXXXXd.tiff``
(metres), ``pcdXXXXcpos.txt``, ``pcdXXXXcneg.txt`` and a ``z.txt`` image->object mapping.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from tqdm import tqdm

from perception.atomic_io import output_folder
from perception.cornell import (
    MAPPING_FILE,
    CornellSample,
    dataset_files,
    next_image_id,
    read_mapping,
    write_mapping,
    write_sample,
)
from perception.errors import InputError
from perception.labeler import AntipodalLabeler, Primitive
from station.catalog import ObjectInfo, get_object, load_catalog
from station.domain_randomization import look_at_camera, randomize_frame
from station.scenario import Scenario, load_scenario
from station.single_object import SingleObjectRenderer

MAX_EMPTY_DRAWS = 50  # consecutive poses without a positive before giving up on an object
POSITIVES_PER_IMAGE = 20  # dense labels: fewer graspable spots are trained as background
PLAIN_FRACTION = 0.2  # of randomized datasets: station-camera renders (the templates' look)
STAGING = ".synth-staging-"  # hidden: CornellDataset skips it


def resting_rotations(info: ObjectInfo) -> list[tuple[np.ndarray, float]]:
    """Stable resting rotations R_WO (at zero yaw) with sampling weights."""
    if info.shape == "cylinder":
        r, length = info.size
        side = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
        options = [(side, 0.6)]
        if length < 4.0 * r:
            options.append((np.eye(3), 0.4))
        return options
    ext = info.extents()
    order = np.argsort(ext)
    options = []
    for rank, weight in ((0, 0.6), (1, 0.3), (2, 0.1)):
        up = order[rank]
        rest = [i for i in order if i != up]
        height, base = ext[up], min(ext[rest[0]], ext[rest[1]])
        if rank > 0 and height > 1.6 * base:  # would topple
            continue
        R = np.zeros((3, 3))
        R[2, up], R[0, rest[1]], R[1, rest[0]] = 1.0, 1.0, 1.0
        if np.linalg.det(R) < 0:
            R[1, rest[0]] = -1.0
        options.append((R, weight))
    return options


def _random_pose(info: ObjectInfo, rng: np.random.Generator, center: np.ndarray) -> RigidTransform:
    options = resting_rotations(info)
    weights = np.array([w for _, w in options])
    R0 = options[int(rng.choice(len(options), p=weights / weights.sum()))][0]
    yaw = float(rng.uniform(-math.pi, math.pi))
    R = RotationMatrix(RollPitchYaw(0, 0, yaw)) @ RotationMatrix(R0)
    height = 0.5 * float(np.abs(R.matrix() @ info.extents())[2])
    xy = center + rng.uniform(-0.08, 0.08, size=2)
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
                     randomize: bool = False) -> dict[int, str]:
    """Render ``n_images`` labelled images to ``out_dir``; returns the image->object map of
    the whole dataset. ``randomize``: oblique look-at cameras and the domain randomization
    of ``station.domain_randomization`` instead of the station camera's jitter (for all but
    ``PLAIN_FRACTION`` of the images).
    ``mode``: see ``prepare_output``. Images are rendered into a staging
    folder inside ``out_dir`` and moved in at the end, so an interrupted run leaves the old
    dataset as it was. An append draws from the seed and its first id (new images)."""
    if n_images <= 0:
        raise InputError(f"--images must be positive, got {n_images}")
    out, start_id, kept = prepare_output(out_dir, mode)
    scenario = scenario or load_scenario()
    names = objects or sorted(load_catalog())
    infos = [get_object(n) for n in names]
    rng = np.random.default_rng(seed if start_id == 0 else [seed, start_id])
    labeler = AntipodalLabeler()
    center = np.asarray(scenario.scene.workspace_center, dtype=float)
    renderer = SingleObjectRenderer(scenario)
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING, dir=out))
    misses: dict[str, int] = {}
    mapping: dict[int, str] = {}
    bar = tqdm(total=n_images, desc="rendering", unit="img", disable=not progress)
    image_id = start_id
    try:
        while len(mapping) < n_images:
            info = infos[len(mapping) % len(infos)]
            X_WO = _random_pose(info, rng, center)
            plain = not randomize or rng.uniform() < PLAIN_FRACTION
            X_WC = _camera_pose(scenario, rng) if plain else \
                look_at_camera(X_WO.translation(), rng)
            frame, object_label = renderer.render(info.name, X_WO, X_WC)
            positives, negatives = labeler.label(
                Primitive(info.shape, info.size), X_WO.GetAsMatrix4(), frame.K,
                X_WC.GetAsMatrix4(), n_samples=600, n_positive=POSITIVES_PER_IMAGE,
                seed=int(rng.integers(2**31)))
            if not positives:  # pose/camera left nothing graspable in view: draw again
                misses[info.name] = misses.get(info.name, 0) + 1
                if misses[info.name] > MAX_EMPTY_DRAWS:
                    raise RuntimeError(f"the labeler found no graspable rectangle on "
                                       f"{info.name} in {MAX_EMPTY_DRAWS} random poses")
                continue
            misses[info.name] = 0
            if not plain:
                rgb, depth = randomize_frame(frame.color, frame.depth, frame.label,
                                             object_label, rng)
            else:
                rgb = _photometric_jitter(frame.color, frame.label, object_label, rng)
                depth = np.where(np.isfinite(frame.depth), frame.depth, 0.0).astype(np.float32)
            write_sample(staging, CornellSample(image_id, rgb, depth, positives, negatives,
                                                info.name))
            mapping[image_id] = info.name
            image_id += 1
            bar.update(1)
        bar.close()
        commit_staged(staging, out, {**kept, **mapping}, replace=mode == "overwrite")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return {**kept, **mapping}
