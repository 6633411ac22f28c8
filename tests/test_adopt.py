"""``benchmarks.adopt``: finished stages and continued meta-trainings become a suite's stages only when
they are the planned stage's run in effect; sources are copied, nothing is written without --apply."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest

from benchmarks.adopt import effective, main, planned_config
from benchmarks.stages import DONE, RUN, STAGE, plan
from benchmarks.suite import load_suite

SUITE = """name: adopt-{name}
domain: maze
preset: smoke
dataset: {{preset: smoke, seed: 0}}
skills: pretrained:maze-skills
meta_train_env: DCMRLMaze-train10-v0
target_env: DCMRLMaze-target-v0
tasks: [0]
seeds: [0, 1]
episodes: 3
condition_episodes: 1
methods:
  - {method}
"""


def _suite(tmp_path: Path, name: str, method: str) -> str:
    path = tmp_path / f"{name}.yaml"
    path.write_text(SUITE.format(name=name, method=method))
    return str(path)


def _finish(root: Path, stage, config=None) -> Path:
    folder = root / stage.dir
    (folder / RUN).mkdir(parents=True)
    (folder / STAGE).write_text(json.dumps(config or stage.config))
    (folder / DONE).write_text(json.dumps({"seconds": 1.0}))
    (folder / RUN / "episodes.csv").write_text("episode,success\n0,1\n")
    return folder


def _meta_run(path: Path, stage, epochs: int) -> Path:
    path.mkdir(parents=True)
    record = {k: stage.config[k] for k in ("method", "env", "seed", "skills_sha256")}
    (path / "config.json").write_text(json.dumps({**record, "config": planned_config(stage, {})}))
    with open(path / "progress.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["epoch", "posterior_success"])
        w.writerows([e, 0.5] for e in range(1, epochs + 1))
    return path


def test_epochs_as_an_argument_or_in_the_preset_is_one_stage():
    stage = {"kind": "meta", "method": "dcmrl", "args": ["--epochs", "7", "--no-gqvae"], "settings": {"epochs": 2}, "inputs": ["k"]}
    assert effective(stage) == {"kind": "meta", "method": "dcmrl", "args": ["--no-gqvae"], "settings": {"epochs": 7}}
    trial = {"kind": "trial", "method": "dcmrl", "name": "dcmrl-e7", "args": ["--epochs", "7"], "task": 0, "inputs": ["k"]}
    assert effective(trial) == {"kind": "trial", "method": "dcmrl", "task": 0}  # the meta input says what it adapts
    spirl = {"kind": "trial", "method": "spirl", "name": "spirl", "args": ["--set", "x=1"], "task": 0}
    assert effective(spirl)["args"] == ["--set", "x=1"]  # a single-task method's arguments are its own


def test_adopts_another_suites_stages_and_a_continued_run_and_copies_only(tmp_path, capsys):
    here = _suite(tmp_path, "here", "dcmrl")
    there = _suite(tmp_path, "there", "{name: dcmrl-long, method: dcmrl, args: [--epochs, '2']}")  # the smoke preset's 2
    src, out = tmp_path / "src", tmp_path / "out"
    meta0 = next(s for s in plan(load_suite(there)) if s.kind == "meta" and s.config["seed"] == 0)
    _finish(src, meta0)
    for s in plan(load_suite(there)):
        if s.kind == "trial" and s.config["seed"] == 0:
            _finish(src, s)
    mine = plan(load_suite(here))
    meta1 = next(s for s in mine if s.kind == "meta" and s.config["seed"] == 1)
    run1 = _meta_run(tmp_path / "continued", meta1, epochs=2)
    before = sorted(p.name for p in src.rglob("*"))

    assert main([here, "--out", str(out), "--from", str(src), "--run", f"dcmrl:1={run1}"]) == 0
    assert not out.exists() and "would adopt" in capsys.readouterr().out  # a dry run writes nothing

    assert main([here, "--out", str(out), "--from", str(src), "--run", f"dcmrl:1={run1}", "--apply"]) == 0
    done = {s.dir for s in mine if (out / s.dir / DONE).is_file()}
    # both metas and seed 0's trial (its input, their seed-0 meta, was adopted in the same call); seed 1's
    # trial is the runner's: its meta-training is the continued run, which no finished trial read
    assert done == {s.dir for s in mine if s.kind == "meta" or s.config["seed"] == 0}
    for s in mine:
        if s.dir in done:  # each under the planned key with the planned stage.json
            assert json.loads((out / s.dir / STAGE).read_text()) == s.config
    assert "adopted" in json.loads((out / meta1.dir / DONE).read_text())
    assert (out / meta1.dir / RUN / "progress.csv").is_file()
    assert sorted(p.name for p in src.rglob("*")) == before  # the sources are untouched


def test_apply_is_refused_while_a_runner_writes_the_folder(tmp_path, capsys):
    from benchmarks.run import RUNNER_LOCK
    from dcmrl_agent.common.locks import lock_folder

    here = _suite(tmp_path, "here", "dcmrl")
    out = tmp_path / "out"
    meta1 = next(s for s in plan(load_suite(here)) if s.kind == "meta" and s.config["seed"] == 1)
    run1 = _meta_run(tmp_path / "continued", meta1, epochs=2)
    held = lock_folder(tmp_path, f".out{RUNNER_LOCK}")  # what benchmarks.run takes for --out OUT
    try:
        assert main([here, "--out", str(out), "--run", f"dcmrl:1={run1}", "--apply"]) == 2
    finally:
        os.close(held)
    assert "a runner is writing it" in capsys.readouterr().err and not (out / meta1.dir).exists()
    assert main([here, "--out", str(out), "--run", f"dcmrl:1={run1}", "--apply"]) == 0  # once it has stopped


def test_refuses_a_run_that_is_not_the_planned_one_and_a_trial_of_another_meta(tmp_path, capsys):
    here = _suite(tmp_path, "here", "dcmrl")
    there = _suite(tmp_path, "there", "{name: dcmrl, method: dcmrl, args: [--no-gqvae]}")  # another meta-training
    src, out = tmp_path / "src", tmp_path / "out"
    for s in plan(load_suite(there)):
        if s.config["seed"] == 0:
            _finish(src, s)
    mine = plan(load_suite(here))
    meta1 = next(s for s in mine if s.kind == "meta" and s.config["seed"] == 1)
    short = _meta_run(tmp_path / "short", meta1, epochs=1)
    assert main([here, "--out", str(out), "--from", str(src), "--run", f"dcmrl:1={short}", "--apply"]) == 1
    text = capsys.readouterr().out
    assert "refused:" in text and "1 epochs in progress.csv, the planned stage runs 2" in text
    assert "0 stage(s)" in text and not any(out.rglob(DONE))

    other = tmp_path / "other-seed"
    _meta_run(other, meta1, epochs=2)
    record = json.loads((other / "config.json").read_text())
    record["config"]["lr"] = 1.0
    (other / "config.json").write_text(json.dumps(record))
    assert main([here, "--out", str(out), "--run", f"dcmrl:1={other}"]) == 1
    assert "differs from the planned stage's in lr" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["--run", "dcmrl1=/x"], "expected NAME:SEED=PATH"),
    (["--from", "/nonexistent/folder"], "--from /nonexistent/folder: no such folder"),
    (["--run", "dcmrl:1=/nonexistent/run"], "no such folder"),
])  # fmt: skip
def test_bad_arguments_get_one_line(tmp_path, capsys, argv, needle):
    here = _suite(tmp_path, "here", "dcmrl")
    try:
        code = main([here, "--out", str(tmp_path / "out"), *argv])
    except SystemExit as stop:  # argparse's own one-line error
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1
