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


def default_file_mode() -> int:
    """The mode ``open()`` gives a new file under the current umask (``0o666 & ~umask``, e.g. 0644)."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same directory, fsync, ``os.replace``).

    The file gets the umask's default mode (as ``open()`` would give it), not ``mkstemp``'s 0600,
    so the other users of a shared cluster can read the runs.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(path), dir=directory)
    try:
        os.fchmod(fd, default_file_mode())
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
        detail = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if "weights_only" in str(err) or "Weights only" in str(err) or len(detail) > 160:
            detail = "not a checkpoint written by dcmrl"
        raise CheckpointError(
            f"checkpoint {path!r} ({size} bytes) cannot be read; it is truncated or corrupt ({detail}); "
            "rerun the command that wrote it"
        ) from None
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
    if not os.path.isdir(directory):
        raise CheckpointError(f"no run directory at {os.fspath(directory)!r} (no config.json: the folder does not exist)")
    if not os.path.isfile(path):
        raise CheckpointError(f"no {CONFIG_NAME} in {os.fspath(directory)!r}; is it a run directory?")
    try:
        with open(path, encoding="utf-8") as f:
            record = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path!r} is not valid JSON: {err}") from None
    if not isinstance(record, dict):
        raise CheckpointError(f"{path!r} holds a JSON {type(record).__name__}, not a run's config (a JSON object)")
    return record


def refuse_existing_run(directory: str | os.PathLike[str], resume: bool) -> bool:
    """Whether ``directory`` already holds a run that can be resumed (it has a checkpoint).

    A directory with a ``config.json`` but no checkpoint holds a run that never got to its first
    checkpoint (it failed or was stopped early): without ``resume`` a new run takes it over (its
    ``config.json`` is rewritten). ``resume`` means resume: with nothing to resume it is an error,
    never a silent fresh start.

    Raises:
        FileExistsError: it holds a checkpoint and ``resume`` is False (nothing is overwritten).
        FileNotFoundError: ``resume`` and ``directory`` holds no run at all (a typo in ``--out``?).
        CheckpointError: ``resume`` and the run has no checkpoint: it never reached one, or it was lost
            while ``progress.csv`` / ``episodes.csv`` kept rows.
        NotADirectoryError: ``directory`` is an existing file.
        ValueError: ``directory`` is ``pretrained:NAME`` (shipped models are read-only).
    """
    directory = os.fspath(directory)
    if directory.startswith("pretrained:"):
        raise ValueError(f"--out {directory!r} names a shipped pretrained model, which is read-only; pick another --out")
    if os.path.exists(directory) and not os.path.isdir(directory):
        raise NotADirectoryError(f"--out {directory!r} is a file, not a directory; pick another --out")
    has_run = os.path.exists(os.path.join(directory, CHECKPOINT_NAME))
    if has_run and not resume:
        raise FileExistsError(f"{directory!r} already holds a run; pass --resume to continue it, or pick another --out")
    if resume and not has_run:
        _refuse_nothing_to_resume(directory)
    return has_run


#: the per-row logs a run keeps beside its checkpoint
LOG_NAMES = ("progress.csv", "episodes.csv")


def logged_rows(path: str | os.PathLike[str]) -> int:
    """How many rows a run's per-row log (``progress.csv``, ``episodes.csv``) holds, less its header; 0 without the file."""
    if not os.path.isfile(path):
        return 0
    with open(path, encoding="utf-8", errors="replace") as f:
        return max(0, sum(1 for line in f if line.strip()) - 1)


def _refuse_nothing_to_resume(directory: str) -> None:
    if not os.path.isfile(os.path.join(directory, CONFIG_NAME)):
        raise FileNotFoundError(
            f"--resume: {directory!r} holds no run to resume (no {CONFIG_NAME}); check --out, or drop --resume to start a new run"
        )
    for name in LOG_NAMES:
        rows = logged_rows(os.path.join(directory, name))
        if rows:
            raise CheckpointError(
                f"--resume: {directory!r} has {rows} row(s) in {name} but no {CHECKPOINT_NAME}: the checkpoint is lost and "
                "nothing can continue from it; move the folder away, or drop --resume to start the run over"
            )
    raise CheckpointError(
        f"--resume: {directory!r} never reached its first checkpoint, there is nothing to resume; drop --resume to start it over"
    )


