"""The run object every training command uses: the scaffolding that is the same for every method.

A training loop builds its models, then asks a :class:`Run` for everything around the algorithm::

    run = Run(out_dir, resume=resume, seed=seed)           # refuses an existing run unless resume
    ... check every input (skills, env, config) ...
    run.start(record, may_differ=("config.epochs",))        # checks a resumed run, writes config.json
    agent = Agent(..., run.gen)                             # draws from the run's generators
    state = run.resume_state(KEYS, map_location=dev)        # None on a fresh run; restores every RNG and the clock
    progress = run.log("progress.csv", FIELDS, key="epoch", done=epoch)
    envs = run.own([make_env(...) for _ in range(n)])       # closed by run.close()
    with run:                                               # closes envs, logs and the bar, even on an error
        for ...:
            ... the algorithm ...
            run.save(agent=agent.state_dict(), epoch=epoch) # adds both RNG states and the clock

What a run holds:

* ``run.gen`` (``torch.Generator``) and ``run.rng`` (``numpy.random.Generator``), both seeded with
  ``seed`` and saved in (restored from) every checkpoint;
* ``run.elapsed()`` / ``run.cpu_elapsed()``: wall and process CPU seconds over resumes;
* :func:`skills_record` and :func:`source_label`, the one way a run records its skills (and the
  run it starts from) in ``config.json``: ``pretrained:NAME`` verbatim, else an absolute path, plus
  the skills' sha256.

The Ctrl-C / SIGTERM line is written by the command line (:mod:`dcmrl_agent.common.interrupt`)
from the logs a run keeps; a loop does nothing for it.
"""

from __future__ import annotations

import io
import json
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Optional, TypeVar

import numpy as np
import torch

from dcmrl_agent.common.checkpoint import (
    CHECKPOINT_NAME,
    atomic_write_bytes,
    check_seed,
    load_checkpoint,
    numpy_rng_state,
    refuse_existing_run,
    save_checkpoint,
    set_numpy_rng_state,
    set_torch_rng_state,
    start_run,
    torch_rng_state,
)
from dcmrl_agent.common.config import to_dict
from dcmrl_agent.common.utils import CSVLog

#: what :meth:`Run.resume_state` always needs in a checkpoint (written by :meth:`Run.save`)
RNG_KEYS = ("numpy_rng", "torch_rng")
#: the largest env-reset seed a run draws (exclusive), as every loop has drawn them
SEED_HIGH = 2**31 - 1

_T = TypeVar("_T")


def source_label(path: str | os.PathLike[str]) -> str:
    """How a run directory another run starts from is recorded: ``pretrained:NAME`` verbatim, else its absolute path."""
    from dcmrl_agent.pretrained import run_dir_label

    return run_dir_label(path)


def skills_record(skills_dir: str | os.PathLike[str]) -> dict[str, str]:
    """The ``skills`` and ``skills_sha256`` entries of a ``config.json``, the same for every method.

    ``skills`` keeps ``pretrained:NAME`` (portable across installs; a run folder is recorded by its
    absolute path); ``skills_sha256`` identifies the skills by content wherever they are moved.
    """
    from dcmrl_agent.skills.model import skills_digest

    return {"skills": source_label(skills_dir), "skills_sha256": skills_digest(skills_dir)}


def adapt_record(
    stage: str, method: str, meta_dir: str, env_id: str, task: int, seed: int, config: Any, env_kwargs: Optional[Mapping[str, Any]]
) -> dict[str, Any]:
    """What ``config.json`` of a target-task run holds (checked on resume); the meta-training run through
    :func:`source_label` (``pretrained:NAME`` kept)."""
    return {
        "stage": stage, "method": method, "meta": source_label(meta_dir), "env": env_id, "task": task,
        "seed": seed, "config": to_dict(config), **({"env_kwargs": dict(env_kwargs)} if env_kwargs else {}),
    }  # fmt: skip


def env_seeds(rng: np.random.Generator, n: int) -> list[int]:
    """``n`` env-reset seeds drawn from ``rng`` (the draw every loop makes before a lockstep batch)."""
    return rng.integers(0, SEED_HIGH, size=n).tolist()


