"""Checkpoints: state_dicts (never pickled modules) written atomically, a config JSON beside them.

A run directory looks like::

    OUT/config.json        # the run's config (written once, checked on resume)
    OUT/checkpoint.pt      # the latest resumable training state (torch.save of plain containers)
    OUT/progress.csv       # one row per evaluation

:func:`save_checkpoint` writes to a temporary file in the same directory and ``os.replace``-s it,
so a crash mid-write never leaves a half-written ``checkpoint.pt``. :func:`load_checkpoint` loads
with ``weights_only=True`` (no arbitrary code) and turns a missing, truncated or incomplete file
into a :class:`CheckpointError` that says which.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from collections.abc import Iterable, Mapping
from typing import Any, Optional

import numpy as np
import torch

CHECKPOINT_NAME = "checkpoint.pt"
CONFIG_NAME = "config.json"
#: bumped when the layout of a checkpoint changes incompatibly
FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint or run directory is missing, truncated, incomplete or from another run."""


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same directory, fsync, ``os.replace``)."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(path), dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def save_checkpoint(path: str | os.PathLike[str], state: Mapping[str, Any]) -> None:
    """``torch.save`` ``state`` (plain containers of tensors, numbers and strings) to ``path`` atomically.

    A ``"format_version"`` entry is added. Use :func:`numpy_rng_state` / :func:`torch_rng_state` to
    put random-generator states in ``state``.
    """
    buffer = io.BytesIO()
    torch.save({"format_version": FORMAT_VERSION, **state}, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(
    path: str | os.PathLike[str],
    required_keys: Iterable[str] = (),
    map_location: Optional[str | torch.device] = "cpu",
) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint` and check it has ``required_keys``.

    Raises:
        CheckpointError: the file is missing, cannot be read (truncated / corrupt / not a
            checkpoint), was written by an incompatible version, or lacks a required key.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise CheckpointError(f"no checkpoint at {path!r}")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:
        size = os.path.getsize(path)
        raise CheckpointError(
            f"checkpoint {path!r} ({size} bytes) cannot be read; it is truncated or corrupt: {err}"
        ) from err
    if not isinstance(state, dict) or "format_version" not in state:
        raise CheckpointError(f"{path!r} is not a dcmrl checkpoint (no format_version)")
    if state["format_version"] != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path!r} has format version {state['format_version']}, this code reads {FORMAT_VERSION}"
        )
    missing = [k for k in required_keys if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path!r} lacks {', '.join(missing)}")
    return state


def save_config_json(directory: str | os.PathLike[str], config: Mapping[str, Any]) -> str:
    """Write ``config`` (a JSON-serialisable mapping) to ``directory/config.json`` atomically; return the path."""
    path = os.path.join(os.fspath(directory), CONFIG_NAME)
    atomic_write_bytes(path, (json.dumps(config, indent=2, sort_keys=False) + "\n").encode())
    return path


def load_config_json(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """Read ``directory/config.json``.

    Raises:
        CheckpointError: the file is missing or is not valid JSON.
    """
    from dcmrl_agent.pretrained import resolve_run_dir

    directory = resolve_run_dir(directory)
    path = os.path.join(os.fspath(directory), CONFIG_NAME)
    if not os.path.isfile(path):
        raise CheckpointError(f"no {CONFIG_NAME} in {os.fspath(directory)!r}; is it a run directory?")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path!r} is not valid JSON: {err}") from err


def refuse_existing_run(directory: str | os.PathLike[str], resume: bool) -> bool:
    """Whether ``directory`` already holds a run (a ``config.json`` or a checkpoint).

    Raises:
        FileExistsError: it does and ``resume`` is False (nothing is overwritten).
    """
    directory = os.fspath(directory)
    has_run = os.path.exists(os.path.join(directory, CONFIG_NAME)) or os.path.exists(os.path.join(directory, CHECKPOINT_NAME))
    if has_run and not resume:
        raise FileExistsError(f"{directory!r} already holds a run; pass resume=True (--resume) to continue it, or pick another --out")
    return has_run


def check_same_run(directory: str | os.PathLike[str], record: Mapping[str, Any]) -> None:
    """Check that the run in ``directory`` was started with ``record`` (its ``config.json``), before resuming it.

    Raises:
        CheckpointError: ``config.json`` is missing or unreadable, or differs from ``record``; the
            message names the differing keys (and, under ``config``, the differing settings).
    """
    old = load_config_json(directory)
    if old == dict(record):
        return
    diff = sorted(k for k in set(old) | set(record) if old.get(k) != record.get(k))
    if "config" in diff and isinstance(old.get("config"), dict) and isinstance(record.get("config"), dict):
        a, b = old["config"], record["config"]
        diff += [f"config.{k}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    raise CheckpointError(f"cannot resume {os.fspath(directory)!r}: it was started with different {', '.join(diff)}")


# ------------------------------------------------------------------------------ generator states
def numpy_rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """The state of a numpy ``Generator`` as plain containers (safe for ``weights_only`` loading).

    Large integers are stored as decimal strings.
    """
    return json.loads(json.dumps(rng.bit_generator.state, default=str), parse_int=str)


def set_numpy_rng_state(rng: np.random.Generator, state: Mapping[str, Any]) -> None:
    """Restore a state produced by :func:`numpy_rng_state` into ``rng``."""

    def restore(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: restore(v) for k, v in value.items()}
        if isinstance(value, str) and value.lstrip("-").isdigit():
            return int(value)
        return value

    rng.bit_generator.state = restore(dict(state))


def torch_rng_state(generator: torch.Generator) -> torch.Tensor:
    """The state of a ``torch.Generator`` (a uint8 tensor)."""
    return generator.get_state()


def set_torch_rng_state(generator: torch.Generator, state: torch.Tensor) -> None:
    """Restore a state produced by :func:`torch_rng_state`."""
    generator.set_state(state.cpu() if generator.device.type == "cpu" else state)


def start_run(directory: str | os.PathLike[str], record: Mapping[str, Any], has_run: bool) -> None:
    """Check a run being resumed against ``record`` (:func:`check_same_run`), then write ``config.json``."""
    if has_run:
        check_same_run(directory, record)
    os.makedirs(directory, exist_ok=True)
    save_config_json(directory, record)
