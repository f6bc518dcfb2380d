"""The template library on disk: one folder per object.

``LIB/<name>/template.json`` (versioned manifest: schema, name, file names, intrinsics K, grasps
with scores, feature count) next to ``image.png`` (RGB), optional ``depth.npy`` (float32
metres) and ``mask.png`` (object = 255), and ``features.npz`` (SIFT keypoints, descriptors and
grasps as arrays). SIFT runs once, in :meth:`TemplateLibrary.add_template`.

Version 2 adds optional extra *views* of the same object (e.g. a lying can rolled about its
axis): the manifest's ``views`` lists sub-folders (``views/<id>``) that each hold a complete
version-2 template folder without further views. ``TemplateLibrary.get(name)`` still returns
the primary view; its ``views`` field holds the others (``Template.all_views``: primary
first). Version-1 manifests (no ``views``) still load.

Features of other kinds (XFeat, ``perception.matching.xfeat``) are made on first use by
:meth:`Template.features_for` and cached beside SIFT's in ``features-<kind>.npz``, keyed by the
extractor's versioned ``feature_key`` and a digest of the image and mask; a cache whose key or
digest differs is recomputed. The manifest does not list them: a library without them is
complete, and ``add_template`` (which replaces the folder) drops stale ones.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from core.atomic_io import (
    STAGING_PREFIX,
    atomic_folder,
    atomic_output,
    atomic_write_json,
    output_folder,
)
from core.errors import InputError
from perception.features import Features, FeatureSource, extract
from perception.grasp import Grasp
from perception.readers import (  # noqa: F401  (re-exported: the template API reads these)
    ARCHIVE_ERRORS,
    read_depth,
    read_image,
    read_intrinsics,
    read_user_grasps,
    validate_grasps,
    validate_intrinsics,
)

SCHEMA = "occgrasp-template"
VERSION = 2
READABLE_VERSIONS = (1, 2)
MANIFEST = "template.json"
MIN_FEATURES = 20
_NAME_RE = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")
VIEWS_DIR = "views"
EXTRA_FEATURES = "features-{kind}.npz"  # cached features of a non-SIFT kind, in a view folder


@dataclass
class Template:
    """One object's template: RGB image, optional depth/mask/intrinsics, features, grasps."""

    name: str
    image: np.ndarray
    features: Features
    grasps: list[Grasp]
    depth: np.ndarray | None = None
    mask: np.ndarray | None = None
    K: np.ndarray | None = None
    grasp_source: str = "user"
    meta: dict = field(default_factory=dict)  # free-form (e.g. how a station render was made)
    views: list[Template] = field(default_factory=list)  # extra views (primary excluded)
    folder: Path | None = None  # where it was loaded from (None: in memory only)
    _extra: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def all_views(self) -> list[Template]:
        """The primary view first, then the extra views in manifest order."""
        return [self, *self.views]

    def features_for(self, source: FeatureSource) -> Features:
        """This view's features of ``source.feature_kind``: ``features`` for SIFT; any other
        kind is loaded from ``features-<kind>.npz`` when its key and image digest match, else
        computed once with ``source.extract_template(image, mask)`` and written there
        atomically (kept in memory only when the folder is read-only or unknown)."""
        kind = source.feature_kind
        if kind == self.features.kind:
            return self.features
        key = str(source.feature_key)
        cached = self._extra.get(kind)
        if cached is not None and cached[0] == key:
            return cached[1]
        digest = self._digest()
        path = None if self.folder is None else self.folder / EXTRA_FEATURES.format(kind=kind)
        feats = None if path is None else _read_extra(path, kind, key, digest)
        if feats is None:
            feats = source.extract_template(self.image, self.mask)
            if path is not None:
                _write_extra(path, feats, key, digest)
        self._extra[kind] = (key, feats)
        return feats

    def _digest(self) -> str:
        """sha256 of the image and mask (what extra features are computed from)."""
        h = hashlib.sha256()
        for arr in (self.image, self.mask):
            if arr is not None:
                a = np.ascontiguousarray(arr)
                h.update(f"{a.dtype}{a.shape}".encode())
                h.update(a.tobytes())
        return h.hexdigest()


def check_name(name: str, what: str = "template name") -> str:
    """``name`` when it is a safe folder name (letters, digits, ``_ . -``, not starting with
    a dot, no path separators or newlines); InputError otherwise."""
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise InputError(f"bad {what} {name!r} (letters, digits, _ . - only; not starting "
                         "with '.')")
    return name


