"""Provenance on reuse: a meta-trained run's skills are checked by content (sha256) at their recorded path too,
``pretrain-skills --resume`` checks the dataset's content, and ``adapt`` says when the meta run is unfinished."""

from __future__ import annotations

import json
import os

import pytest
import torch

from dcmrl_agent.cli import main
from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, CheckpointError, save_checkpoint
from dcmrl_agent.common.config import skill_preset
from dcmrl_agent.common.nets import init_params_
from dcmrl_agent.meta.agent import load_meta_agent
from dcmrl_agent.skills.model import SkillModel
from tests.agent.conftest import write_maze_dataset, write_untrained_meta_run


def test_replaced_skills_at_the_recorded_path_are_refused(tmp_path):
    from dcmrl_agent.skills.model import skills_digest

    meta = write_untrained_meta_run(tmp_path)
    record = json.loads((tmp_path / "meta" / "config.json").read_text())
    record["skills_sha256"] = skills_digest(tmp_path / "skills")  # what meta-train records
    (tmp_path / "meta" / "config.json").write_text(json.dumps(record))
    load_meta_agent(meta)  # the same skills: fine
    other = init_params_(SkillModel(skill_preset("smoke")), torch.Generator().manual_seed(1)).state_dict()
    save_checkpoint(tmp_path / "skills" / CHECKPOINT_NAME, {"model": other})  # continued or replaced skills
    with pytest.raises(CheckpointError, match="changed since .* was meta-trained with them"):
        load_meta_agent(meta)


def test_adapt_notes_an_unfinished_meta_run(tmp_path, capsys):
    meta = write_untrained_meta_run(tmp_path)
    record = json.loads((tmp_path / "meta" / "config.json").read_text())
    (tmp_path / "meta" / "progress.csv").write_text("epoch,train_success\n1,0.0\n")
    assert record["config"]["epochs"] > 1
    main(["adapt", "--meta", meta, "--env", "DCMRLMaze-target-v0", "--task", "0", "--print-config"])
    err = capsys.readouterr().err
    assert "is unfinished (epoch 1 of" in err and len(err.strip().splitlines()) == 1


def test_pretrain_resume_on_a_regenerated_dataset_is_refused(minari_root, tmp_path, capsys):
    import shutil

    write_maze_dataset("dcmrltest/maze-tiny-v0", episodes=6, steps=150, seed=0)
    out = tmp_path / "s"
    argv = ["pretrain-skills", "--dataset", "dcmrltest/maze-tiny-v0", "--preset", "smoke", "--out", str(out), "--device", "cpu",
            "--no-progress", "--epochs", "0.5"]  # fmt: skip
    assert main(argv) == 0
    assert json.loads((out / "config.json").read_text())["dataset_sha256"]
    shutil.rmtree(minari_root / "dcmrltest" / "maze-tiny-v0")
    write_maze_dataset("dcmrltest/maze-tiny-v0", episodes=6, steps=150, seed=1)  # the same id, another seed
    capsys.readouterr()
    assert main([*argv[:-1], "1", "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "dataset_sha256" in err, err
    assert os.path.exists(out / CHECKPOINT_NAME)


def test_every_shipped_meta_model_records_its_shipped_skills():
    """The shipped meta-learners name shipped skills and record that file's SHA-256, so loading them
    checks the skills like any run's (no exemption for shipped models)."""
    from dcmrl_agent.common.checkpoint import file_digest, load_config_json
    from dcmrl_agent.pretrained import list_pretrained, resolve_run_dir

    metas = [m for m in list_pretrained() if m["stage"] == "meta-train"]
    assert metas
    for model in metas:
        record = load_config_json(resolve_run_dir(f"pretrained:{model['name']}"))
        skills = resolve_run_dir(record["skills"])
        assert record["skills_sha256"] == file_digest(os.path.join(skills, "checkpoint.pt")), model["name"]


def test_a_meta_run_on_shipped_skills_that_changed_is_refused(tmp_path):
    import shutil

    from dcmrl_agent.pretrained import resolve_run_dir

    run = tmp_path / "meta"
    shutil.copytree(resolve_run_dir("pretrained:maze-dcmrl"), run)
    record = json.loads((run / "config.json").read_text())
    load_meta_agent(run)  # as shipped: the skills match
    record["skills_sha256"] = "0" * 64  # trained on other weights of pretrained:maze-skills
    (run / "config.json").write_text(json.dumps(record))
    with pytest.raises(CheckpointError, match="changed since"):
        load_meta_agent(run)