def stop_epoch(total: int, max_epochs: Optional[int]) -> int:
    """Where a run stops this time: ``total``, or ``max_epochs`` (``--stop-after``) when smaller."""
    return total if max_epochs is None else min(total, max_epochs)


@dataclass(frozen=True)
class EpochsResult:
    """What an epoch-wise training returns (meta-training, PEARL's, MTRL's): its folder, the epoch it stopped
    at, the epochs it is set to run, and its last progress row."""

    out_dir: str
    epoch: int
    total_epochs: int
    last_row: dict[str, Any] = field(default_factory=dict)


def end_epoch(progress: CSVLog, bar: Any, row: dict[str, Any], epoch: int, stop_at: int, checkpoint_every: int, **postfix: str) -> bool:
    """An epoch-wise training's end of an epoch: its progress ``row`` written, the bar moved on (showing
    ``postfix``); whether the epoch's checkpoint is due (every ``checkpoint_every`` epochs, and at ``stop_at``)."""
    progress.write(row)
    bar.update(1)
    bar.set_postfix(**postfix)
    return epoch % checkpoint_every == 0 or epoch == stop_at


def mean_of(values: Iterable[float]) -> float:
    """The mean of ``values`` as a float, NaN when there are none (an empty mode of a progress row)."""
    vals = [float(v) for v in values]
    return float(np.mean(vals)) if vals else float("nan")


