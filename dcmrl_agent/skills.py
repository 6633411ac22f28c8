"""SPiRL-style skill pre-training with a closed-loop skill policy (the SiMPL / DCMRL skill stage).

From an offline Minari dataset of complete episodes, sample H-step chunks ``(s_0..s_{H-1},
a_0..a_{H-1})`` that stay inside one episode and train jointly:

* the skill encoder ``q(z | s, a)``: a 1-layer LSTM over the chunk -> diagonal Gaussian;
* the closed-loop skill policy ``pi(a_t | s_t, z)``: an MLP, behaviour cloning of every action of
  the chunk from its state and the chunk's ``z ~ q`` (reparameterised);
* ``beta * KL(q || N(0, I))``;
* the skill prior ``p(z | s_0)``: an MLP trained by ``KL(sg[q] || p)`` (no gradient into ``q``).

Loss scale (documented because ``beta`` is tuned against it): the reconstruction term is the
squared error summed over action dimensions, averaged over batch and time (``policy_loss="mse"``,
the reference's unit-variance Gaussian decoder up to a factor 1/2 and a constant), or the Gaussian
negative log-likelihood with the same reduction (``"gaussian"``); the KL terms are summed over the
latent dimensions and averaged over the batch.

:func:`pretrain_skills` is the training loop (CleanRL style, top to bottom). A run directory holds
``config.json``, ``progress.csv`` and ``checkpoint.pt``; a run resumes exactly (model, optimiser,
both random generators, step, running averages) from its last checkpoint.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch
from torch import nn

from dcmrl_agent.checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    check_same_run,
    load_checkpoint,
    load_config_json,
    numpy_rng_state,
    refuse_existing_run,
    save_checkpoint,
    save_config_json,
    set_numpy_rng_state,
    set_torch_rng_state,
    torch_rng_state,
)
from dcmrl_agent.config import SkillConfig, from_dict, to_dict
from dcmrl_agent.nets import (
    GaussianMLP,
    LSTMEncoder,
    gaussian_log_prob,
    init_params_,
    kl_diag_gaussians,
    kl_to_standard_normal,
    mlp,
    rsample,
)
from dcmrl_agent.utils import CSVLog, resolve_device

STAGE = "pretrain-skills"
PROGRESS_FIELDS = (
    "step",
    "epoch",
    "train_loss",
    "train_rec",
    "train_kl",
    "train_prior_kl",
    "val_rec_mse",
    "val_kl",
    "val_prior_kl",
    "time_s",
)


class DatasetError(ValueError):
    """An offline dataset cannot be used with the skill config (shapes, lengths, missing fields)."""


# ------------------------------------------------------------------------------------------ model
class SkillModel(nn.Module):
    """Skill encoder q(z | s, a), closed-loop skill policy pi(a | s, z) and skill prior p(z | s_0).

    Args:
        config: sizes of the three networks (``obs_dim``, ``action_dim``, ``latent_dim``, ...).
    """

    def __init__(self, config: SkillConfig) -> None:
        super().__init__()
        c = config
        self.config = c
        self.encoder = LSTMEncoder(c.obs_dim + c.action_dim, c.encoder_hidden, c.latent_dim, c.log_std_min, c.log_std_max)
        policy_hidden = [c.policy_hidden] * c.policy_layers
        if c.policy_loss == "gaussian":
            self.policy: nn.Module = GaussianMLP(c.obs_dim + c.latent_dim, c.action_dim, policy_hidden, c.log_std_min, c.log_std_max)
        elif c.policy_loss == "mse":
            self.policy = mlp(c.obs_dim + c.latent_dim, policy_hidden, c.action_dim)
        else:
            raise ValueError(f"policy_loss must be 'mse' or 'gaussian', got {c.policy_loss!r}")
        self.prior = GaussianMLP(c.obs_dim, c.latent_dim, [c.prior_hidden] * c.prior_layers, c.log_std_min, c.log_std_max)

    def encode(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z | s, a) of chunks ``obs (B, H, obs_dim)``, ``actions (B, H, action_dim)`` -> ``(mean, log_std)``."""
        return self.encoder(torch.cat([obs, actions], dim=-1))

    def policy_dist(self, obs: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
        """pi(a | s, z): ``(mean, log_std)``; ``log_std`` is ``None`` for the MSE policy."""
        out = self.policy(torch.cat([obs, z], dim=-1))
        if isinstance(out, tuple):
            return out
        return out, None

    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The skill policy's deterministic action (its mean), clipped to ``[-1, 1]``."""
        return self.policy_dist(obs, z)[0].clamp(-1.0, 1.0)

    def prior_dist(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """p(z | s_0): ``(mean, log_std)``."""
        return self.prior(obs)

    def losses(
        self, obs: torch.Tensor, actions: torch.Tensor, generator: Optional[torch.Generator] = None
    ) -> dict[str, torch.Tensor]:
        """Training losses of a batch of chunks; ``"loss"`` is the total to minimise.

        Keys: ``loss``, ``rec`` (behaviour cloning), ``kl`` (KL(q || N(0, I))), ``prior_kl`` (KL(sg[q] || p)).
        """
        mean_q, log_std_q = self.encode(obs, actions)
        z = rsample(mean_q, log_std_q, generator)
        horizon = obs.shape[1]
        act_mean, act_log_std = self.policy_dist(obs, z[:, None, :].expand(-1, horizon, -1))
        if act_log_std is None:
            rec = (act_mean - actions).pow(2).sum(-1).mean()
        else:
            rec = -gaussian_log_prob(actions, act_mean, act_log_std).mean()
        kl = kl_to_standard_normal(mean_q, log_std_q).mean()
        mean_p, log_std_p = self.prior_dist(obs[:, 0])
        prior_kl = kl_diag_gaussians(mean_q.detach(), log_std_q.detach(), mean_p, log_std_p).mean()
        loss = rec + self.config.beta * kl + prior_kl
        return {"loss": loss, "rec": rec, "kl": kl, "prior_kl": prior_kl}

    @torch.no_grad()
    def validation_metrics(self, obs: torch.Tensor, actions: torch.Tensor) -> dict[str, float]:
        """Deterministic validation numbers (z = the encoder's mean).

        ``val_rec_mse``: mean squared action error per action dimension; ``val_kl``: KL(q || N(0, I));
        ``val_prior_kl``: KL(q || p).
        """
        mean_q, log_std_q = self.encode(obs, actions)
        horizon = obs.shape[1]
        act = self.policy_dist(obs, mean_q[:, None, :].expand(-1, horizon, -1))[0]
        mean_p, log_std_p = self.prior_dist(obs[:, 0])
        return {
            "val_rec_mse": float((act - actions).pow(2).mean()),
            "val_kl": float(kl_to_standard_normal(mean_q, log_std_q).mean()),
            "val_prior_kl": float(kl_diag_gaussians(mean_q, log_std_q, mean_p, log_std_p).mean()),
        }


# ------------------------------------------------------------------------------------------- data
@dataclass
class Episodes:
    """Episodes as lists of arrays: ``observations[i]`` ``(T_i + 1, obs_dim)``, ``actions[i]`` ``(T_i, action_dim)``."""

    observations: list[np.ndarray]
    actions: list[np.ndarray]
    ids: list[int]

    def __len__(self) -> int:
        return len(self.actions)

    def subset(self, index: Sequence[int]) -> Episodes:
        return Episodes([self.observations[i] for i in index], [self.actions[i] for i in index], [self.ids[i] for i in index])


def load_episodes(dataset_id: str, config: SkillConfig) -> Episodes:
    """Read every episode of Minari dataset ``dataset_id`` and check it against ``config``.

    Episodes shorter than the skill horizon are dropped (they hold no complete chunk).

    Raises:
        DatasetError: the dataset cannot be loaded, its observations / actions are not flat arrays
            of ``config.obs_dim`` / ``config.action_dim``, an episode's lengths disagree, or no
            episode is long enough.
    """
    import minari

    try:
        dataset = minari.load_dataset(dataset_id)
    except Exception as err:
        root = os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")
        raise DatasetError(f"cannot load Minari dataset {dataset_id!r} (looked under {root}): {err}") from err
    obs_list: list[np.ndarray] = []
    act_list: list[np.ndarray] = []
    ids: list[int] = []
    for episode in dataset.iterate_episodes():
        obs, act = episode.observations, episode.actions
        if not isinstance(obs, np.ndarray) or not isinstance(act, np.ndarray):
            raise DatasetError(
                f"dataset {dataset_id!r}: episode {episode.id} has {type(obs).__name__} observations / "
                f"{type(act).__name__} actions; skill pre-training needs flat arrays (flatten Dict spaces first)"
            )
        if obs.ndim != 2 or obs.shape[1] != config.obs_dim:
            raise DatasetError(
                f"dataset {dataset_id!r}: episode {episode.id} observations have shape {obs.shape}, "
                f"the config expects (T+1, obs_dim={config.obs_dim})"
            )
        if act.ndim != 2 or act.shape[1] != config.action_dim:
            raise DatasetError(
                f"dataset {dataset_id!r}: episode {episode.id} actions have shape {act.shape}, "
                f"the config expects (T, action_dim={config.action_dim})"
            )
        if obs.shape[0] != act.shape[0] + 1:
            raise DatasetError(
                f"dataset {dataset_id!r}: episode {episode.id} has {obs.shape[0]} observations for "
                f"{act.shape[0]} actions (expected one more observation than actions)"
            )
        if act.shape[0] >= config.horizon:
            obs_list.append(np.asarray(obs, dtype=np.float32))
            act_list.append(np.asarray(act, dtype=np.float32))
            ids.append(int(episode.id))
    if len(act_list) < 2:
        raise DatasetError(
            f"dataset {dataset_id!r} has {len(act_list)} episode(s) of at least horizon={config.horizon} steps; "
            "skill pre-training needs at least 2 (one for training, one for validation)"
        )
    return Episodes(obs_list, act_list, ids)


def split_episodes(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded split of episode indices ``0..n-1`` into (train, validation); at least one of each."""
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
    perm = np.random.default_rng([seed, 0x5EED]).permutation(n)
    n_val = min(max(1, int(round(val_fraction * n))), n - 1)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


class ChunkSampler:
    """Uniformly samples H-step chunks that lie inside one episode.

    The chunk starting at step ``t`` of an episode holds states ``s_t..s_{t+H-1}`` and actions
    ``a_t..a_{t+H-1}``; every ``t`` in ``0..T-H`` is a valid start.
    """

    def __init__(self, episodes: Episodes, horizon: int) -> None:
        self.horizon = horizon
        self.obs = np.concatenate([o[:-1] for o in episodes.observations]).astype(np.float32)
        self.actions = np.concatenate(episodes.actions).astype(np.float32)
        starts, offset = [], 0
        for act in episodes.actions:
            starts.append(offset + np.arange(len(act) - horizon + 1))
            offset += len(act)
        self.starts = np.concatenate(starts)
        self._steps = np.arange(horizon)

    def __len__(self) -> int:
        """Number of distinct chunks."""
        return len(self.starts)

    def chunks(self, start_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The chunks with the given indices into :attr:`starts`: ``(B, H, obs_dim)``, ``(B, H, action_dim)``."""
        idx = self.starts[start_index][:, None] + self._steps
        return self.obs[idx], self.actions[idx]

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``batch_size`` chunks drawn uniformly with replacement from ``rng``."""
        return self.chunks(rng.integers(len(self.starts), size=batch_size))


# ----------------------------------------------------------------------------------- run helpers
def _run_record(config: SkillConfig, dataset_id: str, seed: int) -> dict[str, Any]:
    return {"stage": STAGE, "dataset_id": dataset_id, "seed": seed, "config": to_dict(config)}


def load_skill_model(run_dir: str | os.PathLike[str], device: str | torch.device = "cpu") -> tuple[SkillModel, SkillConfig]:
    """The trained :class:`SkillModel` of a ``pretrain-skills`` run directory (in eval mode) and its config.

    Raises:
        CheckpointError: the directory is not a skill run, or its checkpoint is missing or unreadable.
    """
    record = load_config_json(run_dir)
    if record.get("stage") != STAGE:
        raise CheckpointError(f"{os.fspath(run_dir)!r} is a {record.get('stage')!r} run, not a {STAGE!r} run")
    config = from_dict(SkillConfig, record["config"])
    state = load_checkpoint(os.path.join(os.fspath(run_dir), CHECKPOINT_NAME), ["model"], map_location="cpu")
    model = SkillModel(config)
    model.load_state_dict(state["model"])
    return model.to(resolve_device(device)).eval(), config


@dataclass(frozen=True)
class SkillTrainResult:
    """What :func:`pretrain_skills` returns."""

    out_dir: str
    step: int
    total_steps: int
    last_metrics: dict[str, float]


# --------------------------------------------------------------------------------- training loop
def pretrain_skills(
    config: SkillConfig,
    dataset_id: str,
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    device: str | torch.device = "auto",
    resume: bool = False,
    max_steps: Optional[int] = None,
    progress_bar: bool = True,
) -> SkillTrainResult:
    """Pre-train skills on ``dataset_id``; write ``config.json``, ``progress.csv``, ``checkpoint.pt`` under ``out_dir``.

    Args:
        config: the skill config (see :mod:`dcmrl_agent.config`).
        dataset_id: a Minari dataset id (found under ``MINARI_DATASETS_PATH``).
        out_dir: the run directory (created if needed).
        seed: seeds the validation split, the network initialisation, chunk sampling and the
            reparameterisation noise.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``...
        resume: continue the run in ``out_dir`` from its checkpoint (a fresh start if it has none).
            Without it an existing run in ``out_dir`` is an error.
        max_steps: stop (with a checkpoint) once this many steps are done in total, before the
            configured end; used to split a run in pieces.
        progress_bar: show a tqdm bar.

    Raises:
        FileExistsError: ``out_dir`` already holds a run and ``resume`` is False.
        CheckpointError: resuming a run whose config, dataset or seed differ, or whose checkpoint is unreadable.
        DatasetError: the dataset does not fit the config.
    """
    out_dir = os.fspath(out_dir)
    dev = resolve_device(device)
    ckpt_path = os.path.join(out_dir, CHECKPOINT_NAME)
    record = _run_record(config, dataset_id, seed)
    os.makedirs(out_dir, exist_ok=True)
    has_run = refuse_existing_run(out_dir, resume)
    if has_run:
        check_same_run(out_dir, record)
    save_config_json(out_dir, record)

    # ---- data: episodes -> train / validation chunk samplers
    episodes = load_episodes(dataset_id, config)
    train_idx, val_idx = split_episodes(len(episodes), config.val_fraction, seed)
    train = ChunkSampler(episodes.subset(train_idx), config.horizon)
    val = ChunkSampler(episodes.subset(val_idx), config.horizon)
    val_rng = np.random.default_rng([seed, 0xDA7A])
    n_val = len(val) if config.val_chunks <= 0 else min(config.val_chunks, len(val))
    val_obs, val_act = (torch.as_tensor(x, device=dev) for x in val.chunks(np.sort(val_rng.choice(len(val), n_val, replace=False))))
    steps_per_epoch = config.steps_per_epoch or max(1, len(train) // config.batch_size)
    total_steps = max(1, math.ceil(config.epochs * steps_per_epoch))

    # ---- model, optimiser, generators (all from the seed)
    torch_gen = torch.Generator().manual_seed(seed)
    model = init_params_(SkillModel(config), torch_gen).to(dev)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    rng = np.random.default_rng(seed)
    step = 0
    sums = {"loss": 0.0, "rec": 0.0, "kl": 0.0, "prior_kl": 0.0}
    count = 0
    elapsed = 0.0
    metrics: dict[str, float] = {}
    if has_run and os.path.exists(ckpt_path):
        state = load_checkpoint(ckpt_path, ["model", "optimizer", "step", "numpy_rng", "torch_rng", "sums", "count"], map_location=dev)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        set_numpy_rng_state(rng, state["numpy_rng"])
        set_torch_rng_state(torch_gen, state["torch_rng"])
        step, sums, count = int(state["step"]), dict(state["sums"]), int(state["count"])
        elapsed = float(state.get("elapsed", 0.0))
        metrics = dict(state.get("metrics", {}))
    progress = CSVLog(os.path.join(out_dir, "progress.csv"), PROGRESS_FIELDS, truncate_after=step if step else -1)

    def checkpoint() -> None:
        save_checkpoint(
            ckpt_path,
            {
                "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "step": step,
                "numpy_rng": numpy_rng_state(rng),
                "torch_rng": torch_rng_state(torch_gen),
                "sums": sums,
                "count": count,
                "elapsed": elapsed,
                "metrics": metrics,
                "total_steps": total_steps,
            },
        )

    from tqdm.auto import tqdm

    stop_at = total_steps if max_steps is None else min(total_steps, max_steps)
    bar = tqdm(total=total_steps, initial=step, disable=not progress_bar, desc="pretrain-skills", unit="step")
    t_start = time.perf_counter() - elapsed
    if step == 0:  # the untrained model's validation numbers: row 0 of progress.csv
        model.eval()
        progress.write({"step": 0, "epoch": 0.0, **model.validation_metrics(val_obs, val_act), "time_s": 0.0})
    try:
        while step < stop_at:
            # ---- one gradient step on a batch of chunks
            model.train()
            obs_np, act_np = train.sample(config.batch_size, rng)
            obs, act = torch.as_tensor(obs_np, device=dev), torch.as_tensor(act_np, device=dev)
            losses = model.losses(obs, act, torch_gen)
            optimizer.zero_grad(set_to_none=True)
            losses["loss"].backward()
            if config.grad_clip > 0:
                nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            optimizer.step()
            step += 1
            for k in sums:
                sums[k] += losses[k].item()
            count += 1
            bar.update(1)

            # ---- evaluation on the held-out episodes, progress row
            if step % config.eval_every == 0 or step == total_steps:
                model.eval()
                metrics = {f"train_{k}": v / max(count, 1) for k, v in sums.items()}
                metrics.update(model.validation_metrics(val_obs, val_act))
                elapsed = time.perf_counter() - t_start
                progress.write({"step": step, "epoch": step / steps_per_epoch, **metrics, "time_s": round(elapsed, 3)})
                bar.set_postfix(val_rec=f"{metrics['val_rec_mse']:.4f}", val_prior_kl=f"{metrics['val_prior_kl']:.3f}")
                sums = dict.fromkeys(sums, 0.0)
                count = 0
            if step % config.checkpoint_every == 0 or step == stop_at:
                elapsed = time.perf_counter() - t_start
                checkpoint()
    finally:
        bar.close()
    return SkillTrainResult(out_dir=out_dir, step=step, total_steps=total_steps, last_metrics=dict(metrics))

