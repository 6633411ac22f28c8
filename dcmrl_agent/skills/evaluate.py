"""Evidence that pre-trained skills are real: maze coverage of prior-driven skills vs random actions.

:func:`evaluate_skills` rolls out ``episodes`` episodes of ``steps`` low-level steps each in a maze
env, twice from the same starts (episode ``i`` of both sets resets the env with the same seed):

* **prior skills**: at every high-level step a latent ``z ~ p(z | s)`` is drawn from the learned
  skill prior and run for ``horizon`` low-level steps by the closed-loop skill policy, through
  :class:`~dcmrl_agent.skills.skill_env.SkillEnv` (the wrapper every high-level learner uses);
* **random**: uniform random actions in the env's action box, one per low-level step.

Goal termination is switched off (the env is built with a vanishing ``success_radius``), so every
episode runs its full ``steps`` and the two sets are compared at equal low-level budgets. The
coverage of a set is the fraction of the layout's free cells that any of its episodes visited
(the cell of every low-level position counts); the per-episode coverage is the same fraction for
each episode alone. Results go to ``coverage.json``; ``coverage.png`` shows the trajectories and
the visit-count maps of both sets side by side.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Generic, NamedTuple, Optional, SupportsFloat, TypeVar

import gymnasium as gym
import numpy as np
import torch

from dcmrl_agent.common.checkpoint import CheckpointError, atomic_write_bytes, load_config_json
from dcmrl_agent.common.nets import rsample
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.pretrained import run_dir_label
from dcmrl_agent.skills.model import STAGE as SKILL_STAGE
from dcmrl_agent.skills.model import SkillModel, load_skill_model
from dcmrl_agent.skills.skill_env import SkillEnv, TorchSkillPolicy

JSON_NAME = "coverage.json"
PNG_NAME = "coverage.png"
#: success radius that makes goal termination practically impossible (coverage runs ignore goals)
_NO_GOAL_RADIUS = 1e-9
_T = TypeVar("_T")
_S = TypeVar("_S")


class _PositionRecorder(gym.Wrapper):
    """Records the ``(x, y)`` of every observation since the last reset (first two entries)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.positions: list[np.ndarray] = []

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.positions = [np.asarray(obs[:2], dtype=np.float64).copy()]
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.positions.append(np.asarray(obs[:2], dtype=np.float64).copy())
        return obs, reward, terminated, truncated, info

    def trajectory(self) -> np.ndarray:
        """``(T + 1, 2)`` positions of the current episode."""
        return np.stack(self.positions)


@dataclass(frozen=True)
class CoverageStats:
    """Visited-cell coverage of a set of episodes."""

    #: fraction of the layout's free cells visited by any episode
    coverage: float
    #: number of free cells visited by any episode
    cells_visited: int
    #: mean and standard deviation over episodes of each episode's own coverage
    per_episode_mean: float
    per_episode_std: float
    #: each episode's coverage
    per_episode: list[float]
    #: mean over episodes of the largest distance from the episode's start position
    mean_max_distance: float
    #: low-level steps per episode
    steps: int


def visit_counts(positions: np.ndarray, layout: np.ndarray) -> np.ndarray:
    """``(h, w)`` visits per cell of the task-frame ``positions (T, 2)`` (cell (i, j) spans i +- 0.5)."""
    h, w = layout.shape
    cells = np.floor(np.asarray(positions, dtype=np.float64) + 0.5).astype(int)
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
    counts = np.zeros((h, w), dtype=np.int64)
    np.add.at(counts, (cells[inside, 0], cells[inside, 1]), 1)
    return counts


