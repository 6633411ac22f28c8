"""SPiRL on one target task: KL-regularised SAC over the pre-trained skills, from scratch.

The high-level policy picks a skill ``z`` every ``H`` steps through :class:`~dcmrl_agent.skills.skill_env.SkillEnv`
and is regularised toward the frozen skill prior (:class:`~dcmrl_agent.rl.sac.KLSAC`). A run directory
holds ``config.json``, ``episodes.csv`` (one row per episode) and ``checkpoint.pt``; ``resume=True``
continues exactly from the last checkpoint.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Optional

from dcmrl_agent.baselines.common import BaselineResult, baseline_settings, make_task_env
from dcmrl_agent.common.checkpoint import save_checkpoint
from dcmrl_agent.common.config import ConfigError, to_dict
from dcmrl_agent.common.envs import check_skills_domain
from dcmrl_agent.common.run import Run, skills_record
from dcmrl_agent.common.utils import episode_fields, episode_row, read_csv, resolve_device
from dcmrl_agent.rl.sac import KLSAC, LEARN_STATE_KEYS, Callback, learn
from dcmrl_agent.skills.model import load_skill_model
from dcmrl_agent.skills.skill_env import SkillEnv, TorchSkillPolicy

STAGE = "baseline-spirl"


def run_spirl(
    env_id: str,
    task: int,
    skills_dir: str,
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
    """Train SPiRL on task ``task`` of ``env_id`` for ``episodes`` episodes (default: the preset's).

    Raises:
        FileExistsError: ``out_dir`` holds a run and ``resume`` is False.
        CheckpointError: unreadable skills or checkpoint, or resuming with other settings.
        ConfigError: unknown env id or preset.
    """
    config, episodes = baseline_settings(env_id, preset, seed, episodes, checkpoint_every, overrides)
    dev = resolve_device(device)
    run = Run(out_dir, resume=resume, seed=seed)  # before the skills are loaded
    # ---- every input checked before the run directory is made
    model, skill_cfg = load_skill_model(skills_dir, dev)
    check_skills_domain(skill_cfg.domain, env_id, skills_dir)
    low = make_task_env(env_id, task, config.max_episode_steps)
    shapes = (low.observation_space.shape, low.action_space.shape)
    if shapes != ((skill_cfg.obs_dim,), (skill_cfg.action_dim,)):
        low.close()
        raise ConfigError(
            f"{env_id!r} has observations {shapes[0]} and actions {shapes[1]}, but the skills in {skills_dir!r} "
            f"expect ({skill_cfg.obs_dim},) and ({skill_cfg.action_dim},)"
        )
    env = run.own(SkillEnv(low, TorchSkillPolicy(model, dev), skill_cfg.latent_dim, skill_cfg.horizon, config.latent_bound))
    with run:  # closes the env, the log and the folder's writer lock, even on an error
        run.start({
            "stage": STAGE, "env": env_id, "task": task, **skills_record(skills_dir), "episodes": episodes, "seed": seed,
            "config": to_dict(config),
        })  # fmt: skip
        state = run.resume_state(LEARN_STATE_KEYS, map_location=dev, rngs=False)  # learn() keeps its generators
        agent = KLSAC(skill_cfg.obs_dim, skill_cfg.latent_dim, config.spirl, prior=model.prior, device=dev, seed=seed)
        fields = episode_fields(env_id)
        log = run.log("episodes.csv", fields, key="episode", done=int(state["episodes"]) if state else 0, tensorboard=tensorboard)

        class _Episodes(Callback):
            def on_episode_end(self, agent: KLSAC, record: Any) -> None:
                log.write(episode_row(fields, record.episode, record.env_steps, record.ret, record.success, record.info))

        learn(
            agent, env, episodes, seed=seed, callback=_Episodes(), state=state,
            checkpoint=lambda s: save_checkpoint(run.checkpoint_path, s), checkpoint_every=checkpoint_every,
        )  # fmt: skip
    rows = read_csv(log.path)
    successes = sum(r["success"] in ("1", "True", "true") for r in rows)
    return BaselineResult(len(rows), int(rows[-1]["env_steps"]) if rows else 0, successes, log.path)