def _grasp_array(grasps: Sequence[Grasp]) -> np.ndarray:
    return np.array([[g.x, g.y, g.w, g.h, g.theta, g.score] for g in grasps],
                    dtype=np.float64).reshape(-1, 6)


class TemplateLibrary:
    """A folder of templates, one sub-folder per object (loaded lazily, cached);
    ``create=True`` accepts a folder that does not exist yet."""

    def __init__(self, root: str | Path, create: bool = False) -> None:
        self.root = Path(root)
        if create:  # checked now, made by the first add (so bad input leaves no folder)
            output_folder(self.root, "template library", create=False)
        elif not self.root.is_dir():
            raise InputError(f"template library folder not found: {self.root}")
        self._cache: dict[str, Template] = {}

    @classmethod
    def load(cls, root: str | Path) -> TemplateLibrary:
        """Open an existing library and validate every template now (InputError when the
        folder is missing, empty or holds a broken template)."""
        lib = cls(root)
        if not lib.names():
            raise InputError(f"template library {lib.root} holds no template")
        lib.load_all()
        return lib

    def names(self) -> list[str]:
        """Object names with a manifest, sorted."""
        return sorted(p.parent.name for p in self.root.glob(f"*/{MANIFEST}")
                      if not p.parent.name.startswith(STAGING_PREFIX))

    def __contains__(self, name: str) -> bool:
        return bool(_NAME_RE.fullmatch(name)) and (self.root / name / MANIFEST).is_file()

    def __len__(self) -> int:
        return len(self.names())

    def get(self, name: str) -> Template:
        """The template ``name``; InputError naming the broken file when it is invalid."""
        if name not in self._cache:
            if name not in self:
                raise InputError(f"no template {name!r} in library {self.root} "
                                 f"(has: {', '.join(self.names()) or 'none'})")
            self._cache[name] = self._load(self.root / name)
        return self._cache[name]

    def load_all(self) -> list[Template]:
        """Every template (validating each)."""
        return [self.get(n) for n in self.names()]

    def add_template(self, name: str, image: np.ndarray, depth: np.ndarray | None = None,
                     mask: np.ndarray | None = None, K: np.ndarray | None = None,
                     grasps: Sequence[Grasp] = (), grasp_source: str = "user",
                     overwrite: bool = True, meta: dict | None = None,
                     depth_scale: float | None = None,
                     views: Mapping[str, Mapping] | None = None,
                     allow_no_grasps: bool = False) -> Template:
        """Compute SIFT once (inside ``mask`` when given) and write the template folder
        (replacing an existing template and its extra views when ``overwrite``).

        ``depth_scale`` (metres per unit) stores depth as a 16-bit PNG instead of ``.npy``;
        ``meta`` (JSON-able) is kept in the manifest; ``views`` maps extra view ids to the
        keyword arguments of :meth:`add_view` (image, depth, mask, ...). ``allow_no_grasps``
        lets the primary view (and each view whose keyword arguments say so) have no grasp:
        a pose of the object no grasp holds, recognised but never grasped.

        The folder is written to a staging folder inside the library, loaded back, and only
        then swapped in: on any error an existing template stays byte-identical. Raises
        InputError for a bad name, empty or bad grasps, mismatched shapes, bad intrinsics or
        a textureless image (fewer than ``MIN_FEATURES`` SIFT features: "no features").
        """
        check_name(name)
        for view_id in views or {}:
            check_name(view_id, "view id")
        if name in self and not overwrite:
            raise InputError(f"template {name!r} already exists in {self.root}")
        view_dirs = [f"{VIEWS_DIR}/{v}" for v in views or {}]
        with atomic_folder(self.root / name) as staging:
            self._write(staging, name, image, depth, mask, K, grasps, grasp_source, meta,
                        depth_scale, view_dirs, allow_no_grasps)
            for rel, kwargs in zip(view_dirs, (views or {}).values(), strict=True):
                self._write(staging / rel, name, **kwargs)
            self._load(staging)  # validate what was written before swapping it in
        self._cache.pop(name, None)
        return self.get(name)

    def add_view(self, name: str, view_id: str, image: np.ndarray,
                 depth: np.ndarray | None = None, mask: np.ndarray | None = None,
                 K: np.ndarray | None = None, grasps: Sequence[Grasp] = (),
                 grasp_source: str = "user", meta: dict | None = None,
                 depth_scale: float | None = None, allow_no_grasps: bool = False) -> Template:
        """Add (or replace, atomically) the extra view ``view_id`` of the existing template
        ``name`` (same checks as :meth:`add_template`); returns the primary template."""
        if name not in self:
            raise InputError(f"no template {name!r} in {self.root}: add it before its views")
        check_name(view_id, "view id")
        rel = f"{VIEWS_DIR}/{view_id}"
        with atomic_folder(self.root / name / rel) as staging:
            self._write(staging, name, image, depth, mask, K, grasps, grasp_source, meta,
                        depth_scale, allow_no_grasps=allow_no_grasps)
            self._load(staging, is_view=True)
        path = self.root / name / MANIFEST
        man = json.loads(path.read_text())
        man["version"] = VERSION
        man["views"] = [*[v for v in man.get("views", []) if v != rel], rel]
        atomic_write_json(path, man)
        self._cache.pop(name, None)
        return self.get(name)

    @staticmethod
    def _write(folder: Path, name: str, image: np.ndarray, depth: np.ndarray | None = None,
               mask: np.ndarray | None = None, K: np.ndarray | None = None,
               grasps: Sequence[Grasp] = (), grasp_source: str = "user",
               meta: dict | None = None, depth_scale: float | None = None,
               views: Sequence[str] = (), allow_no_grasps: bool = False) -> None:
        """Validate one view, run SIFT and write it into the new folder ``folder``;
        ``allow_no_grasps``: a view of a pose no grasp holds (matched, never grasped)."""
        image = np.ascontiguousarray(image)
        hw = image.shape[:2]
        for label, arr in (("depth", depth), ("mask", mask)):
            if arr is not None and np.asarray(arr).shape[:2] != hw:
                raise InputError(f"{label} shape {np.asarray(arr).shape[:2]} != image {hw}")
        if not grasps and not allow_no_grasps:
            raise InputError(f"template {name!r}: at least one grasp is required")
        validate_grasps(grasps, hw, f"template {name!r}")
        if K is not None:
            K = validate_intrinsics(K, f"template {name!r}")
        if depth is not None and not np.isfinite(np.asarray(depth, float)).any():
            raise InputError(f"template {name!r}: depth has no valid pixel (all NaN)")
        feats = extract(image, mask)
        if len(feats) < MIN_FEATURES:
            raise InputError(f"template {name!r} has no features: {len(feats)} SIFT keypoints "
                             f"(need >= {MIN_FEATURES}); a textureless object cannot be matched")
        folder.mkdir(parents=True, exist_ok=True)
        bgr = image if image.ndim == 2 else cv2.cvtColor(image[:, :, :3], cv2.COLOR_RGB2BGR)
        manifest = {"schema": SCHEMA, "version": VERSION, "name": name, "image": "image.png",
                    "depth": None, "mask": None, "features": "features.npz",
                    "image_size": [int(hw[1]), int(hw[0])],
                    "K": None if K is None else K.tolist(),
                    "grasp_source": grasp_source, "feature_count": len(feats),
                    "grasps": [{"x": g.x, "y": g.y, "w": g.w, "h": g.h, "theta": g.theta,
                                "score": g.score} for g in grasps]}
        _imwrite(folder / "image.png", bgr)
        if depth is not None and depth_scale:
            d = np.nan_to_num(np.asarray(depth, float) / depth_scale, nan=0, posinf=0)
            _imwrite(folder / "depth.png", np.clip(np.round(d), 0, 65535).astype(np.uint16))
            manifest["depth"], manifest["depth_scale"] = "depth.png", float(depth_scale)
        elif depth is not None:
            np.save(folder / "depth.npy", np.asarray(depth, np.float32))
            manifest["depth"] = "depth.npy"
        if meta:
            manifest["meta"] = meta
        if mask is not None:
            _imwrite(folder / "mask.png", (np.asarray(mask) > 0).astype(np.uint8) * 255)
            manifest["mask"] = "mask.png"
        if views:
            manifest["views"] = list(views)
        np.savez_compressed(folder / "features.npz", grasps=_grasp_array(grasps),
                            **feats.to_arrays())
        atomic_write_json(folder / MANIFEST, manifest, allow_nan=False)

    def _load(self, folder: Path, is_view: bool = False) -> Template:
        path = folder / MANIFEST
        try:
            man = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise InputError(f"corrupt template manifest {path}: {err}") from err
        if not isinstance(man, dict) or man.get("schema") != SCHEMA:
            raise InputError(f"{path}: not an occgrasp template manifest")
        if man.get("version") not in READABLE_VERSIONS:
            raise InputError(f"{path}: unsupported template version {man.get('version')!r} "
                             f"(this occgrasp reads versions {READABLE_VERSIONS})")
        try:
            name = str(man["name"])
            grasps = [Grasp(g["x"], g["y"], g["w"], g["h"], g["theta"], g["score"])
                      for g in man["grasps"]]
            K = None if man.get("K") is None else np.asarray(man["K"], float).reshape(3, 3)
            files = {k: man[k] for k in ("image", "features", "depth", "mask")}
            count = int(man["feature_count"])
            depth_scale = float(man.get("depth_scale", 1.0))
            meta = dict(man.get("meta") or {})
            view_dirs = _view_dirs(man, is_view)
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"{path}: missing or bad field ({err})") from err
        image = read_image(folder / files["image"])
        validate_grasps(grasps, image.shape[:2], str(path))
        if K is not None:
            validate_intrinsics(K, str(path))
        npz = folder / files["features"]
        try:
            with np.load(npz) as arrays:
                feats = Features.from_arrays(arrays)
        except ARCHIVE_ERRORS as err:
            raise InputError(f"corrupt template features {npz}: {err}") from err
        if len(feats) != count or feats.image_shape != image.shape[:2]:
            raise InputError(f"{npz}: features do not match the manifest/image "
                             f"({len(feats)} vs {count} features)")
        depth = (None if files["depth"] is None
                 else read_depth(folder / files["depth"], depth_scale))
        mask = None
        if files["mask"] is not None:
            mask = read_image(folder / files["mask"])
            mask = (mask if mask.ndim == 2 else mask[:, :, 0]) > 0
        views = []
        for rel in view_dirs:
            if not (folder / rel / MANIFEST).is_file():
                raise InputError(f"{path}: view {rel!r} has no {MANIFEST}")
            view = self._load(folder / rel, is_view=True)
            if view.name != name:
                raise InputError(f"{folder / rel / MANIFEST}: view of {view.name!r}, "
                                 f"expected {name!r}")
            views.append(view)
        return Template(name, image, feats, grasps, depth, mask, K,
                        str(man.get("grasp_source", "user")), meta, views, folder)


