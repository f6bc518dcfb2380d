"""Atomic writes: every file and folder the project writes goes through here.

A file is written to a temporary name in its own folder (same file system), flushed and then
renamed over the destination with ``os.replace``: readers see the old file or the new one,
never half of one, and a failed write leaves the old file untouched. A folder (a template) is
populated in a staging folder beside it, then swapped in; the old one is removed only after the
swap. Output paths that cannot work (a folder where a file should go, a file where a folder
should be, an image extension without a writer) raise ``InputError`` naming the path before
anything is written. Plain Python (OpenCV is imported only by :func:`write_image`).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from core.errors import InputError

STAGING_PREFIX = "."  # temporary files and folders are hidden: ``.NAME.tmp-XXXX``


def _read_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def _mode(default: int) -> int:
    """``default`` permissions less the umask (what ``open`` / ``mkdir`` would give)."""
    return default & ~_UMASK


def _blocking_file(path: Path) -> Path | None:
    """The first existing ancestor of ``path`` when it is not a folder, else None."""
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def output_folder(path: str | os.PathLike, what: str = "--out", create: bool = True) -> Path:
    """``path`` as an output folder: InputError (naming ``what``, e.g. the flag) when it or
    a parent is a file; created with its parents unless ``create`` is False."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{what} {p} exists and is not a folder")
    blocking = _blocking_file(p)
    if blocking is not None:
        raise InputError(f"{what} {p}: {blocking} is a file, not a folder")
    if create:
        p.mkdir(parents=True, exist_ok=True)
    return p


def check_output_file(path: str | os.PathLike, image: bool = False) -> Path:
    """``path`` when a file can be written there (writes nothing): InputError when it is a
    folder, a parent is a file, or (``image``) OpenCV has no writer for its extension."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"cannot write {path}: it is a folder (give a file name)")
    blocking = _blocking_file(path)
    if blocking is not None:
        raise InputError(f"cannot write {path}: {blocking} is a file, not a folder")
    if image:
        import cv2

        if not path.suffix or not cv2.haveImageWriter(str(path)):
            raise InputError(f"cannot write image {path}: no image writer for the extension "
                             f"{path.suffix or '(none)'!r} (use .png, .jpg, .tiff, ...)")
    return path


def _prepare_parent(path: Path) -> None:
    """Create ``path``'s parent folder; InputError when a file is in the way."""
    blocking = _blocking_file(path)
    if blocking is not None:
        raise InputError(f"cannot write {path}: {blocking} is a file, not a folder")
    path.parent.mkdir(parents=True, exist_ok=True)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same extension, so writers such as
    ``cv2.imwrite``, ``savefig``, ``np.save`` or ``torch.save`` pick the format); when the
    block ends without error the temporary file is fsync'd and renamed to ``path``. On error
    it is removed and ``path`` is left as it was. The parent folder is created."""
    path = check_output_file(path)
    with _naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f"{STAGING_PREFIX}{path.name}.tmp-",
                                    suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        with _naming(path, tmp):
            os.chmod(tmp, _mode(0o666))  # mkstemp makes 0600: give what open() would
            yield tmp
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
            os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


@contextlib.contextmanager
def _naming(path: Path, tmp: Path | None = None) -> Iterator[None]:
    """Re-raise a file-system error (a full disk, a permission) of writing ``path`` through
    its hidden temporary file as one naming ``path``: the user never heard of the other."""
    try:
        yield
    except OSError as err:
        named = {None, str(tmp) if tmp else None, str(path.parent), str(path)}
        if err.filename is not None and str(err.filename) not in named and not str(
                err.filename).startswith(str(path.parent / STAGING_PREFIX)):
            raise  # another file's error: it names its own
        raise type(err)(err.errno, err.strerror or str(err), str(path)) from err


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 1,
                      **dumps_kwargs: Any) -> Path:
    """Write ``obj`` as JSON (with a final newline) to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, **dumps_kwargs) + "\n")


def write_image(path: str | os.PathLike, image: Any) -> Path:
    """Write an image array with OpenCV (BGR order, format from the extension) atomically;
    InputError when the extension has no writer."""
    import cv2

    path = check_output_file(path, image=True)
    with atomic_output(path) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise OSError(f"OpenCV could not write the image {path}")
    return path


