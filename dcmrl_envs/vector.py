"""Vector envs whose copies run different tasks: per-copy task streams and per-copy pinned tasks.

``gym.make_vec(id, num_envs=n, task_seed=7)`` hands every copy the same keyword arguments, so every
copy draws the same task sequence. :func:`make_vec` gives copy ``i`` a task seed of its own, derived
from ``task_seed`` and ``i`` (``numpy.random.SeedSequence([task_seed, i])``), or pins copy ``i`` to
``tasks[i]``::

    import dcmrl_envs
    envs = dcmrl_envs.make_vec("DCMRLMaze-train-v0", num_envs=4, task_seed=7)   # 4 distinct task streams
    envs = dcmrl_envs.make_vec("DCMRLMaze-target-v0", num_envs=3, tasks=[0, 1, 2])  # copy i runs task i

An existing vector env pins per copy with ``envs.set_attr("pinned_task", [0, 1, 2])``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Optional

import gymnasium as gym
import numpy as np

from dcmrl_envs.tasks import check_task_seed


def copy_task_seed(task_seed: int, index: int) -> int:
    """The task seed of copy ``index`` of a vector env made with ``task_seed``."""
    return int(np.random.SeedSequence([int(task_seed), int(index)]).generate_state(1)[0])


def _make_copy(env_id: str, kwargs: dict[str, Any], task: Any) -> gym.Env:
    import dcmrl_envs  # noqa: F401  (registers the ids in a worker process)

    env = gym.make(env_id, **kwargs)
    if task is not None:
        env.unwrapped.set_task(task)  # type: ignore[attr-defined]
    return env


def make_vec(
    env_id: str,
    num_envs: int,
    *,
    task_seed: Optional[int] = None,
    tasks: Optional[Sequence[Any]] = None,
    vectorization_mode: str = "sync",
    vector_kwargs: Optional[dict[str, Any]] = None,
    **env_kwargs: Any,
) -> gym.vector.VectorEnv:
    """A vector env of ``num_envs`` copies of ``env_id`` with per-copy tasks (see the module docstring).

    Args:
        task_seed: copy ``i`` is built with ``task_seed=copy_task_seed(task_seed, i)``: its own task
            stream, the same for the same ``task_seed`` whatever the physics seed.
        tasks: one task (id or task dataclass) per copy, pinned with ``set_task`` (``None`` entries
            draw tasks).
        vectorization_mode: ``"sync"`` or ``"async"`` (Gymnasium's vector envs).
        vector_kwargs: passed to the vector env's constructor.
        env_kwargs: passed to ``gym.make`` for every copy.

    Raises:
        ValueError: ``num_envs`` < 1, ``tasks`` of another length, a bad ``task_seed`` or mode.
    """
    import functools

    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    if tasks is not None and len(tasks) != num_envs:
        raise ValueError(f"tasks must have one entry per copy ({num_envs}), got {len(tasks)}")
    if vectorization_mode not in ("sync", "async"):
        raise ValueError(f"vectorization_mode must be 'sync' or 'async', got {vectorization_mode!r}")
    seed = check_task_seed(task_seed)
    fns = []
    for i in range(num_envs):
        kwargs = dict(env_kwargs)
        if seed is not None:
            kwargs["task_seed"] = copy_task_seed(seed, i)
        fns.append(functools.partial(_make_copy, env_id, kwargs, None if tasks is None else tasks[i]))
    cls = gym.vector.SyncVectorEnv if vectorization_mode == "sync" else gym.vector.AsyncVectorEnv
    return cls(fns, **(vector_kwargs or {}))
