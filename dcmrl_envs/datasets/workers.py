"""Parallel, seed-per-episode generation of a dataset's episodes in worker processes.

:func:`generate_episodes` runs an episode function on worker processes (each built once by
``build``) and yields the episodes in index order; :func:`collect_episodes` keeps the shortest
prefix of indices that reaches a number of episodes or steps. Workers die with their parent, even
on ``kill -9`` (:func:`die_with_parent`), and leave Ctrl-C to it.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Optional

import numpy as np

if TYPE_CHECKING:
    from dcmrl_envs.datasets.common import Episode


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