def coverage_stats(trajectories: list[np.ndarray], layout: np.ndarray) -> tuple[CoverageStats, np.ndarray]:
    """Coverage numbers of ``trajectories`` (each ``(T + 1, 2)``) and their summed visit counts ``(h, w)``."""
    free = np.asarray(layout) == 0
    n_free = int(free.sum())
    total = np.zeros(layout.shape, dtype=np.int64)
    per_episode = []
    for traj in trajectories:
        counts = visit_counts(traj, layout)
        total += counts
        per_episode.append(int(((counts > 0) & free).sum()) / n_free)
    visited = int(((total > 0) & free).sum())
    max_dist = [float(np.linalg.norm(t - t[0], axis=1).max()) for t in trajectories]
    stats = CoverageStats(
        coverage=visited / n_free,
        cells_visited=visited,
        per_episode_mean=float(np.mean(per_episode)),
        per_episode_std=float(np.std(per_episode)),
        per_episode=per_episode,
        mean_max_distance=float(np.mean(max_dist)),
        steps=int(len(trajectories[0]) - 1) if trajectories else 0,
    )
    return stats, total


def make_coverage_env(env_id: str, steps: int) -> gym.Env:
    """The maze env ``env_id`` with a ``steps`` time limit and goal termination switched off.

    Raises:
        ValueError: ``env_id`` is not a maze env (it has no ``layout``).
    """
    import dcmrl_envs  # noqa: F401  (registers the ids)

    try:
        env = gym.make(env_id, max_episode_steps=steps, success_radius=_NO_GOAL_RADIUS)
    except TypeError as err:  # an env without success_radius: not a dcmrl maze
        raise ValueError(f"{env_id!r} is not a dcmrl maze env (skill coverage needs a maze layout): {err}") from err
    if getattr(env.unwrapped, "layout", None) is None:
        env.close()
        raise ValueError(f"{env_id!r} has no maze layout; skill coverage is defined for maze envs only")
    return env


def default_steps(env_id: str) -> int:
    """The registered time limit of ``env_id`` (2000 for the maze ids), or 2000 if it has none."""
    import dcmrl_envs  # noqa: F401

    spec = gym.spec(env_id)
    return int(spec.max_episode_steps) if spec.max_episode_steps else 2000


def run_label(run_dir: str | os.PathLike[str]) -> str:
    """A short name of a run folder for plot titles (its parent's name for a benchmark stage's ``run``)."""
    path = os.path.abspath(os.fspath(run_dir))
    name = os.path.basename(path)
    return os.path.basename(os.path.dirname(path)) if name == "run" else name


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The reset seed of each episode (shared by both sets, so they start from the same states)."""
    return [int(s) for s in np.random.SeedSequence([seed, 0xC0FE]).generate_state(episodes)]


def prior_latents(model: SkillModel, device: torch.device, generator: torch.Generator) -> Callable[[np.ndarray], np.ndarray]:
    """``obs -> z``: a skill latent ``z ~ p(z | obs)`` from the learned prior, noise drawn from ``generator``."""

    def sample(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            mean, log_std = model.prior_dist(torch.as_tensor(obs, dtype=torch.float32, device=device)[None])
        return rsample(mean.cpu(), log_std.cpu(), generator)[0].numpy()

    return sample


def uniform_actions(space: gym.spaces.Box, seed: int) -> Callable[[Any], np.ndarray]:
    """``obs -> action``: uniform random actions in ``space`` from a ``numpy`` generator seeded by ``seed``."""
    rng = np.random.default_rng([seed, 0xAC7])
    low, high = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
    return lambda _obs: rng.uniform(low, high).astype(np.float32)


def result_paths(
    out_dir: str | os.PathLike[str], names: tuple[str, str], episodes: int, steps: int, overwrite: bool
) -> tuple[str, str]:
    """The two result files under ``out_dir``, after checking the common arguments of an evaluation.

    Raises:
        ValueError: ``episodes < 1`` or ``steps < 0``.
        FileExistsError: either file exists and ``overwrite`` is False.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if steps < 0:
        raise ValueError(f"steps must be >= 0 (0 = the env's time limit), got {steps}")
    out_dir = os.fspath(out_dir)
    paths = (os.path.join(out_dir, names[0]), os.path.join(out_dir, names[1]))
    if not overwrite and any(os.path.exists(p) for p in paths):
        raise FileExistsError(f"{out_dir!r} already holds {names[0]} / {names[1]}; pass --overwrite or pick another --out")
    return paths


