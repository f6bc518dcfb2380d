"""One writer per batch folder: ``DIR/.lock``, held with ``flock`` while a batch runs.

A second ``occgrasp evaluate --out DIR`` (or a ``run_batch`` in another process) is refused
with ``BatchLocked`` (an ``InputError``: exit 2) naming the process that holds the folder. The
kernel drops a ``flock`` when its process dies (even by ``kill -9``), so the lock of a dead
process is simply taken over; the PID it left in the file is named in a note. The lock file is
the one file not written through ``core.atomic_io``: a lock must keep its inode (a
renamed-over file would be a different lock).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import sys
from collections.abc import Iterator
from pathlib import Path

from core.errors import InputError

LOCK_NAME = ".lock"


class BatchLocked(InputError):
    """Another live process is writing the batch folder; ``holder`` is what its lock says."""

    def __init__(self, folder: Path, holder: str) -> None:
        super().__init__(f"{folder} is in use by another evaluation ({holder}); wait for it "
                         "to finish or use another --out")
        self.folder, self.holder = folder, holder


def _holder_text(content: str) -> str:
    parts = content.split()
    if not parts:
        return "a process that has not yet written its PID"
    pid = parts[0]
    host = f" on {parts[1]}" if len(parts) > 1 else ""
    return f"PID {pid}{host}"


@contextlib.contextmanager
def batch_lock(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold ``folder``'s lock for the block (the folder must exist); ``BatchLocked`` when a
    live process holds it. On exit the file is emptied (a PID left behind means its process
    died holding it) and unlocked."""
    folder = Path(folder)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise BatchLocked(folder, _holder_text(os.pread(fd, 200, 0).decode(
                "utf-8", "replace"))) from None
        stale = os.pread(fd, 200, 0).decode("utf-8", "replace").split()
        if stale and stale[0] != str(os.getpid()):
            print(f"note: {folder} was locked by {_holder_text(' '.join(stale))}, which is "
                  "no longer running; taking the lock over", file=sys.stderr)
        with contextlib.suppress(OSError):  # the flock is the lock; the PID is for messages
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
            os.fsync(fd)
        try:
            yield path
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                os.fsync(fd)
    finally:
        os.close(fd)  # closing the descriptor releases the flock
