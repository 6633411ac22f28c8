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
both random generators, step, running averages) from its last checkpoint; the scaffolding (refuse /
start / resume, checkpoint with the generators, logs) is the :class:`~dcmrl_agent.common.run.Run`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch
from torch import nn

from dcmrl_agent.common.config import SkillConfig, to_dict
from dcmrl_agent.common.nets import init_params_
from dcmrl_agent.common.run import Run
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.skills.data import ChunkSampler, dataset_digest, load_episodes, split_episodes
from dcmrl_agent.skills.model import STAGE, SkillModel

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


# ----------------------------------------------------------------------------------- run helpers
def _run_record(config: SkillConfig, dataset_id: str, seed: int) -> dict[str, Any]:
    return {"stage": STAGE, "dataset_id": dataset_id, "seed": seed, "config": to_dict(config)}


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
    tensorboard: Optional[str] = None,
) -> SkillTrainResult:
    """Pre-train skills on ``dataset_id``; write ``config.json``, ``progress.csv``, ``checkpoint.pt`` under ``out_dir``.

    Args:
        config: the skill config (see :mod:`dcmrl_agent.common.config`).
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
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    dev = resolve_device(device)
    record = _run_record(config, dataset_id, seed)
    run = Run(out_dir, resume=resume, seed=seed)  # its generators seed the network, the chunks and the noise

    # ---- data: episodes -> train / validation chunk samplers (checked before the run directory is made)
    episodes = load_episodes(dataset_id, config)
    train_idx, val_idx = split_episodes(len(episodes), config.val_fraction, seed)
    train = ChunkSampler(episodes.subset(train_idx), config.horizon)
    val = ChunkSampler(episodes.subset(val_idx), config.horizon)
    val_rng = np.random.default_rng([seed, 0xDA7A])
    n_val = len(val) if config.val_chunks <= 0 else min(config.val_chunks, len(val))
    val_obs, val_act = (torch.as_tensor(x, device=dev) for x in val.chunks(np.sort(val_rng.choice(len(val), n_val, replace=False))))
    record["dataset_sha256"] = dataset_digest(dataset_id)  # resuming on other data is refused by start
    steps_per_epoch = config.steps_per_epoch or max(1, len(train) // config.batch_size)
    total_steps = max(1, math.ceil(config.epochs * steps_per_epoch))

    with run:  # closes the log and the bar and releases the folder's writer lock, even on an error
        run.start(record, may_differ=("config.epochs",))  # a finished run continues to more epochs
        # ---- model, optimiser (from the run's generators), the state of a resumed run
        model = init_params_(SkillModel(config), run.gen).to(dev)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
        step, count = 0, 0
        sums = {"loss": 0.0, "rec": 0.0, "kl": 0.0, "prior_kl": 0.0}
        metrics: dict[str, float] = {}
        state = run.resume_state(["model", "optimizer", "step", "sums", "count"], map_location=dev)
        if state is not None:
            model.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
            step, sums, count = int(state["step"]), dict(state["sums"]), int(state["count"])
            metrics = dict(state.get("metrics", {}))
        progress = run.log("progress.csv", PROGRESS_FIELDS, key="step", done=step, tensorboard=tensorboard)
        stop_at = total_steps if max_steps is None else min(total_steps, max_steps)
        bar = run.progress_bar(total_steps, step, "pretrain-skills", "step", progress_bar)
        if step == 0:  # the untrained model's validation numbers: row 0 of progress.csv
            model.eval()
            progress.write({"step": 0, "epoch": 0.0, **model.validation_metrics(val_obs, val_act), "time_s": 0.0})

        while step < stop_at:
            # ---- one gradient step on a batch of chunks
            model.train()
            obs_np, act_np = train.sample(config.batch_size, run.rng)
            obs, act = torch.as_tensor(obs_np, device=dev), torch.as_tensor(act_np, device=dev)
            losses = model.losses(obs, act, run.gen)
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
                progress.write({"step": step, "epoch": step / steps_per_epoch, **metrics, "time_s": round(run.elapsed(), 3)})
                bar.set_postfix(val_rec=f"{metrics['val_rec_mse']:.4f}", val_prior_kl=f"{metrics['val_prior_kl']:.3f}")
                sums = dict.fromkeys(sums, 0.0)
                count = 0
            if step % config.checkpoint_every == 0 or step == stop_at:
                run.save(
                    model=model.state_dict(), optimizer=optimizer.state_dict(), step=step, sums=sums, count=count,
                    metrics=metrics, total_steps=total_steps,
                )  # fmt: skip
    return SkillTrainResult(out_dir=out_dir, step=step, total_steps=total_steps, last_metrics=dict(metrics))
