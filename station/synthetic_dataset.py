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
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from tqdm import tqdm

from perception.cornell import MAPPING_FILE, CornellSample, write_mapping, write_sample
from perception.errors import InputError
from perception.labeler import AntipodalLabeler, Primitive
from station.catalog import ObjectInfo, get_object, load_catalog
from station.scenario import Scenario, load_scenario
from station.single_object import SingleObjectRenderer

MAX_EMPTY_DRAWS = 50  # consecutive poses without a positive before giving up on an object
POSITIVES_PER_IMAGE = 20  # dense labels: fewer graspable spots are trained as background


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


def generate_dataset(out_dir: str | Path, n_images: int, seed: int,
                     objects: list[str] | None = None, scenario: Scenario | None = None,
                     progress: bool = True, start_id: int = 0) -> dict[int, str]:
    """Render ``n_images`` labelled images to ``out_dir``; returns the image->object map."""
    if n_images <= 0:
        raise InputError(f"--images must be positive, got {n_images}")
    scenario = scenario or load_scenario()
    names = objects or sorted(load_catalog())
    infos = [get_object(n) for n in names]
    rng = np.random.default_rng(seed)
    labeler = AntipodalLabeler()
    center = np.asarray(scenario.scene.workspace_center, dtype=float)
    renderer = SingleObjectRenderer(scenario)
    misses: dict[str, int] = {}
    mapping: dict[int, str] = {}
    out = Path(out_dir)
    bar = tqdm(total=n_images, desc="rendering", unit="img", disable=not progress)
    image_id = start_id
    while len(mapping) < n_images:
        info = infos[len(mapping) % len(infos)]
        X_WO = _random_pose(info, rng, center)
        X_WC = _camera_pose(scenario, rng)
        frame, object_label = renderer.render(info.name, X_WO, X_WC)
        positives, negatives = labeler.label(Primitive(info.shape, info.size), X_WO.GetAsMatrix4(),
                                             frame.K, X_WC.GetAsMatrix4(),
                                             n_samples=600, n_positive=POSITIVES_PER_IMAGE,
                                             seed=int(rng.integers(2**31)))
        if not positives:  # pose/camera left nothing graspable in view: draw again
            misses[info.name] = misses.get(info.name, 0) + 1
            if misses[info.name] > MAX_EMPTY_DRAWS:
                raise RuntimeError(f"the labeler found no graspable rectangle on {info.name} "
                                   f"in {MAX_EMPTY_DRAWS} random poses")
            continue
        misses[info.name] = 0
        rgb = _photometric_jitter(frame.color, frame.label, object_label, rng)
        depth = np.where(np.isfinite(frame.depth), frame.depth, 0.0).astype(np.float32)
        write_sample(out, CornellSample(image_id, rgb, depth, positives, negatives, info.name))
        mapping[image_id] = info.name
        image_id += 1
        bar.update(1)
    bar.close()
    write_mapping(out / MAPPING_FILE, mapping)
    return mapping