#: keys of ``config.json`` that are facts about a run's inputs, not settings: a run written before
#: one of them was recorded still resumes
INFO_KEYS = ("skills_sha256", "dataset_sha256")


def check_same_run(
    directory: str | os.PathLike[str], record: Mapping[str, Any], may_differ: Iterable[str] = ()
) -> list[str]:
    """Check that the run in ``directory`` was started with ``record`` (its ``config.json``), before resuming it.

    Args:
        may_differ: keys (``"seed"``) or config settings (``"config.epochs"``) that may differ: the
            resumed run takes ``record``'s values (its ``config.json`` is rewritten by the caller).

    Returns:
        the keys of ``may_differ`` that do differ.

    Raises:
        CheckpointError: ``config.json`` is missing or unreadable, or differs from ``record``; the
            message names the differing keys (and, under ``config``, the differing settings).
    """
    old = load_config_json(directory)
    if old == dict(record):
        return []
    allowed = set(may_differ)
    if old.get("skills_sha256") and old.get("skills_sha256") == record.get("skills_sha256"):
        allowed.add("skills")  # the same skills (by content), moved: the run follows them
    diff = sorted(k for k in set(old) | set(record) if old.get(k) != record.get(k) and not (k in INFO_KEYS and k not in old))
    if "config" in diff and isinstance(old.get("config"), dict) and isinstance(record.get("config"), dict):
        a, b = old["config"], record["config"]
        diff.remove("config")
        diff += [f"config.{k}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    refused = [k for k in diff if k not in allowed]
    if refused:
        changes = ", ".join(f"{k} ({_lookup(old, k)!r} -> {_lookup(record, k)!r})" for k in refused[:4])
        more = f" and {len(refused) - 4} more" if len(refused) > 4 else ""
        raise CheckpointError(
            f"cannot resume {os.fspath(directory)!r}: it was started with different {changes}{more}; "
            "use the run's settings or pick another --out"
        )
    return diff


def _lookup(record: Mapping[str, Any], key: str) -> Any:
    value: Any = record
    for part in key.split("."):
        value = value.get(part) if isinstance(value, Mapping) else None
    return value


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


def start_run(
    directory: str | os.PathLike[str], record: Mapping[str, Any], has_run: bool, may_differ: Iterable[str] = ()
) -> list[str]:
    """Check a run being resumed against ``record`` (:func:`check_same_run`), then write ``config.json``.

    Call it only once every input is checked: a run directory is created here, not before, and this
    process takes its writer lock (:func:`~dcmrl_agent.common.locks.hold_run_lock`; released by
    :meth:`~dcmrl_agent.common.run.Run.close`, else when the process ends).
    Returns the keys of ``may_differ`` that differ from the resumed run's.

    Raises:
        FolderLockedError: another process is writing ``directory``.
    """
    from dcmrl_agent.common.locks import hold_run_lock

    os.makedirs(directory, exist_ok=True)
    hold_run_lock(directory)  # one writer per run folder: a second process is refused here
    refuse_existing_run(directory, resume=has_run)  # again under the lock: another process may have written it since
    changed = check_same_run(directory, record, may_differ) if has_run else []
    save_config_json(directory, record)
    return changed


def check_seed(seed: int) -> int:
    """``seed`` if it is a valid seed (an integer in ``[0, 2**32)``); :class:`ValueError` naming ``--seed`` otherwise."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**32:
        raise ValueError(f"--seed must be an integer in [0, 2**32), got {seed!r}")
    return int(seed)


def file_digest(path: str | os.PathLike[str]) -> str:
    """The SHA-256 of a file's bytes (hex): what identifies a skills checkpoint wherever it is moved."""
    import hashlib

    h = hashlib.sha256()
    with open(os.fspath(path), "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
