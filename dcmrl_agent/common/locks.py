"""Writer locks on folders: one process writes a run or suite folder at a time (readers need none).

No torch here: the benchmark runner takes its lock before it imports anything heavy.
"""

from __future__ import annotations

import os


class FolderLockedError(RuntimeError):
    """Another process is writing the folder; the message names its PID."""


def lock_folder(directory: str | os.PathLike[str], name: str = ".lock") -> int:
    """Take the folder's writer lock (``fcntl.flock`` on ``directory/name``) for as long as the returned
    file descriptor stays open; the OS releases it when the process ends, however it ends. The file
    holds the holder's PID. Close the descriptor (``os.close``) to release it earlier.

    Raises:
        FolderLockedError: another open descriptor holds it (another process, or this one).
    """
    import fcntl

    directory = os.fspath(directory)
    os.makedirs(directory, exist_ok=True)
    fd = os.open(os.path.join(directory, name), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise FolderLockedError(
            f"{directory!r} is being written by another process (PID {holder}); wait for it to end, or pick another --out"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


#: the writer lock's file inside a run folder (:func:`hold_run_lock`)
RUN_LOCK = ".writer.lock"
#: this process's run-folder locks: real path -> descriptor. A process's own locks, not shared state:
#: a second command in the same process on the same folder (a resume after a return) reuses its
#: lock; another process is refused. The OS drops them when the process ends, however it ends.
_HELD: dict[str, int] = {}


def hold_run_lock(directory: str | os.PathLike[str]) -> None:
    """Take the writer lock of the run folder ``directory`` for this process (until
    :func:`release_run_lock` or the process's end); taking it again in this process is a no-op.

    Raises:
        FolderLockedError: another process is writing ``directory`` (the message names its PID).
    """
    key = os.path.realpath(os.fspath(directory))
    if key not in _HELD:
        _HELD[key] = lock_folder(directory, RUN_LOCK)


def release_run_lock(directory: str | os.PathLike[str]) -> None:
    """Release this process's writer lock on ``directory`` if it holds one."""
    fd = _HELD.pop(os.path.realpath(os.fspath(directory)), None)
    if fd is not None:
        os.close(fd)
