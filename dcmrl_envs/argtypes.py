"""``argparse`` types shared by the command lines: they turn bad values into clear usage errors."""

from __future__ import annotations

import argparse
import errno
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn


def _parsed(text: str, kind: Callable[[str], Any], what: str, ok: Callable[[Any], bool], why: str = "") -> Any:
    """``kind(text)`` where it converts and ``ok`` holds, else ``expected WHAT, got ...`` (``why`` added when ``ok`` fails).

    Raises:
        argparse.ArgumentTypeError: the usage error, naming the text (unreadable) or the value (out of range).
    """
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"expected {what}{f' ({why})' if why else ''}, got {value}")
    return value


def positive_int(text: str) -> int:
    """An integer > 0."""
    return _parsed(text, int, "a positive integer", lambda v: v > 0)


def _in_range(kind: type, what: str, low: Any, high: Any) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        return _parsed(text, kind, f"{what} in [{low}, {high}]", lambda v: low <= v <= high)

    parse.__name__ = f"{what.split()[-1]} in [{low}, {high}]"
    return parse


def float_in(low: float, high: float) -> Callable[[str], float]:
    """A float in ``[low, high]``."""
    return _in_range(float, "a number", low, high)


def int_in(low: int, high: int) -> Callable[[str], int]:
    """An integer in ``[low, high]``."""
    return _in_range(int, "an integer", low, high)


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    return _parsed(text, int, "a non-negative integer", lambda v: v >= 0)


def seed(text: str) -> int:
    """A random seed: an integer in ``[0, 2**32)``."""
    return _parsed(text, int, "an integer in [0, 2**32)", lambda v: 0 <= v < 2**32)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return _parsed(text, float, "a positive number", lambda v: 0 < v < float("inf"))


def device(text: str) -> str:
    """A torch device name: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``."""
    kind, _, index = text.partition(":")
    if text in ("auto", "cpu", "cuda", "mps") or (kind == "cuda" and index.isdigit()):
        return text
    raise argparse.ArgumentTypeError(f"expected auto, cpu, cuda, cuda:N or mps, got {text!r}")


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line (``PROG: error: ...; see PROG --help``), exit status 2.

    Subcommand parsers made by ``add_subparsers`` are of the same class.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def quiet_notices() -> None:
    """Drop the notice that ``import gymnasium_robotics`` prints to stderr (about AdroitHand envs dcmrl never uses).

    Called by the command lines first, so that an error is the one line on stderr.
    """
    try:
        import farama_notifications
    except ImportError:
        return
    farama_notifications.notifications.pop("gymnasium_robotics", None)


def describe_os_error(err: OSError) -> str:
    """One line for an ``OSError``: what failed, on which path, and what to do for a full or read-only disk."""
    if not (err.strerror and err.filename):
        return str(err)
    paths = f"{err.filename}" + (f" -> {err.filename2}" if err.filename2 else "")
    hint = {
        errno.ENOSPC: "; the disk is full: free some space or pick another --out",
        errno.EDQUOT: "; the disk quota is exceeded: free some space or pick another --out",
        errno.EROFS: "; the file system is read-only: pick another --out",
        errno.EACCES: "; no permission: pick another --out",
        errno.ENOTDIR: "; a part of the path is a file, not a folder",
        errno.EEXIST: "; a file is in the way of a folder",
    }.get(err.errno or 0, "")
    return f"{err.strerror}: {paths}{hint}"


def check_output_file(path: str) -> Path:
    """``path`` as a ``Path`` for an output file, its folder created: :class:`ValueError` if it is a folder."""
    out = Path(path)
    if out.is_dir():
        raise ValueError(f"--out {path!r} is a folder; give a file name, e.g. {out / 'picture.png'}")
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


def one_line(message: object) -> str:
    """``message`` on one line: its lines joined (a YAML parser's error spans several)."""
    return " ".join(line.strip() for line in str(message).splitlines() if line.strip())


def int_at_least(low: int, why: str = "") -> Callable[[str], int]:
    """An integer >= ``low``; ``why`` (e.g. "shorter episodes are dropped") is added to the error."""

    def parse(text: str) -> int:
        return _parsed(text, int, f"an integer >= {low}", lambda v: v >= low, why)

    parse.__name__ = f"integer >= {low}"
    return parse


# ---------------------------------------------------------------------------- Ctrl-C and SIGTERM
class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the main thread was (as Ctrl-C raises ``KeyboardInterrupt``), so that the same
    cleanup runs (``finally`` blocks, closed files) and the command ends with one line."""


#: exit statuses of a command stopped by Ctrl-C (128 + SIGINT) and by SIGTERM (128 + SIGTERM)
EXIT_CTRL_C = 130
EXIT_SIGTERM = 143


class interrupts_as_exceptions:  # noqa: N801 - used as a context manager, like contextlib's
    """Context manager: inside it, SIGTERM raises :class:`Terminated` in the main thread; the old handler is back after."""

    def __enter__(self) -> interrupts_as_exceptions:
        import signal
        import threading

        self._old: Any = None
        if threading.current_thread() is threading.main_thread():

            def handler(signum: int, frame: Any) -> None:
                raise Terminated()

            self._old = signal.signal(signal.SIGTERM, handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        import signal

        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)


#: set (to anything but "") in a command run as one stage of a suite: the runner prints the one line
#: for all its stages, so the stages' commands print none of their own (:func:`say_interrupted`)
QUIET_INTERRUPTS_ENV = "DCMRL_QUIET_INTERRUPTS"


def say_interrupted(line: str) -> None:
    """Print a command's interrupt line on stderr, unless it runs as a stage of a suite (:data:`QUIET_INTERRUPTS_ENV`)."""
    import os
    import sys

    if not os.environ.get(QUIET_INTERRUPTS_ENV):
        print(line, file=sys.stderr)


def interrupt_status(prog: str, err: KeyboardInterrupt, detail: str = "") -> int:
    """Print ``PROG: interrupted (Ctrl-C)DETAIL`` on stderr, one line; return 130 (Ctrl-C) or 143 (SIGTERM)."""
    how = "SIGTERM" if isinstance(err, Terminated) else "Ctrl-C"
    say_interrupted(f"{prog}: interrupted ({how}){detail}")
    return EXIT_SIGTERM if isinstance(err, Terminated) else EXIT_CTRL_C


def ignore_interrupts_in_worker() -> None:
    """In a worker process: leave Ctrl-C to the parent (which stops the workers), so workers print nothing."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
