"""Rendered, ground-truthed benchmark scenes with an on-disk cache.

A scene is ``generate_scene(scenario, seed, (v, v), target, family)`` (the scenario's
tolerance gives +-0.05 around the visible fraction ``v``), rendered once by the station camera.
Its colour (PNG), depth (float32 TIFF, metres), label (16-bit PNG) and a JSON record
(SceneSpec, K, X_WC, labels, the visible ground-truth grasps, the generation time) go under
``DIR/scenes/[<family>/]v<v>_s<seed>/`` (no family folder for ``lean``) so reruns skip
scene generation, rendering and labelling. The ground truth carries a key of the labeler and
ground-truth code; when that code changes it is recomputed from the cached label image.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from core.atomic_io import atomic_output, atomic_write_json, write_image
from perception.grasp import Grasp
from station.sim.scene_spec import SceneSpec

log = logging.getLogger(__name__)
CACHE_VERSION = 1
SEED_RETRY_STRIDE = 1000  # a seed whose scene cannot be generated retries as seed + 1000 k


@dataclass
class BenchScene:
    """One rendered scene with what the benchmark scores against."""

    spec: SceneSpec
    color: np.ndarray  # HxWx3 uint8 RGB
    depth: np.ndarray  # HxW float32 m
    label: np.ndarray  # HxW int32
    K: np.ndarray
    X_WC: np.ndarray  # 4x4
    target_label: int
    obstacle_labels: list[int]
    ground_truth: list[Grasp]
    generation_s: float | None = None  # wall time of generate_scene (None: not recorded)

    @property
    def target(self) -> str:
        return self.spec.target

    def target_pose(self) -> np.ndarray:
        """4x4 X_WO of the target in the settled scene."""
        return next(o for o in self.spec.objects if o.name == self.target).pose().GetAsMatrix4()


def ground_truth_key() -> str:
    """Hash of the code that defines the ground truth (``station.truth.ground_truth``'s import
    closure: the labeler, the catalog and all they import)."""
    from station.sim.code_version import code_hash

    return code_hash(["station.truth.ground_truth"])[:16]


def compute_ground_truth(spec: SceneSpec, label: np.ndarray, target_label: int,
                         obstacles: list[int], K: np.ndarray, X_WC: np.ndarray) -> list[Grasp]:
    """The target's visible analytic grasps in this scene (``visible_ground_truth``)."""
    from station.sim.catalog import get_object
    from station.truth.ground_truth import visible_ground_truth

    X_WO = next(o for o in spec.objects if o.name == spec.target).pose().GetAsMatrix4()
    return visible_ground_truth(get_object(spec.target), X_WO, label, target_label, obstacles,
                                K, X_WC, seed=spec.seed)


def set_root(root: Path, scenario) -> Path:
    """The cache root of ``scenario``'s object set: ``root`` for the bundled set, else its
    ``objects-<fingerprint>`` subfolder (sets never share cached scenes)."""
    from station.sim.object_sets import scenario_objects

    key = scenario_objects(scenario).key
    return Path(root) / f"objects-{key}" if key else Path(root)


def scene_dir(root: Path, level: float, seed: int, family: str = "lean") -> Path:
    """The cache folder of one scene (``lean`` scenes keep the original layout)."""
    base = Path(root) if family == "lean" else Path(root) / family
    return base / f"v{level:.2f}_s{seed:03d}"


def _grasp_rows(grasps: list[Grasp]) -> list[list[float]]:
    return [[g.x, g.y, g.w, g.h, g.theta, g.score] for g in grasps]


def save_scene(folder: Path, s: BenchScene) -> None:
    """Write one scene's images and record (atomically: the record is written last)."""
    import tifffile

    write_image(folder / "color.png", cv2.cvtColor(s.color, cv2.COLOR_RGB2BGR))
    with atomic_output(folder / "depth.tiff") as tmp:
        tifffile.imwrite(tmp, s.depth.astype(np.float32))
    write_image(folder / "label.png", np.clip(s.label, 0, 65535).astype(np.uint16))
    record = {"version": CACHE_VERSION, "spec": s.spec.to_dict(), "K": s.K.tolist(),
              "X_WC": np.asarray(s.X_WC).tolist(), "target_label": s.target_label,
              "obstacle_labels": s.obstacle_labels,
              "ground_truth": _grasp_rows(s.ground_truth), "gt_key": ground_truth_key(),
              "generation_s": s.generation_s}
    atomic_write_json(folder / "scene.json", record, indent=None)


