"""Cornell grasp dataset layout: reader, writer, image->object mapping and the IW/OW splits.

Layout (flat or in sub-folders such as Cornell's ``01/ .. 10/``), one sample per ``pcdXXXX``:
  * ``pcdXXXXr.png``     RGB image;
  * ``pcdXXXXcpos.txt``  positive rectangles, ``pcdXXXXcneg.txt`` negative ones: 4 lines of
    ``x y`` per rectangle (CRLF and trailing spaces tolerated; groups with NaN are skipped);
  * depth: ``pcdXXXXd.tiff`` (float32 metres) when present, else the point cloud ``pcdXXXX.txt``
    (PCD header + ``x y z rgb index`` rows, index = row * width + col, millimetres); like
    GG-CNN the depth of a pixel is the point's distance from the camera, in metres;
  * ``z.txt`` (optional, at the root): ``image_id object_id [anything ...]`` lines, Cornell's
    image -> object mapping; required only for the object-wise split.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from core.atomic_io import atomic_write_text, write_image
from core.errors import InputError
from perception.grasp import Grasp

MAPPING_FILE = "z.txt"
_RGB_RE = re.compile(r"^pcd(\d+)r\.png$")
_SAMPLE_FILE_RE = re.compile(r"pcd(\d+)(r\.png|d\.tiff|cpos\.txt|cneg\.txt|\.txt)")


def _hidden(path: Path, root: Path) -> bool:
    return any(part.startswith(".") for part in path.relative_to(root).parts[:-1])


def dataset_files(root: Path | str) -> list[Path]:
    """The files of the Cornell-layout dataset in ``root``: every ``pcdXXXX*`` sample file
    (in any non-hidden sub-folder) and the root's ``z.txt``; nothing else."""
    root = Path(root)
    if not root.is_dir():
        return []
    files = [p for p in root.rglob("pcd*") if p.is_file() and _SAMPLE_FILE_RE.fullmatch(p.name)
             and not _hidden(p, root)]
    return sorted(files) + ([root / MAPPING_FILE] if (root / MAPPING_FILE).is_file() else [])


def next_image_id(root: Path | str) -> int:
    """One past the largest image id among ``root``'s dataset files (0 when it has none)."""
    ids = [int(m.group(1)) for p in dataset_files(root) if (m := _SAMPLE_FILE_RE.fullmatch(p.name))]
    return max(ids) + 1 if ids else 0


@dataclass
class CornellSample:
    """One image of a Cornell-layout dataset (depth in metres, NaN/0 where unknown)."""

    image_id: int
    rgb: np.ndarray
    depth: np.ndarray | None
    positives: list[Grasp]
    negatives: list[Grasp] = field(default_factory=list)
    object_id: str | None = None


def sample_stem(image_id: int) -> str:
    """``pcd0100``-style file stem for an image id."""
    return f"pcd{image_id:04d}"


