import json

import numpy as np
import pytest

from dcmrl_agent.cli import main
from dcmrl_agent.common.checkpoint import CheckpointError
from dcmrl_agent.skills.evaluate import coverage_stats, episode_seeds, rollout_random, visit_counts

LAYOUT = np.array(
    [
        [1, 1, 1, 1, 1],
        [1, 0, 0, 0, 1],
        [1, 0, 1, 0, 1],
        [1, 1, 1, 1, 1],
    ],
    dtype=np.int8,
)  # 5 free cells


def test_coverage_counts_free_cells_of_each_position():
    a = np.array([[1.0, 1.0], [1.2, 1.4], [1.0, 2.4], [1.0, 2.6]])  # cells (1,1), (1,1), (1,2), (1,3)
    b = np.array([[2.0, 1.0], [2.0, 2.0]])  # (2,1) free, (2,2) a wall: not counted
    counts = visit_counts(a, LAYOUT)
    assert counts[1, 1] == 2 and counts[1, 2] == 1 and counts[1, 3] == 1 and counts.sum() == 4
    stats, total = coverage_stats([a, b], LAYOUT)
    assert stats.cells_visited == 4 and stats.coverage == pytest.approx(4 / 5)
    assert stats.per_episode == pytest.approx([3 / 5, 1 / 5]) and stats.per_episode_mean == pytest.approx(2 / 5)
    assert stats.steps == 3 and total.sum() == 6
    assert stats.mean_max_distance == pytest.approx((np.hypot(0.0, 1.6) + 1.0) / 2)


def test_random_rollouts_are_seeded_and_run_the_full_budget():
    a = rollout_random("DCMRLMaze-train-v0", episodes=2, steps=30, seed=3)
    b = rollout_random("DCMRLMaze-train-v0", episodes=2, steps=30, seed=3)
    assert [p.shape for p in a] == [(31, 2), (31, 2)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], a[1])
    assert episode_seeds(3, 2) == episode_seeds(3, 2) != episode_seeds(4, 2)


def test_evaluate_skills_command(tiny_dataset, tmp_path, capsys):
    skills = tmp_path / "skills"
    assert main(["pretrain-skills", "--dataset", tiny_dataset, "--preset", "smoke", "--seed", "0", "--out", str(skills),
                 "--device", "cpu", "--no-progress"]) == 0  # fmt: skip
    out = tmp_path / "cov"
    args = ["evaluate", "skills", "--skills", str(skills), "--env", "DCMRLMaze-train-v0", "--episodes", "2",
            "--steps", "40", "--seed", "1", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    assert "prior skills" in capsys.readouterr().out
    result = json.loads((out / "coverage.json").read_text())
    assert (out / "coverage.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert result["free_cells"] == 292 and result["steps"] == 40 and result["horizon"] == 10
    for key in ("prior_skills", "random"):
        stats = result[key]
        assert len(stats["per_episode"]) == 2 and 0 < stats["coverage"] <= 1 and stats["steps"] == 40
        assert stats["coverage"] >= stats["per_episode_mean"] - 1e-12

    # nothing overwritten without --overwrite; same numbers with it (everything is seeded)
    assert main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0
    assert json.loads((out / "coverage.json").read_text()) == result

    # skills of another domain are refused before anything is loaded or written
    config = json.loads((skills / "config.json").read_text())
    config["config"]["domain"] = "kitchen"
    (skills / "config.json").write_text(json.dumps(config))
    assert main([*args[:-1], str(tmp_path / "cov2")]) == 2  # "kitchen skills" are evaluated in a kitchen env only
    assert "not a dcmrl kitchen env" in capsys.readouterr().err and not (tmp_path / "cov2").exists()
    from dcmrl_agent.skills.evaluate import evaluate_skills

    with pytest.raises(CheckpointError, match="maze skills"):
        evaluate_skills(skills, "DCMRLMaze-train-v0", tmp_path / "cov3", episodes=1, steps=10)


def test_evaluate_needs_a_skill_run(tmp_path, capsys):
    assert main(["evaluate", "skills", "--skills", str(tmp_path), "--out", str(tmp_path / "o"), "--episodes", "1"]) == 2
    assert "config.json" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ kitchen
def test_subtask_stats_count_each_subtask_once_per_episode():
    from dcmrl_agent.skills.evaluate_kitchen import subtask_stats

    names = ("microwave", "kettle", "light switch")
    stats = subtask_stats([["kettle", "microwave"], [], ["kettle"]], names, steps=280)
    assert stats.per_subtask == pytest.approx({"microwave": 1 / 3, "kettle": 2 / 3, "light switch": 0.0})
    assert stats.mean_completed == pytest.approx(1.0) and stats.any_rate == pytest.approx(2 / 3)
    assert stats.per_episode[0] == ["kettle", "microwave"] and stats.steps == 280
    with pytest.raises(ValueError, match="unknown subtasks"):
        subtask_stats([["dishwasher"]], names, steps=1)


@pytest.fixture
def kitchen_skills(tmp_path):
    import torch

    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, save_checkpoint, save_config_json
    from dcmrl_agent.common.config import skill_preset, to_dict
    from dcmrl_agent.common.nets import init_params_
    from dcmrl_agent.skills.model import STAGE, SkillModel

    out = tmp_path / "kitchen-skills"
    out.mkdir()
    cfg = skill_preset("smoke", "kitchen")
    save_config_json(out, {"stage": STAGE, "dataset_id": "none", "seed": 0, "config": to_dict(cfg)})
    save_checkpoint(out / CHECKPOINT_NAME, {"model": init_params_(SkillModel(cfg), torch.Generator().manual_seed(0)).state_dict()})
    return out


def test_evaluate_kitchen_skills_command(kitchen_skills, tmp_path, capsys):
    from dcmrl_envs.tasks import KITCHEN_SUBTASKS

    out = tmp_path / "sub"
    args = ["evaluate", "skills", "--skills", str(kitchen_skills), "--episodes", "2", "--steps", "20", "--seed", "1",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0  # the kitchen env is the default for kitchen skills
    assert "subtasks completed per episode" in capsys.readouterr().out
    result = json.loads((out / "subtasks.json").read_text())
    assert (out / "subtasks.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert result["env"] == "DCMRLKitchen-train-v0" and result["steps"] == 20 and result["episodes"] == 2
    for key in ("prior_skills", "random"):
        stats = result[key]
        assert list(stats["per_subtask"]) == list(KITCHEN_SUBTASKS) and len(stats["per_episode"]) == 2
        assert all(0.0 <= v <= 1.0 for v in stats["per_subtask"].values())
        assert stats["mean_completed"] == pytest.approx(sum(stats["per_subtask"].values()))

    assert main(args) == 2  # nothing overwritten without --overwrite; the same numbers with it
    assert "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0
    assert json.loads((out / "subtasks.json").read_text()) == result

    assert main([*args[:-1], str(tmp_path / "maze"), "--env", "DCMRLMaze-train-v0"]) == 2
    assert "not a dcmrl kitchen env" in capsys.readouterr().err and not (tmp_path / "maze").exists()