def load_scene(folder: Path) -> BenchScene | None:
    """A cached scene, or None when absent, incomplete or of another cache version."""
    import tifffile

    try:
        record = json.loads((folder / "scene.json").read_text())
        if record.get("version") != CACHE_VERSION:
            return None
        color = cv2.imread(str(folder / "color.png"), cv2.IMREAD_COLOR)
        label = cv2.imread(str(folder / "label.png"), cv2.IMREAD_UNCHANGED)
        depth = tifffile.imread(folder / "depth.tiff")
    except (OSError, ValueError, KeyError):
        return None
    if color is None or label is None:
        return None
    scene = BenchScene(SceneSpec.from_dict(record["spec"]),
                       cv2.cvtColor(color, cv2.COLOR_BGR2RGB), depth.astype(np.float32),
                       label.astype(np.int32), np.asarray(record["K"], float),
                       np.asarray(record["X_WC"], float), int(record["target_label"]),
                       [int(v) for v in record["obstacle_labels"]],
                       [Grasp(*row) for row in record["ground_truth"]],
                       record.get("generation_s"))
    if record.get("gt_key") != ground_truth_key():  # the labeler changed: relabel
        scene.ground_truth = compute_ground_truth(scene.spec, scene.label, scene.target_label,
                                                  scene.obstacle_labels, scene.K, scene.X_WC)
        record.update(ground_truth=_grasp_rows(scene.ground_truth), gt_key=ground_truth_key())
        atomic_write_json(folder / "scene.json", record, indent=None)
    return scene


def render_scene(scenario, spec: SceneSpec) -> BenchScene:
    """Render a settled scene with the station camera and compute its visible ground truth."""
    from station.sim.builder import build_station
    from station.sim.camera_io import capture

    station = build_station(scenario, spec)
    frame = capture(station, station.diagram.CreateDefaultContext())
    target_label = station.object_label(spec.target)
    obstacles = station.obstacle_labels(spec.target)
    gt = compute_ground_truth(spec, frame.label, target_label, obstacles, frame.K, frame.X_WC)
    return BenchScene(spec, frame.color, frame.depth, frame.label, np.asarray(frame.K),
                      np.asarray(frame.X_WC), target_label, obstacles, gt)


FAILED = "failed.json"


def get_scene(scenario, root: Path, level: float, seed: int, target: str | None,
              retries: int = 3, family: str = "lean",
              generate: bool = True) -> BenchScene | None:
    """The cached scene for (level, seed), generating and caching it when missing; a seed
    that cannot be generated retries as ``seed + 1000 k``. None when all fail (remembered,
    with the reasons, in ``failed.json`` so reruns do not search again). ``generate=False``
    only reads the cache."""
    from station.scenes import generate_scene

    folder = scene_dir(set_root(root, scenario), level, seed, family)
    cached = load_scene(folder)
    if cached is not None or (folder / FAILED).is_file() or not generate:
        return cached
    reasons, start = [], time.perf_counter()
    for k in range(retries):
        try:
            spec = generate_scene(scenario, seed + SEED_RETRY_STRIDE * k, (level, level), target,
                                  family=family)
        except RuntimeError as err:
            log.warning("level %.2f seed %d: %s", level, seed + SEED_RETRY_STRIDE * k, err)
            reasons.append(str(err))
            continue
        elapsed = time.perf_counter() - start
        scene = render_scene(scenario, spec)
        scene.generation_s = elapsed
        save_scene(folder, scene)
        return scene
    atomic_write_json(folder / FAILED, {"version": CACHE_VERSION, "target": target,
                                        "retries": retries, "family": family,
                                        "generation_s": time.perf_counter() - start,
                                        "reasons": reasons}, indent=None)
    return None
