"""What acts in a video, by the ``stage`` in a run's ``config.json`` (see :mod:`dcmrl_agent.video`).

A policy over skills (:class:`SkillVideoPolicy`) gives the high-level callable of
:func:`~dcmrl_agent.common.collect.collect_episodes` for each episode, built from the same pieces
the training code acts with (``model.prior_dist``, ``agent.policy_dist``); a policy on raw actions
(:class:`ActionVideoPolicy`: SB3's SAC, the kitchen expert) gives an actor per episode.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Optional, Union

import gymnasium as gym
import numpy as np
import torch

from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint, load_config_json
from dcmrl_agent.common.collect import HighPolicyFn, SkillPolicyFn
from dcmrl_agent.common.envs import domain_of_env
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.video.frames import VideoError

#: what ``--policy`` takes, for error messages
POLICY_KINDS = (
    "a run directory of pretrain-skills, adapt, meta-train, baseline spirl or baseline sac, pretrained:NAME, "
    "or expert (the kitchen's scripted expert)"
)
EXPERT = "expert"
#: ``config.json`` stages of the runs whose policy a video can show (see :mod:`dcmrl_agent.video`)
STAGES = ("pretrain-skills", "adapt", "meta-train", "baseline-spirl", "baseline-sac")


# ----------------------------------------------------------------------------------------- policies
@dataclass(frozen=True)
class SkillVideoPolicy:
    """A policy over skills: every ``horizon`` steps a skill latent from ``high_policy(episode)``, run by ``skill_policy``.

    Attributes:
        kind: the run's stage (``pretrain-skills``, ``adapt``, ``meta-train``, ``baseline-spirl``).
        domain: ``"maze"`` or ``"kitchen"``.
        label: the run as given (``--policy``).
        high_policy: episode index -> the high-level callable of
            :func:`~dcmrl_agent.common.collect.collect_episodes` for that episode.
        skill_policy: the frozen closed-loop skill policy.
        horizon: low-level steps per skill.
        latent_bound: sampled skills are clipped to ``[-latent_bound, latent_bound]``.
        obs_dim, action_dim: what the skills take and give.
        env_id, task: the env and task the run was trained on, when it records them.
        note: how it acts, when that needs saying (the summary line shows it).
    """

    kind: str
    domain: str
    label: str
    high_policy: Callable[[int], HighPolicyFn]
    skill_policy: SkillPolicyFn
    horizon: int
    latent_bound: float
    obs_dim: int
    action_dim: int
    env_id: Optional[str] = None
    task: Optional[int] = None
    note: str = ""


#: ``(env, episode index) -> actor``, called right after the env's reset; an actor maps an
#: observation to an action and may have a ``done`` attribute (the episode then ends once it is true)
ActorFactory = Callable[[gym.Env, int], Callable[[np.ndarray], np.ndarray]]


@dataclass(frozen=True)
class ActionVideoPolicy:
    """A policy on raw actions (SB3's SAC, the kitchen's scripted expert): ``make_actor(env, episode)`` per episode.

    Attributes:
        kind: ``baseline-sac`` or ``expert``.
        domain, label, env_id, task, note: as in :class:`SkillVideoPolicy`.
        make_actor: builds the episode's actor (:data:`ActorFactory`).
        obs_dim, action_dim: what the actor takes and gives (``None``: any, checked by the actor itself).
    """

    kind: str
    domain: str
    label: str
    make_actor: ActorFactory
    obs_dim: Optional[int] = None
    action_dim: Optional[int] = None
    env_id: Optional[str] = None
    task: Optional[int] = None
    note: str = ""


VideoPolicy = Union[SkillVideoPolicy, ActionVideoPolicy]


def _policy_error(policy: str, detail: str) -> CheckpointError:
    return CheckpointError(f"--policy {policy!r}: {detail}; --policy takes {POLICY_KINDS}")


def load_video_policy(
    policy: str,
    seed: int = 0,
    deterministic: bool = False,
    device: str | torch.device = "cpu",
) -> VideoPolicy:
    """The policy of run directory ``policy`` (or the kitchen expert for ``"expert"``), ready to act.

    The run's kind is read from the ``stage`` of its ``config.json`` (see the module docstring).

    Args:
        policy: a run directory, ``pretrained:NAME`` or ``"expert"``.
        seed: seeds what the policy draws itself (a meta-train run's prior-mode contexts, the
            expert's randomisation); the skill noise is the collector's, seeded per episode.
        deterministic: SB3's SAC acts with its mean action (the policies over skills take
            ``deterministic`` from :func:`record_video`).
        device: where the networks run.

    Raises:
        CheckpointError: no run there, a run of a kind without a supported policy (PEARL, MTRL, an
            unknown stage), or an unreadable checkpoint; the message names ``--policy``.
        VideoError: a SAC run without its ``sb3_sac.zip`` (not finished).
    """
    if policy == EXPERT:
        return _expert_policy(seed)
    try:
        record = load_config_json(policy)
    except (CheckpointError, FileNotFoundError) as err:
        raise _policy_error(policy, str(err)) from None
    stage = record.get("stage")
    dev = resolve_device(device)
    if stage == "pretrain-skills":
        return _skills_policy(policy, dev)
    if stage == "adapt":
        return _adapt_policy(policy, record, dev)
    if stage == "meta-train":
        return _meta_policy(policy, record, seed, dev)
    if stage == "baseline-spirl":
        return _spirl_policy(policy, record, dev)
    if stage == "baseline-sac":
        return _sac_policy(policy, record, deterministic, dev)
    if stage in ("baseline-pearl", "baseline-mtrl"):
        raise _policy_error(policy, f"{stage} runs cannot be shown (videos cover {', '.join(STAGES)} runs)")
    raise _policy_error(policy, f"its config.json has stage {stage!r}, not one of {', '.join(STAGES)}")


def _skill_act(skills: Any) -> SkillPolicyFn:
    def act(obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return skills.act(obs, z)

    return act


def _skills_policy(policy: str, dev: torch.device) -> SkillVideoPolicy:
    from dcmrl_agent.skills.model import load_skill_model

    model, cfg = load_skill_model(policy, dev)

    def prior(_episode: int) -> HighPolicyFn:
        return lambda obs, _idx: model.prior_dist(obs)

    return SkillVideoPolicy(
        "pretrain-skills", cfg.domain, policy, prior, _skill_act(model), cfg.horizon, 4.0, cfg.obs_dim, cfg.action_dim,
        note="skills from the skill prior",
    )  # fmt: skip


def _adapt_policy(policy: str, record: dict[str, Any], dev: torch.device) -> SkillVideoPolicy:
    from dcmrl_agent.meta.agent import load_meta_agent
    from dcmrl_agent.pretrained import resolve_run_dir

    method, meta = record.get("method"), record.get("meta")
    if method == "mtrl" or not isinstance(meta, str):
        raise _policy_error(policy, f"an adapt run of {method!r} (MTRL and PEARL adaptations cannot be shown)")
    try:
        meta_stage = load_config_json(meta).get("stage")
    except (CheckpointError, FileNotFoundError) as err:
        raise _policy_error(policy, f"its meta-training run is gone ({err})") from None
    if meta_stage != "meta-train":
        raise _policy_error(policy, f"an adaptation of a {meta_stage!r} run (only DCMRL / SiMPL adaptations can be shown)")
    agent, skills, _ = load_meta_agent(meta, dev)
    run = resolve_run_dir(policy)
    state = load_checkpoint(os.path.join(run, CHECKPOINT_NAME), ["agent", "context"], map_location="cpu")
    try:
        agent.load_agent_state(state["agent"])
    except (RuntimeError, KeyError) as err:
        raise _policy_error(policy, f"its checkpoint does not fit its meta-training run ({str(err).splitlines()[0][:120]})") from None
    agent.eval()
    context = state["context"].to(dev)[None]

    def adapted(_episode: int) -> HighPolicyFn:
        return lambda obs, _idx: agent.policy_dist(obs, context.expand(obs.shape[0], -1))

    cfg = skills.config
    return SkillVideoPolicy(
        "adapt", agent.config.domain, policy, adapted, _skill_act(skills), cfg.horizon, agent.config.latent_bound,
        cfg.obs_dim, cfg.action_dim, record.get("env"), record.get("task"), note=f"{method} adapted, context fixed",
    )  # fmt: skip


def _meta_policy(policy: str, record: dict[str, Any], seed: int, dev: torch.device) -> SkillVideoPolicy:
    from dcmrl_agent.meta.agent import load_meta_agent

    agent, skills, _ = load_meta_agent(policy, dev)
    agent.eval()
    gen = torch.Generator().manual_seed(seed)
    dim = agent.config.context_dim

    def prior_mode(_episode: int) -> HighPolicyFn:
        context = torch.randn((1, dim), generator=gen).to(dev)  # one context per episode, drawn in episode order
        return lambda obs, _idx: agent.policy_dist(obs, context.expand(obs.shape[0], -1))

    cfg = skills.config
    return SkillVideoPolicy(
        "meta-train", agent.config.domain, policy, prior_mode, _skill_act(skills), cfg.horizon, agent.config.latent_bound,
        cfg.obs_dim, cfg.action_dim, record.get("env"),
        note=f"{record.get('method', 'meta')} not adapted: context ~ N(0, I) per episode; dcmrl adapt gives the adapted policy",
    )  # fmt: skip


def _spirl_policy(policy: str, record: dict[str, Any], dev: torch.device) -> SkillVideoPolicy:
    from dcmrl_agent.common.config import BaselineConfig, from_dict
    from dcmrl_agent.pretrained import resolve_run_dir
    from dcmrl_agent.rl.sac import KLSAC
    from dcmrl_agent.skills.model import load_skill_model

    if not isinstance(record.get("config"), dict) or "skills" not in record:
        raise _policy_error(policy, "its config.json lacks the run's config or its skills")
    config = from_dict(BaselineConfig, record["config"])
    model, cfg = load_skill_model(record["skills"], dev)
    agent = KLSAC(cfg.obs_dim, cfg.latent_dim, config.spirl, prior=model.prior, device=dev, seed=0)
    state = load_checkpoint(os.path.join(resolve_run_dir(policy), CHECKPOINT_NAME), ["agent"], map_location=dev)
    try:
        agent.load_training_state(state["agent"])
    except (RuntimeError, KeyError, ValueError) as err:
        raise _policy_error(policy, f"its checkpoint does not fit its skills ({str(err).splitlines()[0][:120]})") from None
    agent.eval()

    def spirl(_episode: int) -> HighPolicyFn:
        return lambda obs, _idx: agent.policy_dist(obs)

    return SkillVideoPolicy(
        "baseline-spirl", cfg.domain, policy, spirl, _skill_act(model), cfg.horizon, config.latent_bound, cfg.obs_dim,
        cfg.action_dim, record.get("env"), record.get("task"),
    )  # fmt: skip


def _sac_policy(policy: str, record: dict[str, Any], deterministic: bool, dev: torch.device) -> ActionVideoPolicy:
    from dcmrl_agent.pretrained import resolve_run_dir

    path = os.path.join(resolve_run_dir(policy), "sb3_sac.zip")
    if not os.path.isfile(path):
        raise VideoError(f"--policy {policy!r}: no sb3_sac.zip (SAC saves it when its run finishes); finish the run first")
    from stable_baselines3 import SAC

    model = SAC.load(path, device=dev)

    def make_actor(_env: gym.Env, _episode: int) -> Callable[[np.ndarray], np.ndarray]:
        return lambda obs: np.asarray(model.predict(obs, deterministic=deterministic)[0], dtype=np.float32)

    env_id = str(record.get("env"))
    obs_shape, act_shape = model.observation_space.shape or (0,), model.action_space.shape or (0,)
    return ActionVideoPolicy(
        "baseline-sac", domain_of_env(env_id), policy, make_actor, int(obs_shape[0]), int(act_shape[0]), env_id,
        record.get("task"),
    )  # fmt: skip


def _expert_policy(seed: int) -> ActionVideoPolicy:
    def make_actor(env: gym.Env, episode: int) -> Callable[[np.ndarray], np.ndarray]:
        from dcmrl_envs.kitchen.expert import KitchenExpert

        # created after the reset, on the episode's task; randomised from its own generator, no action noise
        return KitchenExpert(env.unwrapped, None, np.random.default_rng([seed, episode, 0xE8]))

    return ActionVideoPolicy(EXPERT, "kitchen", EXPERT, make_actor, note="the scripted expert")