def read_rectangles(path: Path) -> list[Grasp]:
    """Read a cpos/cneg file; rectangles with NaN coordinates are skipped."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii", errors="strict")
    except FileNotFoundError as err:
        raise InputError(f"missing rectangle file {path}") from err
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read rectangle file {path}: {err}") from err
    points = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        try:
            if len(parts) != 2:
                raise ValueError
            points.append((float(parts[0]), float(parts[1])))
        except ValueError as err:
            raise InputError(f"{path}:{lineno}: expected 'x y', got {line.strip()!r}") from err
    if len(points) % 4:
        raise InputError(f"{path}: {len(points)} points is not a whole number of rectangles")
    grasps = []
    with np.errstate(over="ignore"):  # absurd corners overflow to inf; callers check sizes
        for i in range(0, len(points), 4):
            group = np.array(points[i:i + 4])
            if np.all(np.isfinite(group)):
                grasps.append(Grasp.from_corners(group))
    return grasps


def write_rectangles(path: Path, grasps: Iterable[Grasp]) -> None:
    """Write rectangles as Cornell does: 4 ``x y`` corner lines each (p0->p1 = closing axis)."""
    lines = [f"{x:.3f} {y:.3f}" for g in grasps for x, y in g.corners()]
    atomic_write_text(path, "".join(line + "\n" for line in lines), encoding="ascii")


def depth_from_pointcloud(path: Path, shape: tuple[int, int] = (480, 640)) -> np.ndarray:
    """Depth image (metres, NaN where no point) from a Cornell PCD text file."""
    depth = np.full(shape, np.nan, dtype=np.float32)
    try:
        with open(path, encoding="ascii", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as err:
        raise InputError(f"cannot read point cloud {path}: {err}") from err
    rows = []
    for line in lines:
        parts = line.split()
        if len(parts) != 5 or not (parts[0][0].isdigit() or parts[0][0] in "-+."):
            continue  # header line (VERSION, FIELDS, ..., DATA ascii)
        try:
            rows.append([float(p) for p in parts])
        except ValueError as err:
            raise InputError(f"{path}: corrupt point row {line!r}") from err
    if not rows:
        raise InputError(f"{path}: no 'x y z rgb index' rows")
    data = np.asarray(rows)
    idx = data[:, 4].astype(np.int64)
    ok = (idx >= 0) & (idx < shape[0] * shape[1])
    dist = np.linalg.norm(data[ok, :3], axis=1) / 1000.0
    depth.reshape(-1)[idx[ok]] = dist
    return depth


def _read_depth(stem_path: Path, shape: tuple[int, int]) -> np.ndarray | None:
    tiff = stem_path.with_name(stem_path.name + "d.tiff")
    if tiff.exists():
        depth = cv2.imread(str(tiff), cv2.IMREAD_UNCHANGED)
        if depth is None or depth.ndim != 2:
            raise InputError(f"corrupt depth image {tiff}")
        return depth.astype(np.float32)
    pcd = stem_path.with_name(stem_path.name + ".txt")
    if pcd.exists():
        return depth_from_pointcloud(pcd, shape)
    return None


def read_mapping(path: Path) -> dict[int, str]:
    """Parse a ``z.txt``-style mapping: ``image_id object_id ...`` per line."""
    mapping: dict[int, str] = {}
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise InputError(f"cannot read image->object mapping {path}: {err}") from err
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        digits = re.sub(r"\D", "", parts[0])
        if len(parts) < 2 or not digits:
            raise InputError(f"{path}:{lineno}: expected 'image_id object_id ...'")
        mapping[int(digits)] = parts[1]
    return mapping


def write_mapping(path: Path, mapping: dict[int, str]) -> None:
    """Write a ``z.txt``-style mapping file (one ``image_id object_id`` line per image)."""
    lines = [f"{image_id:04d} {obj}\n" for image_id, obj in sorted(mapping.items())]
    atomic_write_text(path, "".join(lines))


class CornellDataset:
    """Lazy index of a Cornell-layout folder; samples are read on access."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError(f"dataset folder {self.root} does not exist")
        self._stems: dict[int, Path] = {}
        for png in sorted(self.root.rglob("pcd*r.png")):
            m = _RGB_RE.match(png.name)
            if m and not _hidden(png, self.root):  # skip staging folders of a writer
                self._stems[int(m.group(1))] = png.with_name(f"pcd{m.group(1)}")
        if not self._stems:
            raise InputError(f"no pcdXXXXr.png images under {self.root}")
        mapping_path = self.root / MAPPING_FILE
        self.objects = read_mapping(mapping_path) if mapping_path.exists() else {}

    @property
    def ids(self) -> list[int]:
        return sorted(self._stems)

    def __len__(self) -> int:
        return len(self._stems)

    def object_of(self, image_id: int) -> str:
        if image_id not in self.objects:
            path = self.root / MAPPING_FILE
            if not path.is_file():
                raise InputError(f"{self.root} has no {MAPPING_FILE} (image -> object "
                                 f"mapping): selecting by object (@objects=, @except=, "
                                 f"--split object) needs one, e.g. {path}")
            raise InputError(f"image {image_id} has no object id in {path}")
        return self.objects[image_id]

    def has_depth(self, image_id: int) -> bool:
        """Whether image ``image_id`` has a depth file (TIFF or point cloud)."""
        stem = self._stems[image_id]
        return any(stem.with_name(stem.name + end).exists() for end in ("d.tiff", ".txt"))

    def load(self, image_id: int) -> CornellSample:
        """Read one sample (RGB, depth or None, positives, negatives)."""
        if image_id not in self._stems:
            raise InputError(f"no image {image_id} in {self.root}")
        stem = self._stems[image_id]
        png = stem.with_name(stem.name + "r.png")
        bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError(f"corrupt or unreadable image {png}")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        depth = _read_depth(stem, rgb.shape[:2])
        if depth is not None and depth.shape != rgb.shape[:2]:
            raise InputError(f"depth of {png} has shape {depth.shape}, image {rgb.shape[:2]}")
        pos = read_rectangles(stem.with_name(stem.name + "cpos.txt"))
        neg_path = stem.with_name(stem.name + "cneg.txt")
        neg = read_rectangles(neg_path) if neg_path.exists() else []
        return CornellSample(image_id, rgb, depth, pos, neg, self.objects.get(image_id))


