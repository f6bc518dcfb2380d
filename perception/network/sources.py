"""Data sources for training/evaluation: ``DIR`` or ``DIR@SELECTION`` specs and the fixed
real validation set.

``SELECTION`` is a comma-separated list of image ids and inclusive ranges (``100-154,170``),
or ``objects=a,b`` / ``except=a,b``: the images of (all but) those objects (``z.txt``);
``DIR@300-899@except=a`` intersects both.
``REAL_VALIDATION`` is the fixed real validation set of issue 12 (25 real Cornell images):
all of ``cornell_samples`` and pcd0155-0169 of ``cornell_folder01``; nothing trains on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from core.errors import InputError
from perception.cornell import CornellDataset

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
REAL_VALIDATION = (f"{SHARED_DATA / 'cornell_samples'}",
                   f"{SHARED_DATA / 'cornell_folder01'}@155-169")
REAL_TRAIN = (f"{SHARED_DATA / 'cornell_folder01'}@100-154",)
# the honest object-wise synthetic hold-out: two cylinders (a can, a squat tin), a thin
# tool and a flat box; every other catalog object trains
HELD_OUT_OBJECTS = ("soda_can", "tuna_can", "scissors", "book")


def parse_ids(text: str) -> set[int]:
    """``"100-154,170"`` -> {100, ..., 154, 170}."""
    ids: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        try:
            lo, _, hi = part.partition("-")
            a, b = int(lo), int(hi or lo)
        except ValueError:
            raise InputError(f"bad image ids {part!r} (expected N or N-M)") from None
        if b < a:
            raise InputError(f"bad image id range {part!r}")
        ids.update(range(a, b + 1))
    return ids


@dataclass
class Source:
    """A Cornell-layout dataset and the ids selected from it."""

    spec: str
    dataset: CornellDataset
    ids: list[int]


def _select(dataset: CornellDataset, ids: list[int], selection: str) -> list[int]:
    key, eq, names = selection.partition("=")
    if eq and key in ("objects", "except"):  # object-wise selection through z.txt
        wanted = {n.strip() for n in names.split(",") if n.strip()}
        keep = key == "objects"
        return [i for i in ids if (dataset.object_of(i) in wanted) == keep]
    wanted_ids = parse_ids(selection)
    return [i for i in ids if i in wanted_ids]


def open_source(spec: str) -> Source:
    """Open ``DIR`` (every image) or ``DIR@SELECTION[@SELECTION...]`` (see the module
    docstring; several selections intersect)."""
    root, *selections = str(spec).split("@")
    dataset = CornellDataset(root)
    ids = dataset.ids
    for selection in selections:
        ids = _select(dataset, ids, selection)
    if not ids:
        raise InputError(f"{spec}: no image of {root} is selected")
    return Source(str(spec), dataset, ids)


def has_selection(spec: str) -> bool:
    """True when the spec names ids (``DIR@IDS``)."""
    return "@" in str(spec)
