"""Ctrl-C and SIGTERM in the command lines: one line saying where the run stopped and how to continue it,
exit status 130 (Ctrl-C) or 143 (SIGTERM), no traceback.

No torch here. Usage in a ``main()``::

    with interrupts_as_exceptions():
        try:
            return run(args)
        except KeyboardInterrupt as err:  # Ctrl-C, and SIGTERM as Terminated
            return interrupted(name, err, args.out)
"""

from __future__ import annotations

import csv
import os
from typing import Optional

from dcmrl_envs.argtypes import EXIT_CTRL_C, EXIT_SIGTERM, Terminated, interrupts_as_exceptions, say_interrupted

__all__ = ["EXIT_CTRL_C", "EXIT_SIGTERM", "Terminated", "interrupted", "interrupts_as_exceptions", "where_it_stopped"]

#: the logs whose last row says how far a run got, and the column that counts
_LOGS = (("progress.csv", "epoch"), ("progress.csv", "step"), ("episodes.csv", "episode"))


def where_it_stopped(out_dir: Optional[str]) -> str:
    """`` at epoch N`` (or step / episode) from the last complete row of the run's log, ``""`` if there is none."""
    if not out_dir or not os.path.isdir(out_dir):
        return ""
    for name, key in _LOGS:
        path = os.path.join(out_dir, name)
        if not os.path.isfile(path):
            continue
        try:
            with open(path, newline="", encoding="utf-8", errors="replace") as f:
                rows = [r for r in csv.DictReader(f) if None not in r and r.get(key) not in (None, "")]
        except OSError:
            return ""
        if rows:
            value = rows[-1][key]
            if key == "episode":  # episodes are numbered from 0: the number done
                return f" after {int(float(value)) + 1} episode(s)"
            return f" at {key} {float(value):g}"
    return ""


def interrupted(prog: str, err: KeyboardInterrupt, out_dir: Optional[str] = None) -> int:
    """Print one line for a command stopped by Ctrl-C or SIGTERM and return its exit status (130 / 143).

    ``PROG: interrupted at epoch 12 (Ctrl-C); `--resume` continues from its last checkpoint`` when ``out_dir``
    holds a checkpoint; without one, rerunning the command starts the run over. Nothing is printed in a
    suite's stage (the runner says it once for all of them).
    """
    how = "SIGTERM" if isinstance(err, Terminated) else "Ctrl-C"
    if out_dir and os.path.isfile(os.path.join(out_dir, "checkpoint.pt")):
        tail = "; `--resume` continues from its last checkpoint"
    elif out_dir:
        tail = " before its first checkpoint; rerun the command to start over"
    else:
        tail = ""
    say_interrupted(f"{prog}: interrupted{where_it_stopped(out_dir)} ({how}){tail}")
    return EXIT_SIGTERM if isinstance(err, Terminated) else EXIT_CTRL_C
