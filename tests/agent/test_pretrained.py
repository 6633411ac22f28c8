"""The models shipped inside the package: pretrained:NAME works wherever a run directory is expected."""

from __future__ import annotations

import json

import pytest

from dcmrl_agent.cli import main
from dcmrl_agent.common.utils import read_csv
from dcmrl_agent.pretrained import INDEX, ROOT, list_pretrained, resolve_run_dir

SHIPPED = ("maze-skills", "maze-simpl", "maze-dcmrl", "kitchen-skills", "kitchen-dcmrl")


def test_the_shipped_models_are_listed_small_and_recorded(capsys):
    names = [m["name"] for m in list_pretrained()]
    assert sorted(names) == sorted(SHIPPED)
    size = sum(p.stat().st_size for p in ROOT.rglob("*") if p.is_file() and p.suffix in (".pt", ".json"))
    assert size < 8e6  # a few MB at most
    for m in json.loads(INDEX.read_text())["models"]:
        assert m["command"] and m["stage"] in ("pretrain-skills", "meta-train")
    assert main(["pretrained", "list"]) == 0
    out = capsys.readouterr().out
    assert all(f"pretrained:{n}" in out for n in SHIPPED)


def test_meta_learners_name_their_skills_portably():
    for name, skills, env in (("maze-simpl", "maze-skills", "DCMRLMaze-train-v0"), ("maze-dcmrl", "maze-skills", "DCMRLMaze-train-v0"),
                              ("kitchen-dcmrl", "kitchen-skills", "DCMRLKitchen-train-v0")):
        record = json.loads((ROOT / name / "config.json").read_text())
        assert record["skills"] == f"pretrained:{skills}" and record["env"] == env


def test_an_unknown_name_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="shipped: kitchen-dcmrl, kitchen-skills, maze-dcmrl, maze-simpl, maze-skills"):
        resolve_run_dir("pretrained:nope")
    assert main(["adapt", "--meta", "pretrained:nope", "--env", "DCMRLMaze-target-v0", "--task", "0", "--out", str(tmp_path / "a")]) == 2
    assert "no pretrained model 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize("meta", ["pretrained:maze-simpl", "pretrained:maze-dcmrl"])
def test_adapt_a_pretrained_meta_learner(meta, tmp_path):
    out = tmp_path / "adapt"
    assert main(["adapt", "--meta", meta, "--env", "DCMRLMaze-target-v0", "--task", "0", "--preset", "smoke",
                 "--out", str(out), "--device", "cpu", "--no-progress"]) == 0  # fmt: skip
    rows = read_csv(out / "episodes.csv")
    assert [r["conditioning"] for r in rows] == ["1", "1", "0", "0"]
    assert json.loads((out / "config.json").read_text())["meta"] == meta  # recorded portably


def test_evaluate_and_spirl_take_the_pretrained_skills(tmp_path):
    assert main(["evaluate", "skills", "--skills", "pretrained:maze-skills", "--episodes", "1", "--steps", "50",
                 "--out", str(tmp_path / "eval")]) == 0  # fmt: skip
    assert (tmp_path / "eval" / "coverage.json").exists()
    assert main(["baseline", "spirl", "--env", "DCMRLMaze-target-v0", "--task", "0", "--skills", "pretrained:maze-skills",
                 "--episodes", "1", "--preset", "smoke", "--out", str(tmp_path / "spirl"), "--device", "cpu"]) == 0  # fmt: skip
    assert len(read_csv(tmp_path / "spirl" / "episodes.csv")) == 1


def test_shipped_meta_learners_load_with_the_critic_they_were_trained_with():
    from dcmrl_agent.meta.agent import load_meta_agent

    # maze-simpl was recorded before the switch existed: it valued the raw skill sample
    assert not load_meta_agent("pretrained:maze-simpl")[0].config.critic_clips_skills
    assert load_meta_agent("pretrained:maze-dcmrl")[0].config.critic_clips_skills


def test_the_shipped_kitchen_meta_learner_adapts_and_acts(tmp_path):
    """The kitchen model: adapt on a target ordering from the CLI, and act from Python."""
    import gymnasium as gym

    import dcmrl_agent

    out = tmp_path / "adapt"
    assert main(["adapt", "--meta", "pretrained:kitchen-dcmrl", "--env", "DCMRLKitchen-target-v0", "--task", "1",
                 "--preset", "smoke", "--out", str(out), "--device", "cpu", "--no-progress"]) == 0  # fmt: skip
    assert [r["conditioning"] for r in read_csv(out / "episodes.csv")] == ["1", "1", "0", "0"]
    agent = dcmrl_agent.load("pretrained:kitchen-dcmrl")
    env = gym.make("DCMRLKitchen-target-v0", max_episode_steps=30)
    obs, _ = env.reset(seed=0)
    agent.reset(seed=0)
    action, _ = agent.predict(obs)
    assert env.action_space.contains(action.astype(env.action_space.dtype))
    env.close()