def _read_extra(path: Path, kind: str, key: str, digest: str) -> Features | None:
    """Cached features of ``kind`` at ``path`` when present with this ``key`` and ``digest``
    (None when missing, stale or unreadable: the caller recomputes them)."""
    if not path.is_file():
        return None
    try:
        with np.load(path) as arrays:
            if (str(arrays["kind"]) != kind or str(arrays["key"]) != key
                    or str(arrays["digest"]) != digest):
                return None
            return Features.from_arrays(arrays, descriptor_dim=int(arrays["descriptor_dim"]),
                                        kind=kind)
    except ARCHIVE_ERRORS:
        return None


def _write_extra(path: Path, feats: Features, key: str, digest: str) -> None:
    """Write cached features atomically; a folder that cannot be written is left alone."""
    try:
        with atomic_output(path) as tmp:
            np.savez_compressed(tmp, kind=np.str_(feats.kind), key=np.str_(key),
                                digest=np.str_(digest),
                                descriptor_dim=np.int64(feats.descriptors.shape[1]),
                                **feats.to_arrays())
    except (OSError, InputError):
        pass


def _view_dirs(man: dict, is_view: bool) -> list[str]:
    """The manifest's extra-view folders (relative, ``views/<id>``), validated."""
    views = man.get("views") or []
    if views and (is_view or man["version"] < 2):
        raise ValueError("views need version 2 and cannot nest")
    if not isinstance(views, list):
        raise TypeError("views must be a list of folder names")
    for v in views:
        parts = str(v).split("/")
        if (len(parts) != 2 or parts[0] != VIEWS_DIR or parts[1] in (".", "..")
                or not _NAME_RE.fullmatch(parts[1])):
            raise ValueError(f"bad view folder {v!r} (need {VIEWS_DIR}/<id>)")
    return [str(v) for v in views]


def _imwrite(path: Path, image: np.ndarray) -> None:
    """Write a template image (into a fresh staging folder, so no temporary name)."""
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")
