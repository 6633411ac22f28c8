"""What every dcmrl dataset generator shares: parallel, seed-per-episode generation and atomic Minari writes.

Generators describe one episode as a :class:`Episode` (whole arrays, built without Minari's
``DataCollector``, so writing needs only ``minari[hdf5]``, not jax) and let
:func:`~dcmrl_envs.datasets.workers.generate_episodes` run them in worker processes; :func:`write_minari_dataset` writes the
result into a temporary folder and moves it into ``MINARI_DATASETS_PATH`` only when complete.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import uuid
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from dcmrl_envs.datasets.workers import GenerationSummary

#: prefix of the temporary folders inside the datasets root (removed on success or error)
TMP_PREFIX = ".dcmrl-tmp-"


@dataclass
class Episode:
    """One episode as whole arrays (Minari's layout: one more observation than actions)."""

    observations: np.ndarray  # (T + 1, obs_dim)
    actions: np.ndarray  # (T, act_dim)
    terminations: np.ndarray  # (T,) bool
    truncations: np.ndarray  # (T,) bool
    metadata: dict[str, Any] = field(default_factory=dict)  # per-episode facts, stored as episode attributes

    def __len__(self) -> int:
        return len(self.actions)


def check_episode_arrays(episode: Any, obs_dim: int, action_dim: int) -> tuple[list[str], bool]:
    """The checks every dcmrl dataset shares, on one Minari episode.

    Observations ``float32 (T+1, obs_dim)`` and actions ``float32 (T, action_dim)``, finite, actions
    within ``[-1, 1]``, rewards all zero (the data is task-agnostic). Returns the problems found and
    whether the arrays are usable for a domain's own checks (right shapes and dtypes, finite).
    """
    name = f"episode {episode.id}"
    obs, act, t = episode.observations, episode.actions, len(episode)
    for what, value, shape in (("observations", obs, (t + 1, obs_dim)), ("actions", act, (t, action_dim))):
        if not (isinstance(value, np.ndarray) and value.shape == shape and value.dtype == np.float32):
            return [f"{name}: {what} must be float32 {shape}, got {getattr(value, 'dtype', None)} {np.shape(value)}"], False
    if not np.isfinite(obs).all() or not np.isfinite(act).all():
        return [f"{name}: non-finite values"], False
    problems = []
    if t and np.abs(act).max() > 1.0:
        problems.append(f"{name}: actions out of [-1, 1] (max |a| = {np.abs(act).max():.3f})")
    if np.any(episode.rewards != 0):
        problems.append(f"{name}: non-zero rewards in a task-agnostic dataset")
    return problems, True


def episode_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of episode ``index``: a function of ``(seed, index)`` only, whatever the worker."""
    return np.random.default_rng([int(seed), int(index)])


def datasets_root() -> Path:
    """Minari's datasets folder: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    from minari.storage.datasets_root_dir import get_dataset_path

    return Path(get_dataset_path()).resolve()  # absolute: Minari mis-joins relative roots


def dataset_exists(dataset_id: str) -> bool:
    return (datasets_root() / dataset_id).exists()


def check_dataset_id(dataset_id: str) -> str:
    """Validate a Minari id of the form ``[namespace/]name-vN``."""
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        parse_dataset_id(dataset_id)  # raises on a missing version suffix too
    except Exception as err:  # minari raises several types for malformed ids
        raise ValueError(f"malformed dataset id {dataset_id!r}: expected [namespace/]name-vN, e.g. dcmrl/maze-planner-v0") from err
    return dataset_id


class DatasetFileError(ValueError):
    """A dataset's files are missing, truncated or corrupt; the message names the file."""


def open_dataset(dataset_id: str) -> Any:
    """``minari.load_dataset(dataset_id)`` with every way it fails turned into one clear error naming the file.

    Checks, before Minari reads anything, that the dataset's folder exists, that its
    ``data/metadata.json`` is a JSON object and that its ``data/main_data.hdf5`` opens as HDF5.

    Raises:
        ValueError: a malformed id.
        FileNotFoundError: no such dataset under the datasets root.
        DatasetFileError: a missing, truncated or corrupt metadata or data file.
    """
    import minari

    check_dataset_id(dataset_id)
    root = datasets_root()
    folder = root / dataset_id
    if not folder.is_dir():
        raise FileNotFoundError(
            f"no dataset {dataset_id!r} under {root} (set MINARI_DATASETS_PATH, or generate it first: "
            f"dcmrl-datasets {'kitchen' if 'kitchen' in dataset_id else 'maze'} --dataset-id {dataset_id}; it cannot be downloaded)"
        )
    data = folder / "data"
    meta_path = data / "metadata.json"
    hint = "regenerate the dataset (with --overwrite) or copy it again"
    if not meta_path.is_file():
        raise DatasetFileError(f"dataset {dataset_id!r} has no {meta_path}; {hint}")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetFileError(f"{meta_path} is not valid JSON ({err}); {hint}") from None
    if not isinstance(meta, dict):
        raise DatasetFileError(f"{meta_path} holds a JSON {type(meta).__name__}, not Minari's metadata (a JSON object); {hint}")
    main = data / "main_data.hdf5"
    if meta.get("data_format", "hdf5") == "hdf5":
        if not main.is_file():
            raise DatasetFileError(f"dataset {dataset_id!r} has no {main}; {hint}")
        import h5py

        try:
            with h5py.File(main, "r"):
                pass
        except OSError as err:
            raise DatasetFileError(f"{main} ({main.stat().st_size} bytes) is not a readable HDF5 file, truncated or corrupt ({_first_line(err)}); {hint}") from None
    try:
        return minari.load_dataset(dataset_id)
    except Exception as err:  # Minari raises many types (KeyError, ValueError, OSError...) for damaged files
        raise DatasetFileError(f"dataset {dataset_id!r} in {folder} cannot be loaded ({type(err).__name__}: {_first_line(err)}); {hint}") from None


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0][:200] if text else type(err).__name__


