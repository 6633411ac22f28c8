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
