"""Fixtures of the agent tests: a tiny maze dataset written in a temporary Minari directory."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

import dcmrl_envs  # noqa: F401  (registers the env ids)
from dcmrl_envs.maze.planner import WaypointController

TINY_DATASET_ID = "dcmrltest/maze-tiny-v0"


@pytest.fixture(autouse=True)
def _few_threads():
    """Tests share a 2-core machine: one intra-op thread."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def write_maze_dataset(dataset_id: str, episodes: int, steps: int, seed: int) -> None:
    """Write ``episodes`` WaypointController episodes of at most ``steps`` steps as a Minari dataset.

    Builds complete :class:`minari.data_collector.EpisodeBuffer` objects and hands them to
    ``minari.create_dataset_from_buffers`` (no jax needed, unlike ``EpisodeBuffer.add_step_data``).
    Small action noise from ``np.random.default_rng(seed)`` makes the data less regular.
    """
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    env = gym.make("DCMRLMaze-train-v0")
    rng = np.random.default_rng(seed)
    buffers = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed * 1000 + ep, options={"task_id": (7 * ep + seed) % 40})  # spread goals
        controller = WaypointController(env.unwrapped.layout, env.unwrapped.task.goal)
        observations, actions, rewards, terms, truncs = [obs], [], [], [], []
        for t in range(steps):
            action = np.clip(controller(obs) + rng.normal(0, 0.1, size=2), -1, 1).astype(np.float32)
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(float(reward))
            terms.append(bool(terminated))
            truncs.append(bool(truncated) or (t == steps - 1 and not terminated))
            if terminated or truncated:
                break
        buffers.append(
            EpisodeBuffer(
                id=ep,
                observations=np.asarray(observations),
                actions=np.asarray(actions),
                rewards=rewards,
                terminations=terms,
                truncations=truncs,
                infos={},
            )
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(dataset_id, buffers, env=env, algorithm_name="WaypointController")
    env.close()


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    """An empty ``MINARI_DATASETS_PATH`` for the test."""
    root = tmp_path / "minari"
    root.mkdir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


@pytest.fixture
def tiny_dataset(minari_root):
    """A 6-episode maze dataset (<= 150 steps each); returns its id."""
    write_maze_dataset(TINY_DATASET_ID, episodes=6, steps=150, seed=0)
    return TINY_DATASET_ID


def write_untrained_skills(directory) -> str:
    """A ``pretrain-skills`` run directory holding an untrained smoke skill model (no dataset needed)."""
    import os

    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, save_checkpoint, save_config_json
    from dcmrl_agent.common.config import skill_preset, to_dict
    from dcmrl_agent.common.nets import init_params_
    from dcmrl_agent.skills.model import STAGE, SkillModel

    os.makedirs(directory)
    cfg = skill_preset("smoke")
    save_config_json(directory, {"stage": STAGE, "dataset_id": "none", "seed": 0, "config": to_dict(cfg)})
    model = init_params_(SkillModel(cfg), torch.Generator().manual_seed(0))
    save_checkpoint(os.path.join(directory, CHECKPOINT_NAME), {"model": model.state_dict()})
    return str(directory)


def write_untrained_meta_run(root, **changes) -> str:
    """A meta-training run directory ``root/meta`` (skills in ``root/skills``) holding an untrained
    smoke agent; for tests of what reads a meta run (adaptation) without meta-training first."""
    import dataclasses
    import os

    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, save_checkpoint, save_config_json
    from dcmrl_agent.common.config import to_dict
    from dcmrl_agent.meta.agent import MetaAgent
    from dcmrl_agent.meta.config import STAGE, meta_preset
    from dcmrl_agent.skills.model import load_skill_model

    skills = write_untrained_skills(os.path.join(root, "skills"))
    model, scfg = load_skill_model(skills)
    cfg = dataclasses.replace(meta_preset("smoke"), **changes)
    agent = MetaAgent(cfg, scfg.obs_dim, scfg.latent_dim, model.prior, torch.Generator().manual_seed(0))
    meta = os.path.join(root, "meta")
    os.makedirs(meta)
    record = {"stage": STAGE, "method": cfg.method, "preset": "smoke", "env": "DCMRLMaze-train10-v0",
              "skills": os.path.abspath(skills), "seed": 0, "task_ids": [0, 1], "config": to_dict(cfg)}  # fmt: skip
    save_config_json(meta, record)
    save_checkpoint(os.path.join(meta, CHECKPOINT_NAME), {"agent": agent.agent_state(), "epoch": 1})
    return meta


@pytest.fixture
def untrained_skills():
    """:func:`write_untrained_skills`, as a fixture."""
    return write_untrained_skills


@pytest.fixture
def untrained_meta_run():
    """:func:`write_untrained_meta_run`, as a fixture."""
    return write_untrained_meta_run