class Run:
    """One training command's run directory: refuse / start / resume, ``config.json``, checkpoints, logs, envs.

    Args:
        out_dir: the run directory (created by :meth:`start`, not before).
        resume: continue the run in ``out_dir`` from its checkpoint. Without it a run with a
            checkpoint there is refused; with it, nothing to resume is an error (never a fresh start).
        seed: seeds ``gen`` and ``rng``.

    Raises:
        FileExistsError, FileNotFoundError, CheckpointError, NotADirectoryError, ValueError: as
            :func:`~dcmrl_agent.common.checkpoint.refuse_existing_run` (``pretrained:NAME`` is read-only).
    """

    def __init__(self, out_dir: str | os.PathLike[str], resume: bool = False, seed: int = 0) -> None:
        self.out_dir = os.fspath(out_dir)
        self.seed = check_seed(seed)
        self.has_run = refuse_existing_run(self.out_dir, resume)
        self.checkpoint_path = os.path.join(self.out_dir, CHECKPOINT_NAME)
        self.gen = torch.Generator().manual_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        self.changed: list[str] = []
        self._owned: list[Any] = []
        self._wall0 = time.perf_counter()
        self._cpu0 = time.process_time()

    # ---------------------------------------------------------------------------- start / resume
    def start(self, record: Mapping[str, Any], may_differ: Sequence[str] = ()) -> list[str]:
        """Check a resumed run against ``record`` (its ``config.json``), then write ``config.json``.

        Call it once every input is checked: the run directory is created here. Returns the keys of
        ``may_differ`` that differ from the resumed run's (also kept as ``self.changed``).
        """
        self.changed = start_run(self.out_dir, record, self.has_run, may_differ)
        return self.changed

    def resume_state(
        self, required_keys: Iterable[str] = (), map_location: Optional[str | torch.device] = "cpu", rngs: bool = True
    ) -> Optional[dict[str, Any]]:
        """The checkpoint of the run being resumed (``None`` for a fresh run), with the RNGs and the clock restored from it.

        Call it after the models are built (their initialisation draws from ``gen``), before the loop.
        ``rngs=False``: a loop whose learner keeps its own generators in its state (SPiRL's
        :func:`~dcmrl_agent.rl.sac.learn`, SB3's SAC) saves the checkpoint itself; only the state is read.
        """
        if not (self.has_run and os.path.exists(self.checkpoint_path)):
            return None
        if not rngs:
            return load_checkpoint(self.checkpoint_path, list(required_keys), map_location=map_location)
        state = load_checkpoint(self.checkpoint_path, [*required_keys, *RNG_KEYS], map_location=map_location)
        set_numpy_rng_state(self.rng, state["numpy_rng"])
        set_torch_rng_state(self.gen, state["torch_rng"])
        elapsed = float(state.get("elapsed", 0.0))
        self._wall0 = time.perf_counter() - elapsed
        self._cpu0 = time.process_time() - float(state.get("cpu_elapsed", elapsed))  # older checkpoints: their wall time
        return state

    def save(self, **state: Any) -> None:
        """Write ``checkpoint.pt`` atomically: ``state`` plus both RNG states and the clock (``elapsed``, ``cpu_elapsed``)."""
        save_checkpoint(
            self.checkpoint_path,
            {
                **state,
                "numpy_rng": numpy_rng_state(self.rng),
                "torch_rng": torch_rng_state(self.gen),
                "elapsed": self.elapsed(),
                "cpu_elapsed": self.cpu_elapsed(),
            },
        )

    # ---------------------------------------------------------------------------------- clock, seeds
    def elapsed(self) -> float:
        """Wall seconds of the run so far, over resumes."""
        return time.perf_counter() - self._wall0

    def cpu_elapsed(self) -> float:
        """Process CPU seconds of the run so far, over resumes."""
        return time.process_time() - self._cpu0

    def env_seeds(self, n: int) -> list[int]:
        """``n`` env-reset seeds from ``rng`` (:func:`env_seeds`)."""
        return env_seeds(self.rng, n)

    # ----------------------------------------------------------------------------- logs, envs, bar
    def log(
        self, name: str, fields: Sequence[str], key: str, done: int, tensorboard: Optional[str] = None, required: bool = True
    ) -> CSVLog:
        """A per-row log ``out_dir/name`` (:class:`~dcmrl_agent.common.utils.CSVLog`) keeping the rows up to ``done``.

        ``done`` is the checkpoint's value of ``key`` (0 on a fresh run: a new file; for ``episode``
        logs numbered from 0, pass the number of episodes done). Closed by :meth:`close`.
        """
        if key == "episode":
            truncate = done - 1
        else:
            truncate = done if done else -1
        return self.own(
            CSVLog(os.path.join(self.out_dir, name), fields, truncate_after=truncate, key=key, tensorboard=tensorboard,
                   required=required, consecutive=key in ("epoch", "episode"))  # one row per epoch / episode
        )

    def progress_bar(self, total: int, initial: int, desc: str, unit: str, enabled: bool = True) -> Any:
        """A tqdm bar (closed by :meth:`close`)."""
        from tqdm.auto import tqdm

        return self.own(tqdm(total=total, initial=initial, disable=not enabled, desc=desc, unit=unit))

    def own(self, thing: _T) -> _T:
        """Have :meth:`close` close ``thing`` (an env, a list of envs, an ``EnvPool``, a log, a bar); returns it."""
        self._owned.append(thing)
        return thing

    def fixed_context(
        self, state: Optional[Mapping[str, Any]], cond: Sequence[Any], infer: Callable[[], torch.Tensor], dim: int,
        device: str | torch.device,
    ) -> torch.Tensor:  # fmt: skip
        """A meta-test's task context, written to ``context.json``: the checkpoint's when resuming (``state``), else
        ``infer()`` when the conditioning episodes ``cond`` have a transition, else zeros of size ``dim``."""
        if state is not None:
            context = state["context"].to(device)
        elif cond and sum(e.high_level_steps for e in cond) > 0:
            context = infer()
        else:
            context = torch.zeros(dim, device=device)
        self.write_json("context.json", {"context": context.tolist()})
        return context

    def finetune_episodes(
        self, log: EpisodeLog, n_cond: int, episodes: int, checkpoint_every: int, desc: str, progress_bar: bool,
        checkpoint: Callable[[], None],
    ) -> Iterator[int]:  # fmt: skip
        """The indices of a meta-test's episodes after its ``n_cond`` conditioning ones that are still to run (a
        resumed run goes on after those ``log`` holds), under a progress bar; after every ``checkpoint_every``-th
        episode and the last, ``checkpoint()``."""
        n_done = log.episode - n_cond
        bar = self.progress_bar(episodes, n_done, desc, "episode", progress_bar)
        for i in range(n_done, episodes):
            yield i
            if (i + 1) % checkpoint_every == 0 or i + 1 == episodes:
                checkpoint()
            bar.update(1)

    def write_json(self, name: str, data: Mapping[str, Any]) -> None:
        """Write ``out_dir/name`` (JSON) atomically."""
        atomic_write_bytes(os.path.join(self.out_dir, name), (json.dumps(dict(data)) + "\n").encode())

    def write_npz(self, name: str, arrays: Mapping[str, np.ndarray]) -> None:
        """Write ``out_dir/name`` (compressed ``.npz``) atomically; nothing when ``arrays`` is empty."""
        if not arrays:
            return
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write_bytes(os.path.join(self.out_dir, name), buf.getvalue())

    def close(self) -> None:
        """Close everything :meth:`own` was given, most recent first (each at most once), and release
        the run folder's writer lock."""
        from dcmrl_agent.common.locks import release_run_lock

        try:
            while self._owned:
                thing = self._owned.pop()
                for item in thing if isinstance(thing, list) else [thing]:
                    item.close()
        finally:  # last: no other writer may start while the logs are still being closed
            release_run_lock(self.out_dir)

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class EpisodeLog:
    """``episodes.csv`` of a target-task run, with every episode's success and (maze) its trajectory.

    The columns are the shared schema (:func:`~dcmrl_agent.common.utils.episode_fields`) plus
    ``conditioning`` (1 for a conditioning episode); ``env_steps`` counts low-level steps from the first
    episode on. In the maze each episode's positions (every ``trajectory_every``-th step, then the
    last) are kept for ``trajectories.npz`` (key ``episode_<n>``).

    Args:
        run: the run (the log is closed with it).
        env_id: the target env (a kitchen env adds ``subtasks``).
        state: the checkpoint being resumed (its ``episode``, ``env_steps``, ``successes``, ``trajectories``).
        tensorboard: also write the rows as TensorBoard scalars to this directory.
    """

    def __init__(
        self, run: Run, env_id: str, keep_trajectories: bool, trajectory_every: int = 1,
        state: Optional[Mapping[str, Any]] = None, tensorboard: Optional[str] = None,
    ) -> None:  # fmt: skip
        from dcmrl_agent.common.utils import episode_fields

        self.fields = episode_fields(env_id, ("conditioning",))
        self.keep_trajectories, self.trajectory_every = keep_trajectories, trajectory_every
        self.episode = self.env_steps = 0  # episodes written so far (conditioning and later), their low-level steps
        self.successes: list[bool] = []  # every episode's, conditioning ones first
        self.trajectories: dict[str, np.ndarray] = {}
        if state is not None:
            self.episode, self.env_steps = int(state["episode"]), int(state["env_steps"])
            self.trajectories = {k: v.numpy() for k, v in state["trajectories"].items()}
            if "successes" in state:
                self.successes = [bool(x) for x in state["successes"].tolist()]
        self.log = run.log("episodes.csv", self.fields, "episode", self.episode, tensorboard)

    def write(self, ep: Any, conditioning: bool) -> None:
        """Log one finished episode (an :class:`~dcmrl_agent.common.collect.EpisodeResult`)."""
        from dcmrl_agent.common.utils import episode_row

        self.env_steps += ep.length
        self.log.write(episode_row(self.fields, self.episode, self.env_steps, ep.ret, ep.success, ep.info, conditioning=int(conditioning)))
        self.successes.append(bool(ep.success))
        if self.keep_trajectories and ep.high_level_steps:
            self.trajectories[f"episode_{self.episode}"] = np.concatenate([ep.obs[:: self.trajectory_every, :2], ep.next_obs[-1:, :2]])
        self.episode += 1

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps of the log (restored by passing it back as ``state``)."""
        return {
            "episode": self.episode, "env_steps": self.env_steps, "successes": torch.tensor(self.successes, dtype=torch.bool),
            "trajectories": {k: torch.from_numpy(v) for k, v in self.trajectories.items()},
        }  # fmt: skip

    def success_rate(self, first: int, last: Optional[int] = None) -> float:
        """The mean success of episodes ``first:last`` (NaN when there are none)."""
        return mean_of(self.successes[first:last])