def write_sample(root: Path | str, sample: CornellSample) -> Path:
    """Write one sample in Cornell layout (png, cpos, cneg, float32 depth TIFF); returns stem."""
    stem = Path(root) / sample_stem(sample.image_id)
    write_image(stem.with_name(stem.name + "r.png"),
                cv2.cvtColor(np.ascontiguousarray(sample.rgb), cv2.COLOR_RGB2BGR))
    if sample.depth is not None:
        write_image(stem.with_name(stem.name + "d.tiff"),
                    np.ascontiguousarray(sample.depth, dtype=np.float32))
    write_rectangles(stem.with_name(stem.name + "cpos.txt"), sample.positives)
    write_rectangles(stem.with_name(stem.name + "cneg.txt"), sample.negatives)
    return stem


def _folds(items: Sequence, n_folds: int, seed: int) -> list[list]:
    order = np.random.default_rng(seed).permutation(len(items))
    return [[items[i] for i in chunk] for chunk in np.array_split(order, n_folds)]


def split(dataset: CornellDataset, mode: str, fold: int, n_folds: int = 5,
          seed: int = 0) -> tuple[list[int], list[int]]:
    """(train ids, test ids) for fold ``fold`` of ``n_folds``-fold cross-validation.

    ``mode="image"``: images are shuffled (seeded) and cut into folds; ``mode="object"``:
    object ids are shuffled and cut, so no object of the test fold is seen in training.
    """
    if n_folds < 2:
        raise InputError(f"{n_folds} folds: cross-validation needs at least 2 (one tests, the "
                         "others train)")
    if not 0 <= fold < n_folds:
        raise InputError(f"fold {fold} out of range 0..{n_folds - 1}")
    ids = dataset.ids
    if mode == "image":
        test = set(_folds(ids, n_folds, seed)[fold])
    elif mode == "object":
        objects = sorted({dataset.object_of(i) for i in ids})
        if len(objects) < n_folds:
            raise InputError(f"{len(objects)} objects is too few for {n_folds} folds")
        held = set(_folds(objects, n_folds, seed)[fold])
        test = {i for i in ids if dataset.object_of(i) in held}
    else:
        raise InputError(f"unknown split {mode!r} (image|object)")
    return [i for i in ids if i not in test], sorted(test)


def rectangle_groups(path: Path) -> tuple[int, int]:
    """(4-line groups, groups with NaN) in a rectangle file: for checks and reports."""
    values = [line.split() for line in Path(path).read_text().splitlines() if line.split()]
    groups = [values[i:i + 4] for i in range(0, len(values), 4)]
    nan = sum(any(math.isnan(float(v)) for pt in g for v in pt) for g in groups)
    return len(groups), nan