def load_skills_for(
    skills_dir: str | os.PathLike[str], domain: str, purpose: str, env: gym.Env, env_id: str, device: torch.device
) -> tuple[SkillModel, Any]:
    """The skill model of ``skills_dir``, checked to be of ``domain`` and to fit ``env``'s spaces.

    Raises:
        CheckpointError: not a skill run (or an unusable checkpoint), skills of another domain
            (checked before loading: their networks have other shapes), or other dimensions than ``env``.
    """
    record = load_config_json(skills_dir)
    found = record.get("config", {}).get("domain") if record.get("stage") == SKILL_STAGE else domain
    if found != domain:
        raise CheckpointError(f"{os.fspath(skills_dir)!r} holds {found!r} skills; {purpose} needs {domain} skills")
    model, cfg = load_skill_model(skills_dir, device)  # raises if it is not a skill run
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    if obs_shape != (cfg.obs_dim,) or act_shape != (cfg.action_dim,):
        raise CheckpointError(
            f"skills in {os.fspath(skills_dir)!r} take observations ({cfg.obs_dim},) and actions ({cfg.action_dim},); "
            f"{env_id} has {obs_shape} and {act_shape}"
        )
    return model, cfg


class EvaluationStart(NamedTuple):
    """What every skill evaluation starts from (:func:`start_evaluation`)."""

    json_path: str
    png_path: str
    steps: int
    device: torch.device
    model: SkillModel
    config: Any


def start_evaluation(
    skills_dir: str | os.PathLike[str], env_id: str, out_dir: str | os.PathLike[str], names: tuple[str, str], episodes: int,
    steps: int, overwrite: bool, device: str | torch.device, probe: Callable[[str, int], gym.Env], domain: str, purpose: str,
) -> EvaluationStart:  # fmt: skip
    """The checked arguments and result paths (:func:`result_paths`), the steps (0: the env's time limit), the
    device, and the skill model checked against ``probe(env_id, steps)`` (:func:`load_skills_for`, the probe closed)."""
    json_path, png_path = result_paths(out_dir, names, episodes, steps, overwrite)
    steps = steps or default_steps(env_id)
    dev = resolve_device(device)
    env = probe(env_id, steps)
    try:
        model, cfg = load_skills_for(skills_dir, domain, purpose, env, env_id, dev)
    finally:
        env.close()
    return EvaluationStart(json_path, png_path, steps, dev, model, cfg)


def write_evaluation(start: EvaluationStart, skills_dir: str | os.PathLike[str], env_id: str, episodes: int, seed: int,
                     latent_bound: float, **results: Any) -> None:  # fmt: skip
    """The evaluation's JSON: what every one records (the run, env, episodes, steps, seed, skill horizon and latent
    bound), then its ``results``; written atomically."""
    result = {
        "skills": run_dir_label(skills_dir), "env": env_id, "episodes": episodes, "steps": start.steps, "seed": seed,
        "horizon": start.config.horizon, "latent_bound": latent_bound, **results,
    }  # fmt: skip
    atomic_write_bytes(start.json_path, (json.dumps(result, indent=2) + "\n").encode())


def save_png(fig: Any, path: str | os.PathLike[str]) -> str:
    """Lay a matplotlib figure out, save it as a PNG atomically (written in memory, then renamed into place) and close it."""
    from dcmrl_envs.maze.plot import pyplot

    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    pyplot().close(fig)
    atomic_write_bytes(path, buffer.getvalue())
    return os.fspath(path)


