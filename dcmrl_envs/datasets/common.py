"""What every dcmrl dataset generator shares: parallel, seed-per-episode generation and atomic Minari writes.

Generators describe one episode as a :class:`Episode` (whole arrays, built without Minari's
``DataCollector``, so writing needs only ``minari[hdf5]``, not jax) and let
:func:`generate_episodes` run them in worker processes; :func:`write_minari_dataset` writes the
result into a temporary folder and moves it into ``MINARI_DATASETS_PATH`` only when complete.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import itertools
import json
import multiprocessing as mp
import os
import shutil
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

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


def die_with_parent() -> None:
    """Make this (worker) process exit when its parent dies, even by ``kill -9``.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; elsewhere a daemon thread polls ``os.getppid()``.
    Either way a parent that died before this call is noticed at once.
    """
    import signal
    import sys
    import threading

    parent = mp.parent_process()
    parent_pid = parent.pid if parent is not None else os.getppid()
    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:  # the parent is already gone
        os._exit(1)
    if not armed:

        def watch() -> None:
            while True:
                time.sleep(1.0)
                if os.getppid() != parent_pid:
                    os._exit(1)

        threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _worker_init(build: Callable[[], Any]) -> None:
    global _WORKER_STATE  # one per worker process, built once by its initializer
    die_with_parent()
    from dcmrl_envs.argtypes import ignore_interrupts_in_worker

    ignore_interrupts_in_worker()  # Ctrl-C is the parent's: the workers print nothing
    _WORKER_STATE = build()


_WORKER_STATE: Any = None


def _worker_run(args: tuple[Callable[[Any, int], Optional[Episode]], int]) -> tuple[int, Optional[Episode]]:
    make_episode, index = args
    return index, make_episode(_WORKER_STATE, index)


def generate_episodes(
    build: Callable[[], Any],
    make_episode: Callable[[Any, int], Optional[Episode]],
    indices: Iterable[int],
    workers: int = 1,
) -> Iterator[tuple[int, Optional[Episode]]]:
    """Yield ``(index, episode)`` for every index, in index order; ``indices`` may be endless.

    ``build()`` makes the per-process state (an env, say) once; ``make_episode(state, index)`` must
    draw all its randomness from :func:`episode_rng` so that the result does not depend on the
    number of workers. It may return ``None`` to drop an episode (too short, say). Both must be
    picklable (module-level functions or ``functools.partial`` of them). With several workers, one
    process pool serves the whole iteration and a bounded window of episodes is in flight; closing
    the iterator early cancels the rest.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        state = build()
        for i in indices:
            yield i, make_episode(state, i)
        return
    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init, initargs=(build,))
    pending: collections.deque = collections.deque()
    source = iter(indices)
    try:
        for i in itertools.islice(source, 16 * workers):
            pending.append(pool.submit(_worker_run, (make_episode, i)))
        while pending:
            yield pending.popleft().result()
            for i in itertools.islice(source, 1):
                pending.append(pool.submit(_worker_run, (make_episode, i)))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


@dataclass
class GenerationSummary:
    """What a generator run produced; printed by the CLI and stored in the dataset's metadata."""

    episodes: int
    steps: int
    success_rate: float
    dropped: int
    seconds: float

    @property
    def steps_per_second(self) -> float:
        return self.steps / max(self.seconds, 1e-9)

    def as_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "steps_per_second": self.steps_per_second}


def collect_episodes(
    build: Callable[[], Any],
    make_episode: Callable[[Any, int], Optional[Episode]],
    *,
    episodes: Optional[int] = None,
    steps: Optional[int] = None,
    workers: int = 1,
    success_key: str,
    desc: str,
    progress: bool = True,
) -> tuple[list[Episode], GenerationSummary]:
    """Generate episodes 0, 1, 2, ... until ``episodes`` are kept or at least ``steps`` steps.

    Episodes arrive in index order, so the kept set is the shortest prefix of indices that reaches
    the target, whatever the number of workers. ``success_key`` names the boolean entry of each
    episode's metadata that counts as success in the summary.
    """
    from tqdm.auto import tqdm

    if (episodes is None) == (steps is None):
        raise ValueError("give exactly one of episodes and steps")
    by_episodes = episodes is not None
    target = int(episodes if by_episodes else steps)  # type: ignore[arg-type]
    kept: list[Episode] = []
    n_steps = dropped = 0
    t0 = time.perf_counter()
    with tqdm(total=target, unit="episode" if by_episodes else "step", desc=desc, disable=not progress, dynamic_ncols=True) as bar:
        stream = generate_episodes(build, make_episode, itertools.count(), workers)
        try:
            for _, episode in stream:
                if episode is None:
                    dropped += 1
                    continue
                kept.append(episode)
                n_steps += len(episode)
                bar.update(1 if by_episodes else len(episode))
                if (len(kept) if by_episodes else n_steps) >= target:
                    break
        finally:
            stream.close()
    success = float(np.mean([bool(ep.metadata[success_key]) for ep in kept]))
    summary = GenerationSummary(
        episodes=len(kept), steps=n_steps, success_rate=success, dropped=dropped, seconds=time.perf_counter() - t0
    )
    return kept, summary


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
