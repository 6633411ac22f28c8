import json

import pytest

from dcmrl_agent.cli import build_parser, main
from dcmrl_agent.utils import read_csv


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "pretrain-skills" in out and "baseline" in out
    assert build_parser().parse_args(["baseline", "sac", "--env", "E", "--task", "1", "--out", "o"]).device == "auto"


def test_pretrain_then_spirl_baseline(tiny_dataset, tmp_path, capsys):
    skills = tmp_path / "skills"
    args = ["pretrain-skills", "--dataset", tiny_dataset, "--preset", "smoke", "--seed", "0", "--out", str(skills)]
    assert main([*args, "--device", "cpu", "--no-progress"]) == 0
    assert json.loads((skills / "config.json").read_text())["stage"] == "pretrain-skills"
    assert main([*args, "--no-progress"]) == 2  # no overwrite without --resume
    assert "--resume" in capsys.readouterr().err
    assert main([*args, "--no-progress", "--resume"]) == 0  # already finished: nothing to do

    out = tmp_path / "spirl"
    assert main(["baseline", "spirl", "--env", "DCMRLMaze-target-v0", "--task", "2", "--skills", str(skills),
                 "--episodes", "2", "--preset", "smoke", "--seed", "1", "--out", str(out), "--device", "cpu"]) == 0  # fmt: skip
    rows = read_csv(out / "episodes.csv")
    assert [r["episode"] for r in rows] == ["0", "1"]
    assert list(rows[0]) == ["episode", "env_steps", "return", "success"]
    assert int(rows[1]["env_steps"]) == 200  # the smoke preset's 100-step episodes


def test_missing_dataset_is_a_clean_error(minari_root, tmp_path, capsys):
    assert main(["pretrain-skills", "--dataset", "dcmrltest/none-v0", "--preset", "smoke", "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    assert "cannot load Minari dataset" in capsys.readouterr().err


@pytest.mark.slow
def test_sac_baseline(tmp_path):
    out = tmp_path / "sac"
    assert main(["baseline", "sac", "--env", "DCMRLMaze-target-v0", "--task", "0", "--episodes", "2",
                 "--preset", "smoke", "--seed", "0", "--out", str(out), "--device", "cpu"]) == 0  # fmt: skip
    rows = read_csv(out / "episodes.csv")
    assert len(rows) == 2 and rows[-1]["env_steps"] == "200"


def test_episode_fields_and_subtasks():
    from dcmrl_agent.utils import episode_fields, subtasks_of

    assert episode_fields("DCMRLMaze-target-v0") == ("episode", "env_steps", "return", "success")
    assert episode_fields("DCMRLKitchen-target-v0", ("conditioning",))[-2:] == ("subtasks", "conditioning")
    assert subtasks_of({"completed": ("microwave", "kettle")}) == 2 and subtasks_of({}) == 0
