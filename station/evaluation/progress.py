"""The batch evaluation's progress bar (shared by every backend)."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator
from typing import Any


class Progress:
    """tqdm bar: episodes done, pick success so far, failures, ETA."""

    def __init__(self, total: int, records: list[dict[str, Any]], enabled: bool) -> None:
        from tqdm import tqdm

        self.done = len(records)
        self.picked = sum(bool(r.get("pick_success")) for r in records)
        self.failed = sum(r.get("status") != "ok" for r in records)
        self.bar = tqdm(total=total, initial=self.done, desc="evaluate", unit="ep",
                        file=sys.stderr, disable=not enabled, dynamic_ncols=True)
        self._postfix()

    def add(self, record: dict[str, Any]) -> None:
        self.done += 1
        self.picked += bool(record.get("pick_success"))
        self.failed += record.get("status") != "ok"
        self._postfix()
        self.bar.update(1)

    def _postfix(self) -> None:
        rate = f"{100.0 * self.picked / self.done:.0f}%" if self.done else "-"
        self.bar.set_postfix_str(f"pick {self.picked}/{self.done} ({rate}), failed {self.failed}",
                                 refresh=False)

    def close(self) -> None:
        self.bar.close()


WARNINGS_LOG = "log.txt"  # a batch's (or a benchmark's) log warnings, one line each
_LOG_FORMAT = "%(asctime)s %(process)d %(name)s %(levelname)s: %(message)s"


def log_warnings_to(path: str | os.PathLike) -> logging.Handler:
    """Send this process's log records of WARNING and above to the file ``path`` (appended,
    one line each) instead of stderr, where they would tear the progress bar; returns the
    handler (``logging.getLogger().removeHandler`` undoes it)."""
    handler = _FolderMakingHandler(path, encoding="utf-8", delay=True)
    handler.setLevel(logging.WARNING)
    handler.setFormatter(logging.Formatter(_LOG_FORMAT))
    root = logging.getLogger()
    root.addHandler(handler)
    if root.level > logging.WARNING:
        root.setLevel(logging.WARNING)
    return handler


class _FolderMakingHandler(logging.FileHandler):
    """A FileHandler that opens its file (and makes its folder) at the first warning only:
    a run that warns of nothing leaves no file, a refused one no folder."""

    def _open(self):  # noqa: ANN202 (logging's signature)
        os.makedirs(os.path.dirname(self.baseFilename), exist_ok=True)
        return super()._open()


def count_lines(path: str | os.PathLike) -> int:
    """Lines in ``path`` (0 when it does not exist)."""
    try:
        with open(path, "rb") as f:
            return sum(1 for _ in f)
    except OSError:
        return 0


@contextlib.contextmanager
def warnings_to_file(path: str | os.PathLike, what: str = "this run") -> Iterator[None]:
    """``log_warnings_to(path)`` for the block, then one stderr line with how many warning
    lines it logged there (nothing when none)."""
    before = count_lines(path)
    handler = log_warnings_to(path)
    try:
        yield
    finally:
        logging.getLogger().removeHandler(handler)
        handler.close()
        new = count_lines(path) - before
        if new > 0:
            print(f"{new} warning line(s) of {what} (scene generation, ...) are in {path}",
                  file=sys.stderr)