@contextlib.contextmanager
def atomic_folder(dest: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty staging folder beside ``dest``; when the block ends without error it
    replaces ``dest`` (the old folder is moved aside, the new one renamed in, and the old one
    removed only after that). On error the staging folder is removed and ``dest`` is left
    byte-identical."""
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise InputError(f"cannot write folder {dest}: a file of that name exists")
    with _naming(dest):
        _prepare_parent(dest)
        staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{dest.name}.staging-",
                                        dir=dest.parent))
    try:
        os.chmod(staging, _mode(0o777))  # mkdtemp makes 0700
        yield staging
        swap_in(staging, dest)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def swap_in(staging: Path, dest: Path) -> None:
    """Replace the folder ``dest`` with ``staging`` (same parent); the old ``dest`` is kept
    until the new one is in place, and put back if the rename fails."""
    old = None
    if dest.exists():
        old = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{dest.name}.old-",
                                    dir=dest.parent))
        os.replace(dest, old / dest.name)
    try:
        os.replace(staging, dest)
    except BaseException:
        if old is not None:
            os.replace(old / dest.name, dest)
            old.rmdir()
        raise
    _fsync_dir(dest.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# --- outputs that would destroy inputs ---------------------------------------------------------

Flagged = tuple[str, "str | os.PathLike | None"]  # (the flag that named it, the path)

# What kind of folder a command's output folder already is, by the files it holds: a command
# refuses to write into a folder of another kind (its files would be overwritten or mixed).
FOLDER_MARKERS = (
    ("a combined report", ("combined_from.json",)),
    ("an evaluation batch", ("episodes.jsonl", "config.json")),
    ("an occlusion benchmark", ("occlusion.json", "occlusion_details.json")),
    ("a demo folder", ("result.json", "recording.html")),
)


def resolved(path: str | os.PathLike, what: str = "path") -> Path:
    """``path`` with every symlink resolved (it need not exist); InputError naming ``what``
    for a symlink loop on the way."""
    try:
        return Path(os.path.realpath(path, strict=False))
    except (OSError, RuntimeError) as err:
        raise InputError(f"{what} {path}: cannot resolve it ({err})") from None


def _check_loop(path: Path, what: str) -> None:
    """InputError when ``path`` or one of its parents is a symlink that loops."""
    for p in (path, *path.parents):
        if p.is_symlink():
            try:
                p.resolve(strict=True)
            except FileNotFoundError:
                continue  # a dangling link: whatever writes there says so
            except (OSError, RuntimeError):
                raise InputError(f"{what} {path}: {p} is a symlink loop") from None


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def refuse_overwriting_inputs(outputs: Iterable[Flagged], inputs: Iterable[Flagged] = (),
                              input_dirs: Iterable[Flagged] = ()) -> None:
    """InputError (exit 2) when an output path (symlinks resolved) is one of the command's
    ``inputs`` (files), lies inside one of its ``input_dirs`` (a template library, a dataset,
    an evaluation folder), is given twice, or passes through a symlink loop. Each entry is
    ``(flag, path)``; a ``None`` path is skipped. Checks only; writes nothing."""
    outs = [(flag, Path(p)) for flag, p in outputs if p is not None]
    for flag, p in outs:
        _check_loop(p.absolute(), flag)
    ins = [(flag, resolved(p, flag), p) for flag, p in inputs if p is not None]
    dirs = [(flag, resolved(p, flag), p) for flag, p in input_dirs if p is not None]
    seen: dict[Path, str] = {}
    for flag, p in outs:
        real = resolved(p, flag)
        if real in seen:
            raise InputError(f"{flag} {p} is also the {seen[real]} output: give two paths")
        seen[real] = flag
        for in_flag, in_real, given in ins:
            if real == in_real:
                raise InputError(f"{flag} {p} is the {in_flag} input {given}: refusing to "
                                 "overwrite an input (give another output path)")
        for in_flag, in_real, given in dirs:
            if _inside(real, in_real):
                raise InputError(f"{flag} {p} lies inside the {in_flag} input {given}: "
                                 "refusing to write into an input (give another output path)")


def folder_kind(path: str | os.PathLike) -> str | None:
    """What the existing folder ``path`` holds (``FOLDER_MARKERS``, a template library, a
    Cornell dataset), or None for a missing, empty or unknown folder."""
    p = Path(path)
    if not p.is_dir():
        return None
    for kind, markers in FOLDER_MARKERS:
        if any((p / m).is_file() for m in markers):
            return kind
    with contextlib.suppress(OSError):
        if any(c.is_dir() and (c / "template.json").is_file() for c in p.iterdir()):
            return "a template library"
        if (p / "z.txt").is_file() or any(p.glob("pcd*r.png")) or any(p.glob("*/pcd*r.png")):
            return "a Cornell dataset"
    return None


def refuse_other_kind(path: str | os.PathLike | None, flag: str, kind: str) -> None:
    """InputError when the folder ``path`` already holds something other than ``kind`` (one
    of the kinds ``folder_kind`` names): a command never writes over another's folder."""
    if path is None:
        return
    _check_loop(Path(path).absolute(), flag)
    found = folder_kind(path)
    if found is not None and found != kind:
        raise InputError(f"{flag} {path} holds {found}, not {kind}: refusing to write into "
                         "it (give a new folder)")
