"""SAC (Stable-Baselines3) on raw actions on one target task, with the same episode budget as the others.

``episodes.csv`` has one row per finished episode; the run checkpoints SB3's whole state
(:mod:`~dcmrl_agent.baselines.sb3_state`) every ``checkpoint_every`` episodes, between two env steps,
so ``resume=True`` continues exactly. The finished model is also saved in SB3's own format
(``sb3_sac.zip``, for ``SAC.load``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Optional

from dcmrl_agent.baselines.common import BaselineResult, baseline_settings, make_task_env
from dcmrl_agent.baselines.sb3_state import SAC_STATE_KEYS, restore_sac_state, sac_state
from dcmrl_agent.common.checkpoint import save_checkpoint
from dcmrl_agent.common.config import to_dict
from dcmrl_agent.common.envs import SeededResets
from dcmrl_agent.common.run import Run
from dcmrl_agent.common.utils import episode_fields, episode_row, resolve_device

STAGE = "baseline-sac"


def run_sac(
    env_id: str,
    task: int,
    out_dir: str,
    *,
    episodes: Optional[int] = None,
    preset: str = "quick",
    overrides: Sequence[str] = (),
    seed: int = 0,
    device: str = "auto",
    resume: bool = False,
    checkpoint_every: int = 10,
    tensorboard: Optional[str] = None,
) -> BaselineResult:
    """Train SB3's SAC on task ``task`` of ``env_id`` for ``episodes`` episodes (default: the preset's).

    Raises:
        FileExistsError: ``out_dir`` holds a run and ``resume`` is False.
        CheckpointError: unreadable checkpoint, or resuming with other settings.
        ConfigError: unknown env id or preset.
    """
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    config, episodes = baseline_settings(env_id, preset, seed, episodes, checkpoint_every, overrides)
    dev = resolve_device(device)
    run = Run(out_dir, resume=resume, seed=seed)
    seeded = run.own(SeededResets(make_task_env(env_id, task, config.max_episode_steps), seed))  # env id, task: checked first
    with run:  # closes the env, the log and the folder's writer lock, even on an error
        run.start({"stage": STAGE, "env": env_id, "task": task, "episodes": episodes, "seed": seed, "config": to_dict(config)})
        state = run.resume_state(SAC_STATE_KEYS, map_location="cpu", rngs=False)  # SB3's generators are in its state
        done_before = int(state["callback"]["done"]) if state is not None else 0
        fields = episode_fields(env_id)
        log = run.log("episodes.csv", fields, key="episode", done=done_before, tensorboard=tensorboard)
        if done_before >= episodes:
            return BaselineResult(done_before, 0, 0, log.path, already_done=True)
        limit = seeded.spec.max_episode_steps if seeded.spec is not None and seeded.spec.max_episode_steps else 2000
        c = config.sac
        model = SAC(
            "MlpPolicy",
            seeded,
            learning_rate=c.lr,
            buffer_size=c.buffer_size,
            learning_starts=c.learning_starts,
            batch_size=c.batch_size,
            tau=c.tau,
            gamma=c.gamma,
            gradient_steps=c.gradient_steps,
            policy_kwargs={"net_arch": list(c.hidden_sizes)},
            device=dev,
            seed=seed,
            verbose=0,
        )
        if state is not None:
            restore_sac_state(model, seeded, state)

        class _Episodes(BaseCallback):
            """One episodes.csv row per finished episode, a checkpoint every ``checkpoint_every``; stops after ``episodes``."""

            def __init__(self, done: int, ret: float) -> None:
                super().__init__()
                self.done, self.ret, self.pending, self.successes = done, ret, False, 0

            def _on_rollout_start(self) -> None:  # between two env steps: a consistent state
                if self.pending:
                    save_checkpoint(run.checkpoint_path, sac_state(self.model, seeded, {"done": self.done, "ret": self.ret}))
                    self.pending = False

            def _on_step(self) -> bool:
                self.ret += float(self.locals["rewards"][0])
                if self.locals["dones"][0]:
                    info = self.locals["infos"][0]
                    success = bool(info.get("is_success", info.get("success", False)))
                    log.write(episode_row(fields, self.done, self.num_timesteps, self.ret, success, info))
                    self.done += 1
                    self.successes += int(success)
                    self.ret = 0.0
                    self.pending = self.done % checkpoint_every == 0
                return self.done < episodes

        callback = _Episodes(done_before, float(state["callback"]["ret"]) if state is not None else 0.0)
        model.learn(total_timesteps=(episodes - done_before) * limit, callback=callback, reset_num_timesteps=state is None)
        # finished: what a resumed run needs to see (the state itself is not continued from)
        save_checkpoint(run.checkpoint_path, sac_state(model, seeded, {"done": callback.done, "ret": 0.0}))
        tmp = os.path.join(out_dir, ".sb3_sac.tmp.zip")
        model.save(tmp)  # SB3's own format (for SAC.load), written then renamed
        os.replace(tmp, os.path.join(out_dir, "sb3_sac.zip"))
    return BaselineResult(callback.done, int(model.num_timesteps), callback.successes, log.path)
