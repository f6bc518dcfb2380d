"""Readers and checks of user files: images, depth, intrinsics, grasp rectangles, npz archives.

Every problem with a file the user gave raises ``InputError`` naming the file (and, where a flag
could fix it, the flag); the CLI turns that into exit status 2 without a traceback.
"""

from __future__ import annotations

import json
import math
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from core.errors import InputError
from perception.cornell import read_rectangles
from perception.grasp import Grasp

# Errors a corrupt .npy / .npz raises in numpy's readers (truncated, CRC, pickled objects).
ARCHIVE_ERRORS = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
PLAUSIBLE_DEPTH_M = (0.05, 10.0)  # median scene depth of a tabletop RGB-D camera
GRASP_MARGIN = 0.5  # corners may stick out of the image by this fraction of its size


def read_image(path: str | Path) -> np.ndarray:
    """An RGB (or grey) uint8 image from disk; InputError when missing or unreadable."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"image file not found: {p}")
    try:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    except cv2.error as err:  # e.g. beyond OpenCV's pixel limit
        raise InputError(f"cannot decode image {p}: {err.msg}") from err
    if img is None or img.size == 0:
        raise InputError(f"corrupt or unsupported image file: {p}")
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
        img = cv2.cvtColor(img, code)
    return img


def check_depth_scale(scale: float, flag: str = "--depth-scale") -> float:
    """``scale`` (metres per depth unit) as a float; InputError naming ``flag`` unless it is
    finite and positive."""
    scale = float(scale)
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(f"{flag} must be a positive number of metres per depth unit, "
                         f"got {scale:g}")
    return scale


def _load_depth_array(p: Path) -> np.ndarray | None:
    if p.suffix.lower() != ".npy":
        return cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    try:
        return np.asarray(np.load(p, allow_pickle=False), dtype=np.float32)
    except (*ARCHIVE_ERRORS, TypeError) as err:
        raise InputError(f"corrupt or non-numeric depth file {p}: {err}") from err


def read_depth(path: str | Path, scale: float = 1.0, check_range: bool = False) -> np.ndarray:
    """A depth image in metres (raw values x ``scale``; 0 becomes NaN); InputError when
    missing, not single-channel, or without any valid pixel. ``check_range``: also refuse a
    median depth outside ``PLAUSIBLE_DEPTH_M`` (a millimetre PNG read without
    ``--depth-scale 0.001``)."""
    p = Path(path)
    scale = check_depth_scale(scale)
    if not p.is_file():
        raise InputError(f"depth file not found: {p}")
    d = _load_depth_array(p)
    if d is None or d.ndim != 2:
        raise InputError(f"corrupt depth image (need one channel): {p}")
    d = d.astype(np.float32) * np.float32(scale)
    d[~(d > 0) | ~np.isfinite(d)] = np.nan
    if not np.isfinite(d).any():
        raise InputError(f"depth image has no valid pixel (all NaN/0): {p}")
    median = float(np.nanmedian(d))
    lo, hi = PLAUSIBLE_DEPTH_M
    if check_range and not lo <= median <= hi:
        raise InputError(f"depth {p}: median depth {median:.4g} m with --depth-scale {scale:g} "
                         f"is outside {lo:g}-{hi:g} m; pass the right --depth-scale "
                         "(0.001 for millimetre PNGs)")
    return d


def validate_intrinsics(K: np.ndarray, where: str) -> np.ndarray:
    """``K`` as a 3x3 float pinhole matrix; InputError naming ``where`` unless it is finite
    with fx, fy > 0 and last row (0, 0, 1)."""
    K = np.asarray(K, dtype=float).reshape(3, 3)
    if not np.all(np.isfinite(K)):
        raise InputError(f"{where}: intrinsics must be finite numbers, got {K.tolist()}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(f"{where}: focal lengths fx, fy must be > 0, got fx={K[0, 0]:g} "
                         f"fy={K[1, 1]:g}")
    if not np.allclose(K[2], (0.0, 0.0, 1.0)) or K[1, 0] != 0:
        raise InputError(f"{where}: not a pinhole matrix (rows [fx s cx], [0 fy cy], [0 0 1])")
    return K


def _has_bool(value: object) -> bool:
    if isinstance(value, list):
        return any(_has_bool(v) for v in value)
    return isinstance(value, bool)


def read_intrinsics(path: str | Path, image_shape: Sequence[int] | None = None) -> np.ndarray:
    """3x3 K from JSON: ``{"K": [[..],[..],[..]]}`` or ``{"fx", "fy", "cx", "cy"}``; with
    ``image_shape`` the principal point must lie in the image. ``true``/``false`` are not
    numbers here (JSON's booleans would read as 1 and 0)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
        if isinstance(data, dict):
            bad = [k for k in ("K", "fx", "fy", "cx", "cy") if _has_bool(data.get(k))]
            if bad:
                raise InputError(f"intrinsics file {p}: {', '.join(bad)} must be numbers, "
                                 f"got {', '.join(repr(data[k]) for k in bad)}")
        if "K" in data:
            K = np.asarray(data["K"], dtype=float).reshape(3, 3)
        else:
            K = np.array([[data["fx"], 0, data["cx"]], [0, data["fy"], data["cy"]], [0, 0, 1]],
                         dtype=float)
    except FileNotFoundError as err:
        raise InputError(f"intrinsics file not found: {p}") from err
    except InputError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise InputError(f"bad intrinsics file {p}: need K (3x3) or fx, fy, cx, cy") from err
    K = validate_intrinsics(K, f"intrinsics file {p}")
    if image_shape is not None:
        h, w = int(image_shape[0]), int(image_shape[1])
        if not (0 <= K[0, 2] <= w and 0 <= K[1, 2] <= h):
            raise InputError(f"intrinsics file {p}: principal point (cx={K[0, 2]:g}, "
                             f"cy={K[1, 2]:g}) lies outside the {w}x{h} image")
    return K


def validate_grasps(grasps: Sequence[Grasp], image_shape: Sequence[int], where: str) -> None:
    """InputError naming ``where`` and the grasp's rank unless every grasp is finite, has a
    positive size (>= 1 px) and lies in the image (corners may stick out by
    ``GRASP_MARGIN`` of the image size)."""
    h, w = int(image_shape[0]), int(image_shape[1])
    mx, my = GRASP_MARGIN * w, GRASP_MARGIN * h
    for i, g in enumerate(grasps, start=1):
        values = (g.x, g.y, g.w, g.h, g.theta, g.score)
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{where}: grasp {i} has non-finite values {values}")
        if g.w < 1.0 or g.h < 1.0:
            raise InputError(f"{where}: grasp {i} has no size (w={g.w:.3g}, h={g.h:.3g} px)")
        c = g.corners()
        if (c[:, 0].min() < -mx or c[:, 0].max() > w + mx or c[:, 1].min() < -my
                or c[:, 1].max() > h + my):
            raise InputError(f"{where}: grasp {i} at ({g.x:.1f}, {g.y:.1f}) lies outside the "
                             f"{w}x{h} image")


def read_user_grasps(path: str | Path, image_shape: Sequence[int] | None = None) -> list[Grasp]:
    """Cornell-format rectangles ranked in file order: score 1 for the first, falling by
    1/n per rank (so the first is best); checked against ``image_shape`` when given."""
    grasps = read_rectangles(Path(path))
    if not grasps:
        raise InputError(f"no valid grasp rectangle in {path}")
    if image_shape is not None:
        validate_grasps(grasps, image_shape, f"grasp file {path}")
    n = len(grasps)
    return [g.with_score((n - i) / n) for i, g in enumerate(grasps)]