def check_writable(dataset_id: str, overwrite: bool) -> None:
    """Refuse, before any work, a malformed id or an existing dataset without ``overwrite``.

    Raises:
        ValueError: a malformed id.
        FileExistsError: the dataset exists and ``overwrite`` is False.
    """
    check_dataset_id(dataset_id)
    if dataset_exists(dataset_id) and not overwrite:
        raise FileExistsError(f"dataset {dataset_id!r} already exists; pass --overwrite to replace it")
    root = datasets_root()
    root.mkdir(parents=True, exist_ok=True)  # a read-only disk or a root under a file: an OSError now, not after hours
    probe = root / f"{TMP_PREFIX}{os.getpid()}-probe"
    probe.mkdir(exist_ok=True)
    probe.rmdir()


@contextlib.contextmanager
def _datasets_path(path: Path) -> Iterator[None]:
    """Point Minari at ``path`` for the duration of the block (Minari reads the variable each call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def write_minari_dataset(
    dataset_id: str,
    episodes: Sequence[Episode],
    *,
    env_id: str,
    eval_env_id: Optional[str],
    description: str,
    algorithm_name: str,
    code_permalink: str,
    generator: str,
    domain: str,
    config: dict[str, Any],
    summary: GenerationSummary,
    workers: int,
    extra_metadata: Optional[dict[str, Any]] = None,
    overwrite: bool = False,
) -> Path:
    """Write ``episodes`` as the Minari dataset ``dataset_id``, atomically.

    The dataset's metadata gets a ``dcmrl`` entry that every dcmrl dataset shares (``generator``,
    ``domain`` — what ``check`` and ``plot`` dispatch on —, the generator ``config``, its ``summary``,
    ``workers``, and that the rewards are all zero) plus the generator's ``extra_metadata``.

    The dataset is built in a temporary folder inside the datasets root and renamed into place once
    complete, so an interrupted write leaves no half-written dataset; an existing dataset is
    replaced only with ``overwrite=True`` (and only after the new one is complete).

    Returns:
        the dataset's folder.

    Raises:
        FileExistsError: the dataset exists and ``overwrite`` is False.
        ValueError: no episodes, or a malformed id.
    """
    import minari
    from minari.data_collector import EpisodeBuffer

    check_writable(dataset_id, overwrite)
    if not episodes:
        raise ValueError("no episodes to write")
    root = datasets_root()
    final = root / dataset_id
    remove_stale_tmp_dirs()
    check_free_space(root, episodes)
    tmp_root = root / f"{TMP_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp_root.mkdir(parents=True)
    try:
        buffers = [
            EpisodeBuffer(
                id=k,
                observations=ep.observations,
                actions=ep.actions,
                rewards=np.zeros(len(ep), dtype=np.float64),
                terminations=ep.terminations,
                truncations=ep.truncations,
                infos={},
            )
            for k, ep in enumerate(episodes)
        ]
        with _datasets_path(tmp_root), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"`author_email` is set to None")
            dataset = minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                env=env_id,
                eval_env=eval_env_id,
                algorithm_name=algorithm_name,
                author="dcmrl contributors",
                code_permalink=code_permalink,
                description=description,
            )
            dataset.storage.update_episode_metadata([ep.metadata for ep in episodes], list(range(len(episodes))))
            dcmrl = {
                "generator": generator,
                "domain": domain,
                "config": json.loads(json.dumps(config)),
                "rewards": "all zeros (task-agnostic data)",
                "summary": summary.as_dict(),
                "workers": workers,
                **(extra_metadata or {}),
            }
            dataset.storage.update_metadata({"dcmrl": dcmrl})
        final.parent.mkdir(parents=True, exist_ok=True)
        namespace_file = tmp_root / Path(dataset_id).parent / "namespace_metadata.json"
        if namespace_file.exists() and not (final.parent / "namespace_metadata.json").exists():
            shutil.copy2(namespace_file, final.parent / "namespace_metadata.json")
        _describe_namespace(final.parent / "namespace_metadata.json", Path(dataset_id).parent.as_posix())
        if final.exists():  # overwrite: move the old one aside first, drop it once the new one is in place
            old = tmp_root / "old"
            os.replace(final, old)
        os.replace(tmp_root / dataset_id, final)
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return final


#: what ``namespace_metadata.json`` of the project's namespace says (Minari leaves it ``{}``)
NAMESPACE_METADATA = {
    "display_name": "dcmrl",
    "description": (
        "Task-agnostic offline datasets of the dcmrl project (meta-RL with skills and task contexts): planner-driven "
        "point-maze episodes and scripted Franka-kitchen demonstrations, without rewards or task labels. Generated "
        "locally with dcmrl-datasets (no download)."
    ),
}


def generate_dataset(
    cfg: Any,
    dataset_id: str,
    generate: Callable[..., tuple[list[Episode], GenerationSummary]],
    extra_metadata: Callable[[list[Episode]], dict[str, Any]],
    *,
    workers: int,
    overwrite: bool,
    progress: bool,
    **about: Any,
) -> tuple[Path, GenerationSummary]:
    """Every generator's ``generate_*_dataset``: refuse an existing ``dataset_id`` before generating, generate
    the episodes of ``cfg`` (``generate(cfg, workers=, progress=)``), write them (:func:`write_minari_dataset`)
    with ``cfg``'s env ids and fields, the generator's ``about`` (``description``, ``algorithm_name``,
    ``code_permalink``, ``generator``, ``domain``) and ``extra_metadata(episodes)``; returns the folder and the summary.

    Raises:
        FileExistsError: ``dataset_id`` exists and ``overwrite`` is False (checked before generating).
    """
    check_writable(dataset_id, overwrite)
    episodes, summary = generate(cfg, workers=workers, progress=progress)
    path = write_minari_dataset(
        dataset_id,
        episodes,
        env_id=cfg.env_id,
        eval_env_id=cfg.eval_env_id,
        config=dataclasses.asdict(cfg),
        summary=summary,
        workers=workers,
        extra_metadata=extra_metadata(episodes),
        overwrite=overwrite,
        **about,
    )
    return path, summary


def _describe_namespace(path: Path, namespace: str) -> None:
    """Fill the ``dcmrl`` namespace's metadata when Minari left it empty (other namespaces are left alone)."""
    if namespace != "dcmrl":
        return
    try:
        current = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    except (json.JSONDecodeError, UnicodeDecodeError):
        current = {}
    if not current:
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(NAMESPACE_METADATA), encoding="utf-8")
        os.replace(tmp, path)


def check_free_space(root: Path, episodes: Sequence[Episode]) -> None:
    """Refuse, with an ``OSError(ENOSPC)`` naming ``root``, a write the disk has no room for.

    HDF5 does not fail cleanly on a full disk (error stacks, then a crash that leaves the temporary
    folder), so the size is checked first: the arrays' bytes (rewards as float64) and 10% plus 1 MB.
    """
    import errno

    need = sum(
        ep.observations.nbytes + ep.actions.nbytes + ep.terminations.nbytes + ep.truncations.nbytes + 8 * len(ep)
        for ep in episodes
    )
    need = int(need * 1.1) + (1 << 20)
    free = shutil.disk_usage(root).free
    if free < need:
        raise OSError(
            errno.ENOSPC, f"No space left on device: the dataset needs about {need / 1e6:.1f} MB, {free / 1e6:.1f} MB are free", str(root)
        )


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_tmp_dirs() -> None:
    """Remove temporary folders that a killed generator (its process gone) left in the datasets root."""
    for path in datasets_root().glob(f"{TMP_PREFIX}*"):
        pid = path.name[len(TMP_PREFIX) :].split("-")[0]
        if pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(path, ignore_errors=True)
