"""The context diagnostics of meta-training (:mod:`dcmrl_agent.meta.diagnostics`): the share of
posterior sets with a rewarded transition, and the nearest-centroid probe, which must tell tasks
apart only by what differs between them, not by the particular episodes in each task's buffer."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dcmrl_agent.common.collect import EpisodeResult
from dcmrl_agent.common.config import skill_preset
from dcmrl_agent.common.nets import init_params_
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.buffers import TaskBuffers
from dcmrl_agent.meta.config import meta_preset
from dcmrl_agent.meta.diagnostics import context_probe, probe_generator, reward_column, rewarded_share
from dcmrl_agent.skills.model import SkillModel

OBS, LATENT = 4, 10


def agent() -> MetaAgent:
    cfg = dataclasses.replace(meta_preset("smoke"), encoder_hidden=32)
    skill = init_params_(SkillModel(skill_preset("smoke")), torch.Generator().manual_seed(2))
    return MetaAgent(cfg, OBS, LATENT, skill.prior, torch.Generator().manual_seed(0)).eval()


class MeanPool:
    """An agent whose encoder is the mean of the first 5 features of a set (unit scale): it reads
    exactly what differs between sets, so the probe's accuracy depends on the data alone."""

    @staticmethod
    def encoder(sets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = sets[..., :5].mean(-2)
        return mean, torch.zeros_like(mean)


def episode(rng: np.random.Generator, n: int, shift: float = 0.0) -> EpisodeResult:
    f = np.float32
    obs = (rng.normal(size=(n, OBS)) + shift).astype(f)
    return EpisodeResult(
        obs, rng.normal(size=(n, LATENT)).astype(f), np.zeros(n, f), np.zeros(n, f), (obs + 0.1).astype(f), 0.0, False, n
    )


def filled(n_tasks: int, episodes: int, shift: float, seed: int = 0) -> TaskBuffers:
    """Buffers whose task k holds ``episodes`` random episodes, shifted by ``shift * k``."""
    rng = np.random.default_rng(seed)
    cfg = dataclasses.replace(meta_preset("smoke"), encoder_buffer=0)
    b = TaskBuffers(n_tasks, OBS, LATENT, cfg, torch.device("cpu"))
    for k in range(n_tasks):
        for _ in range(episodes):
            b.add(k, episode(rng, 20, shift * k), to_encoder=True)
    return b


def test_rewarded_share_counts_sets_with_any_positive_reward():
    col = reward_column(OBS, LATENT)
    sets = torch.zeros(4, 5, 2 * OBS + LATENT + 2)
    sets[1, 3, col] = 1.0  # one rewarded transition is enough
    sets[2, :, col] = 1.0
    sets[3, 0, col] = -1.0  # a negative reward is not a success
    assert float(rewarded_share(sets, col)) == pytest.approx(0.5)
    assert torch.isnan(rewarded_share(sets[:0], col))


def test_probe_tells_apart_tasks_whose_data_differ():
    out = context_probe(MeanPool(), filled(6, 4, shift=3.0), range(6), 16, 3, probe_generator(0, 1))  # type: ignore[arg-type]
    assert out["diag/probe_accuracy"] == 1.0
    assert len(out["per_task_kl"]) == 6
    assert out["diag/encoder_kl_min"] <= out["diag/encoder_kl_mean"] <= out["diag/encoder_kl_max"]


def test_probe_is_near_chance_when_only_the_episodes_differ():
    # every task's episodes come from one distribution: nothing but the particular episodes tells
    # the buffers apart, and the probe's disjoint halves must not reward recognising them
    b = filled(20, 4, shift=0.0)
    for k in range(20):  # the episodes themselves differ a lot: each is shifted by its own amount
        b.enc[k] = [e + 4.0 * float(np.random.default_rng([k, i]).normal()) for i, e in enumerate(b.enc[k])]
    out = context_probe(MeanPool(), b, range(20), 256, 4, probe_generator(0, 1))  # type: ignore[arg-type]
    assert out["diag/probe_accuracy"] < 0.25  # chance 1/20
    same_pool = [[torch.cat(e)] for e in b.enc]  # one pool per task: the same episodes on both sides
    b.enc = same_pool
    assert context_probe(MeanPool(), b, range(20), 256, 4, probe_generator(0, 1))["diag/probe_accuracy"] > 0.5  # type: ignore[arg-type]


def test_probe_is_seeded_and_leaves_other_generators_alone():
    b, a = filled(4, 3, shift=1.0), agent()
    gen = torch.Generator().manual_seed(5)
    before = gen.get_state()
    x = context_probe(a, b, range(4), 8, 2, probe_generator(3, 7))
    y = context_probe(a, b, range(4), 8, 2, probe_generator(3, 7))
    assert x == y
    assert torch.equal(gen.get_state(), before)
    with pytest.raises(ValueError, match="sets_per_task"):
        context_probe(a, b, range(4), 8, 0, probe_generator(3, 7))


def test_the_context_probe_tool_reads_a_finished_meta_training(tmp_path, untrained_skills, capsys):
    from benchmarks.diagnostics.context_probe import main as probe_main
    from dcmrl_agent.cli import main

    skills = untrained_skills(tmp_path / "skills")
    assert main(["meta-train", "--env", "DCMRLMaze-train10-v0", "--skills", skills, "--preset", "smoke", "--out",
                 str(tmp_path / "meta"), "--device", "cpu", "--no-progress"]) == 0  # fmt: skip
    capsys.readouterr()
    assert probe_main([str(tmp_path / "meta"), "--sizes", "8", "--swap", "2", "--out", str(tmp_path / "p.json")]) == 0
    import json

    (result,) = json.loads((tmp_path / "p.json").read_text())
    assert result["tasks"] == 2 and result["chance"] == 0.5 and result["epoch"] == 2
    cell = result["sizes"]["8"]
    assert 0.0 <= cell["disjoint_halves"] <= 1.0 and 0.0 <= cell["one_pool"] <= 1.0
    swap = result["swap"]
    assert swap["episodes_per_task"] == 2 and 0.0 <= swap["own_context"] <= 1.0 and 0.0 <= swap["other_task_context"] <= 1.0
    d, lo, hi = swap["difference"]
    assert lo <= d <= hi and d == pytest.approx(swap["own_context"] - swap["other_task_context"])
    printed = capsys.readouterr().out
    assert "| 8 |" in printed and "another task's context" in printed
    assert probe_main([str(tmp_path / "nothing")]) == 2


def test_the_frozen_context_tool_runs_the_meta_test_without_updates(tmp_path, untrained_skills, capsys):
    import json

    import pandas as pd

    from benchmarks.diagnostics.frozen_context import main as frozen_main
    from dcmrl_agent.cli import main

    skills = untrained_skills(tmp_path / "skills")
    meta = str(tmp_path / "meta")
    assert main(["meta-train", "--env", "DCMRLMaze-train10-v0", "--skills", skills, "--preset", "smoke", "--out", meta,
                 "--device", "cpu", "--no-progress"]) == 0  # fmt: skip
    out = tmp_path / "frozen"
    argv = [meta, "--env", "DCMRLMaze-train10-v0", "--tasks", "0-1", "--condition-episodes", "2", "--episodes", "2", "--out", str(out)]
    assert frozen_main(argv) == 0
    result = json.loads((out / "frozen_context.json").read_text())
    assert sorted(result["tasks"]) == ["0", "1"] and all(r["episodes"] == 2 for r in result["tasks"].values())
    assert json.loads((out / "task0" / "config.json").read_text())["config"]["gradient_steps"] == 0
    # the conditioning episodes are a trial's of the same seed: the same rows as a plain adapt run
    assert main(["adapt", "--meta", meta, "--env", "DCMRLMaze-train10-v0", "--task", "0", "--condition-episodes", "2",
                 "--episodes", "2", "--out", str(tmp_path / "trial"), "--device", "cpu", "--no-progress"]) == 0  # fmt: skip
    frozen, trial = (pd.read_csv(d / "episodes.csv") for d in (out / "task0", tmp_path / "trial"))
    pd.testing.assert_frame_equal(frozen[frozen.conditioning == 1], trial[trial.conditioning == 1])
    # a second call reads the finished tasks instead of running them again
    stamp = (out / "task0" / "episodes.csv").stat().st_mtime_ns
    capsys.readouterr()
    assert frozen_main(argv) == 0 and (out / "task0" / "episodes.csv").stat().st_mtime_ns == stamp
    assert "| mean |" in capsys.readouterr().out
    # more episodes than a finished task holds is not read as done: resuming it with other settings is refused
    assert frozen_main([*argv[:-4], "--episodes", "3", "--out", str(out)]) == 2
    assert "task0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as bad:
        frozen_main([meta, "--env", "DCMRLMaze-train10-v0", "--tasks", "3-1", "--out", str(out)])
    assert bad.value.code == 2
    assert frozen_main([meta, "--env", "DCMRLKitchen-target-v0", "--tasks", "0", "--out", str(tmp_path / "k")]) == 2
    err = capsys.readouterr().err
    assert "3-1" in err and "kitchen" in err and "Traceback" not in err