def run_episodes(env: gym.Env, seeds: list[int], act: Callable[[np.ndarray], np.ndarray], outcome: Callable[[dict[str, Any]], _T]) -> list[_T]:
    """One episode per reset seed, ``act(obs) -> action`` choosing every step; each episode's ``outcome(last info)``."""
    out = []
    for reset_seed in seeds:
        obs, info = env.reset(seed=reset_seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(act(obs))
            done = terminated or truncated
        out.append(outcome(info))
    return out


def prior_skill_episodes(
    model: SkillModel, env: gym.Env, episodes: int, seed: int, latent_bound: float, device: torch.device,
    outcome: Callable[[dict[str, Any]], _T],
) -> list[_T]:  # fmt: skip
    """Episodes of ``env`` (closed after them) driven by skills ``z ~ p(z | s)`` through :class:`SkillEnv`; each
    episode's ``outcome``. The latents are drawn from a ``torch.Generator`` seeded with ``seed``."""
    cfg = model.config
    skill_env = SkillEnv(env, TorchSkillPolicy(model, device), cfg.latent_dim, cfg.horizon, latent_bound)
    try:
        return run_episodes(skill_env, episode_seeds(seed, episodes), prior_latents(model, device, torch.Generator().manual_seed(seed)), outcome)
    finally:
        skill_env.close()


def random_episodes(env: gym.Env, episodes: int, seed: int, outcome: Callable[[dict[str, Any]], _T]) -> list[_T]:
    """Episodes of ``env`` (closed after them) of uniform random actions in its action box (``numpy`` generator
    from ``seed``); each episode's ``outcome``."""
    try:
        return run_episodes(env, episode_seeds(seed, episodes), uniform_actions(env.action_space, seed), outcome)
    finally:
        env.close()


def rollout_prior_skills(
    model: SkillModel,
    env_id: str,
    episodes: int,
    steps: int,
    seed: int,
    latent_bound: float = 4.0,
    device: str | torch.device = "cpu",
) -> list[np.ndarray]:
    """Episodes driven by skills ``z ~ p(z | s)`` through :class:`SkillEnv`; returns each ``(steps + 1, 2)`` path.

    The latents are drawn from a ``torch.Generator`` seeded with ``seed``.
    """
    recorder = _PositionRecorder(make_coverage_env(env_id, steps))
    return prior_skill_episodes(model, recorder, episodes, seed, latent_bound, torch.device(device), lambda _: recorder.trajectory())


def rollout_random(env_id: str, episodes: int, steps: int, seed: int) -> list[np.ndarray]:
    """Episodes of uniform random actions in the env's action box (``numpy`` generator from ``seed``)."""
    recorder = _PositionRecorder(make_coverage_env(env_id, steps))
    return random_episodes(recorder, episodes, seed, lambda _: recorder.trajectory())


def plot_coverage(
    layout: np.ndarray,
    sets: dict[str, tuple[list[np.ndarray], np.ndarray, CoverageStats]],
    title: str,
    path: str | os.PathLike[str],
    max_trajectories: int = 20,
) -> str:
    """Draw, per set (one row each), its trajectories and its visit-count map; save a PNG to ``path``."""
    from dcmrl_envs.maze.plot import draw_layout, pyplot

    plt = pyplot()
    h, w = layout.shape
    fig, axes = plt.subplots(len(sets), 2, figsize=(11, 5.2 * len(sets)), squeeze=False)
    vmax = max(float(np.log10(1 + counts.max())) for _, counts, _ in sets.values())
    for row, (name, (paths, counts, stats)) in zip(axes, sets.items()):
        ax_t, ax_c = row
        draw_layout(ax_t, layout)
        for p in paths[:max_trajectories]:
            ax_t.plot(p[:, 0], p[:, 1], lw=0.7, alpha=0.8)
        if paths:
            ax_t.scatter([paths[0][0, 0]], [paths[0][0, 1]], marker="*", s=160, c="gold", edgecolors="black", zorder=4)
        ax_t.set_title(
            f"{name}: {min(len(paths), max_trajectories)} of {len(paths)} episodes, {stats.steps} steps each\n"
            f"per-episode coverage {stats.per_episode_mean:.3f} +- {stats.per_episode_std:.3f}"
        )
        draw_layout(ax_c, layout)
        shown = np.where(layout == 0, counts, np.nan).astype(float)
        shown[shown == 0] = np.nan
        im = ax_c.imshow(
            np.log10(1 + shown.T), origin="lower", extent=(-0.5, h - 0.5, -0.5, w - 0.5), cmap="viridis",
            interpolation="nearest", vmin=0.0, vmax=vmax,
        )  # fmt: skip
        fig.colorbar(im, ax=ax_c, fraction=0.046, label="log10(1 + visits)")
        ax_c.set_title(
            f"{name}: {stats.cells_visited}/{int((layout == 0).sum())} free cells visited (coverage {stats.coverage:.3f})"
        )
    fig.suptitle(title)
    return save_png(fig, path)


@dataclass(frozen=True)
class SkillEvaluation(Generic[_S]):
    """What a skill evaluation returns (also written to its JSON): the two sets' statistics and the two files.

    :func:`evaluate_skills`: ``SkillEvaluation[CoverageStats]``; the kitchen's: ``SkillEvaluation[SubtaskStats]``.
    """

    prior_skills: _S
    random: _S
    json_path: str
    png_path: str


def evaluate_skills(
    skills_dir: str | os.PathLike[str],
    env_id: str,
    out_dir: str | os.PathLike[str],
    episodes: int = 20,
    seed: int = 0,
    steps: int = 0,
    latent_bound: float = 4.0,
    device: str | torch.device = "cpu",
    overwrite: bool = False,
) -> SkillEvaluation[CoverageStats]:
    """Roll out prior-driven skills and random actions in ``env_id``; write ``coverage.json`` and ``coverage.png``.

    Args:
        skills_dir: a ``pretrain-skills`` run directory of the maze domain.
        env_id: a maze env id, e.g. ``DCMRLMaze-train-v0``.
        out_dir: where the two files go (created if needed).
        episodes: episodes per set.
        seed: seeds the episodes' resets (shared by both sets), the prior's latents and the random actions.
        steps: low-level steps per episode; 0 = the env's registered time limit.
        latent_bound: the skill env's clip of ``z`` (as in the SPiRL baseline).
        device: where the skill model runs.
        overwrite: replace an existing ``coverage.json`` / ``coverage.png``.

    Raises:
        FileExistsError: ``out_dir`` already holds results and ``overwrite`` is False.
        CheckpointError: ``skills_dir`` is not a skill run, its checkpoint is unusable, or its
            skills belong to another domain or do not fit the env's observations / actions.
        ValueError: bad ``episodes`` / ``steps``, or ``env_id`` is not a maze env.
    """
    layouts = []

    def probe(env_id: str, steps: int) -> gym.Env:
        env = make_coverage_env(env_id, steps)
        layouts.append(np.asarray(env.unwrapped.layout))
        return env

    start = start_evaluation(skills_dir, env_id, out_dir, (JSON_NAME, PNG_NAME), episodes, steps, overwrite, device, probe, "maze", "coverage")
    steps, layout = start.steps, layouts[0]
    prior_paths = rollout_prior_skills(start.model, env_id, episodes, steps, seed, latent_bound, start.device)
    random_paths = rollout_random(env_id, episodes, steps, seed)
    prior_stats, prior_counts = coverage_stats(prior_paths, layout)
    random_stats, random_counts = coverage_stats(random_paths, layout)

    os.makedirs(out_dir, exist_ok=True)
    plot_coverage(
        layout,
        {
            "prior skills": (prior_paths, prior_counts, prior_stats),
            "random actions": (random_paths, random_counts, random_stats),
        },
        f"{env_id}: skills {run_label(skills_dir)}, seed {seed}",
        start.png_path,
    )
    write_evaluation(
        start, skills_dir, env_id, episodes, seed, latent_bound,
        free_cells=int((layout == 0).sum()), prior_skills=asdict(prior_stats), random=asdict(random_stats),
        coverage_ratio=prior_stats.coverage / random_stats.coverage if random_stats.coverage else None,
        per_episode_ratio=(
            prior_stats.per_episode_mean / random_stats.per_episode_mean if random_stats.per_episode_mean else None
        ),
    )  # fmt: skip
    return SkillEvaluation(prior_stats, random_stats, start.json_path, start.png_path)
