"""The benchmark runner and report: suites, stage sharing, resume, statistics, both backends."""

from __future__ import annotations

import csv
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from benchmarks import run as runner
from benchmarks import stages as stages_mod
from benchmarks.report import load_runs, summarise
from benchmarks.report import main as report_main
from benchmarks.stages import DONE, FAILED, RUN, STAGE, plan
from benchmarks.stats import bootstrap_ci, iqm, smooth, value_at
from benchmarks.suite import SUITES_DIR, SuiteError, load_suite, parse_suite

SMALL = {
    "name": "tiny",
    "domain": "maze",
    "preset": "smoke",
    "dataset": {"preset": "smoke", "seed": 0},
    "meta_train_env": "DCMRLMaze-train10-v0",
    "target_env": "DCMRLMaze-target-v0",
    "tasks": [0, 1],
    "seeds": [0],
    "episodes": 2,
    "condition_episodes": 1,
    "methods": ["sac", "spirl"],
}


def write_suite(tmp_path: Path, data: dict) -> str:
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


# ---------------------------------------------------------------------------------------------- suites
def test_every_shipped_suite_parses():
    names = sorted(p.stem for p in SUITES_DIR.glob("*.yaml"))
    for required in ("maze-smoke", "maze-quick", "kitchen-quick", "maze-paper", "kitchen-paper",
                     "maze-alignment", "maze-ntasks", "kitchen-ablations"):
        assert required in names
    for name in names:
        suite = load_suite(name)
        assert suite.name == name and plan(suite)
    paper = load_suite("maze-paper")
    assert paper.targets[0].tasks == tuple(range(10)) and paper.seeds == tuple(range(5))
    alignment = load_suite("maze-alignment")
    assert [t.env for t in alignment.targets] == ["DCMRLMaze-top-target-v0", "DCMRLMaze-bottom-target-v0"]
    assert alignment.meta_train_env == "DCMRLMaze-top-train-v0"


@pytest.mark.parametrize(
    "change, field",
    [
        ({"domain": "ocean"}, "'domain'"),
        ({"preset": "huge"}, "'preset'"),
        ({"tasks": []}, "'tasks'"),
        ({"tasks": [0, 0]}, "'tasks'"),
        ({"seeds": "0"}, "'seeds'"),
        ({"episodes": "many"}, "'episodes'"),
        ({"condition_episodes": 5}, "'condition_episodes'"),
        ({"target_env": "DCMRLKitchen-target-v0"}, "'target_env'"),
        ({"methods": ["sac", "ppo"]}, "'methods[1].method'"),
        ({"methods": [{"method": "sac", "colour": "red"}]}, "'methods[0]' has unknown key"),
        ({"methods": [{"method": "sac", "meta_train_env": "DCMRLMaze-train-v0"}]}, "'methods[0].meta_train_env'"),
        ({"methods": ["sac", "sac"]}, "repeats a name"),
        ({"budget": 3}, "unknown field(s) ['budget']"),
    ],
)
def test_malformed_suites_name_the_field(change, field):
    with pytest.raises(SuiteError) as err:
        parse_suite({**SMALL, **change})
    assert field in str(err.value)


def test_missing_field_and_unknown_suite():
    data = dict(SMALL)
    del data["meta_train_env"]
    with pytest.raises(SuiteError, match="missing field 'meta_train_env'"):
        parse_suite(data)
    with pytest.raises(SuiteError, match="no suite 'nope'"):
        load_suite("nope")


def test_stages_are_shared_and_keyed_by_config():
    suite = parse_suite({**SMALL, "methods": ["sac", "spirl", "simpl", "dcmrl"], "seeds": [0, 1]})
    stages = plan(suite)
    kinds = [s.kind for s in stages]
    assert kinds.count("dataset") == 1 and kinds.count("skills") == 1  # shared by every method and seed
    assert kinds.count("meta") == 2 * 2  # (simpl, dcmrl) x 2 seeds, shared by both target tasks
    assert kinds.count("trial") == 4 * 2 * 2
    keys = {s.key: s for s in stages}
    for s in stages:  # inputs come first
        assert all(stages.index(keys[d]) < stages.index(s) for d in s.deps)
    # a different preset gives other folders; the same suite gives the same ones
    assert [s.dir for s in plan(suite)] == [s.dir for s in stages]
    other = plan(parse_suite({**SMALL, "preset": "quick"}))
    shared = {s.dir for s in other} & {s.dir for s in stages}
    assert [d.split("/")[0] for d in shared] == ["dataset"]  # the dataset does not depend on the agent preset
    one_meta = plan(parse_suite({**SMALL, "methods": ["dcmrl"], "seeds": [0, 1], "meta_seed": 0}))
    assert [s.kind for s in one_meta].count("meta") == 1  # both trial seeds adapt the one meta-training
    assert {s.deps for s in one_meta if s.kind == "trial"} == {(one_meta[2].key,)}
    pearl = plan(parse_suite({**SMALL, "methods": ["pearl", "pearl-ft", "pearl-sac"], "env_kwargs": {"reward_type": "dense"}}))
    assert [s.kind for s in pearl].count("meta") == 1 and "skills" not in [s.kind for s in pearl]  # shared, no skills
    assert all(s.config["env_kwargs"] == {"reward_type": "dense"} for s in pearl)
    with pytest.raises(SuiteError, match="env_kwargs"):
        parse_suite({**SMALL, "env_kwargs": {"reward_type": "dense"}})  # sac and spirl take no env kwargs
    sac_only = plan(parse_suite({**SMALL, "methods": ["sac"]}))
    assert [s.kind for s in sac_only] == ["trial", "trial"]  # SAC needs no dataset or skills


# ---------------------------------------------------------------------------------------------- running
def test_run_resume_skips_finished_and_reruns_a_broken_trial(tmp_path, monkeypatch):
    suite = write_suite(tmp_path, SMALL)
    out = tmp_path / "out"
    real = stages_mod.run_stage
    broken = "task1"

    def flaky(config, stage_dir, inputs, threads=0):
        if config["kind"] == "trial" and config["method"] == "spirl" and broken in stage_dir:
            raise RuntimeError("deliberately broken")
        return real(config, stage_dir, inputs, threads)

    monkeypatch.setattr(runner, "run_stage", flaky)
    assert runner.main([suite, "--out", str(out), "--no-progress"]) == 1
    summary = json.loads((out / "run_summary.json").read_text())
    assert summary["ran"] == 5 and list(summary["failed"]) == [s for s in summary["failed"] if "spirl" in s and broken in s]
    assert set(json.loads((out / "plan.json").read_text())["stages"]) == {s.dir for s in plan(load_suite(suite))}
    failed_dirs = [p.parent for p in out.glob("trial/**/" + FAILED)]
    assert len(failed_dirs) == 1 and "deliberately broken" in (failed_dirs[0] / FAILED).read_text()

    monkeypatch.setattr(runner, "run_stage", real)
    done_before = {p: p.stat().st_mtime_ns for p in out.glob("**/" + DONE)}
    assert runner.main([suite, "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "run_summary.json").read_text())
    assert summary["ran"] == 1 and summary["skipped"] == 5 and summary["failed"] == {}
    assert all(p.stat().st_mtime_ns == t for p, t in done_before.items())  # finished stages untouched
    assert not list(out.glob("**/" + FAILED))

    # the report reads every trial
    assert report_main([str(out)]) == 0
    rows = list(csv.DictReader((out / "results_tidy.csv").open()))
    assert {r["method"] for r in rows} == {"sac", "spirl"} and len(rows) == 2 * 2 * 2
    for name in ("results.md", "curves.png", "curves.svg"):
        assert (out / name).stat().st_size > 100


def test_maze_smoke_suite_end_to_end(tmp_path):
    out = tmp_path / "smoke"
    assert runner.main(["maze-smoke", "--out", str(out), "--no-progress", "--report"]) == 0
    runs = load_runs(out)
    assert {r["method"] for r in runs} == {"sac", "spirl", "simpl", "dcmrl", "pearl", "pearl-ft", "mtrl"}
    assert all(len(r["episode"]) == 3 for r in runs)  # the same budget, conditioning episodes included
    for method in ("dcmrl", "pearl", "pearl-ft"):
        assert [r["conditioning"].tolist() for r in runs if r["method"] == method] == [[1, 0, 0]]
    assert len([p for p in (out / "meta").iterdir() if p.name.startswith("pearl-")]) == 1  # pearl and pearl-ft share it
    tidy = (out / "results_tidy.csv").read_text()
    assert all(f"\n{m}," in tidy for m in ("pearl", "pearl-ft", "mtrl"))
    assert "| DCMRLMaze-target-v0 | dcmrl |" in (out / "results.md").read_text()
    assert (out / "trajectories.png").stat().st_size > 1000  # the adaptation runs saved their paths
    assert (out / "meta_training.png").stat().st_size > 1000


def test_ray_backend_runs_the_same_stages(tmp_path):
    pytest.importorskip("ray")
    short = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # Ray's socket paths must stay short
    try:
        import os

        os.environ["RAY_TMPDIR"] = str(short)
        suite = write_suite(tmp_path, {**SMALL, "methods": ["sac"], "tasks": [0]})
        out = tmp_path / "ray"
        assert runner.main([suite, "--out", str(out), "--backend", "ray", "--workers", "1", "--no-progress"]) == 0
        runs = load_runs(out)
        assert len(runs) == 1 and runs[0]["method"] == "sac" and len(runs[0]["episode"]) == 2
    finally:
        os.environ.pop("RAY_TMPDIR", None)
        shutil.rmtree(short, ignore_errors=True)


def test_runner_argument_errors(capsys):
    assert runner.main(["maze-smoke", "--gpus-per-trial", "1"]) == 2
    assert "need --backend ray" in capsys.readouterr().err
    assert runner.main(["nope"]) == 2


# ---------------------------------------------------------------------------------------------- statistics
def test_iqm_and_bootstrap_on_known_values():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm([0, 0, 0, 100]) == pytest.approx(0.0)  # the outlier is cut
    point, low, high = bootstrap_ci([0.0, 1.0] * 10, seed=1)
    assert point == 0.5 and 0.25 < low < 0.5 < high < 0.75
    assert bootstrap_ci([0.0, 1.0] * 10, seed=1) == (point, low, high)  # seeded
    assert bootstrap_ci([0.7]) == (0.7, 0.7, 0.7)
    assert all(np.isnan(bootstrap_ci([])))


def test_smoothing_and_value_at():
    curve = [0, 0, 1, 1, 1]
    assert value_at(curve, 5, window=2) == 1.0 and value_at(curve, 3, window=3) == pytest.approx(1 / 3)
    assert np.isnan(value_at(curve, 6))
    np.testing.assert_allclose(smooth(curve, 2), [0, 0, 0.5, 1, 1])


def _fake_trial(out: Path, method: str, task: int, seed: int, successes: list[int]) -> None:
    folder = out / "trial" / method / "DCMRLMaze-target-v0" / f"task{task}-seed{seed}-x"
    (folder / RUN).mkdir(parents=True)
    config = {"kind": "trial", "method": method, "name": method, "env": "DCMRLMaze-target-v0", "task": task, "seed": seed, "domain": "maze"}
    (folder / STAGE).write_text(json.dumps(config))
    (folder / DONE).write_text("{}")
    with (folder / RUN / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "env_steps", "return", "success"])
        for k, s in enumerate(successes):
            w.writerow([k, 100 * (k + 1), float(s), s])


def test_report_statistics_on_hand_made_csvs(tmp_path):
    # method "good": succeeds from episode 11 on in every run; "half": two runs always succeed, two never
    for task in range(2):
        for seed in range(2):
            _fake_trial(tmp_path, "good", task, seed, [0] * 10 + [1] * 40)
            _fake_trial(tmp_path, "half", task, seed, [int(task == 0)] * 50)
    runs = load_runs(tmp_path)
    rows = {r["method"]: r for r in summarise(runs, window=10)}
    assert rows["good"]["runs"] == 4 and rows["good"]["ep20"][0] == 1.0 and rows["good"]["ep20"][1:] == (1.0, 1.0)
    assert rows["half"]["ep20"][0] == 0.5 and rows["half"]["ep20"][1] <= 0.5 <= rows["half"]["ep20"][2]
    assert rows["half"]["iqm_final"][0] == 0.5  # 4 runs: one cut from each end, mean of 0 and 1
    assert rows["good"]["ep100"] is None  # beyond the 50-episode budget
    assert report_main([str(tmp_path)]) == 0
    table = (tmp_path / "results.md").read_text()
    assert "| DCMRLMaze-target-v0 | good | 4 | 1.00 [1.00, 1.00] |" in table
    assert "— |" in table


def test_report_errors(tmp_path, capsys):
    assert report_main([str(tmp_path / "missing")]) == 2
    assert report_main([str(tmp_path)]) == 2
    assert "no finished trial" in capsys.readouterr().err


def test_interrupted_trials_resume_from_their_checkpoints(tmp_path, monkeypatch):
    seen = {}
    monkeypatch.setattr(stages_mod, "_call", lambda main, argv, what: seen.setdefault(what, argv))
    for method in ("dcmrl", "spirl", "sac"):
        stage = tmp_path / method
        (stage / RUN).mkdir(parents=True)  # what an interrupted attempt leaves
        (stage / RUN / "episodes.csv").write_text("episode\n0\n")
        config = {"kind": "trial", "method": method, "env": "DCMRLMaze-target-v0", "task": 0, "episodes": 4,
                  "condition_episodes": 2, "preset": "smoke", "args": []}  # fmt: skip
        stages_mod.run_stage(config, str(stage), {"meta": str(tmp_path / "m"), "skills": str(tmp_path / "s")})
        assert (stage / RUN / "episodes.csv").exists()  # kept for the resumed run
    assert seen["dcmrl trial"][0] == "adapt"
    assert all("--resume" in seen[f"{m} trial"] for m in ("dcmrl", "spirl", "sac"))


def test_editing_a_preset_reruns_what_it_affects(monkeypatch):
    import dataclasses

    import dcmrl_agent.common.config as config_mod

    suite = parse_suite(SMALL)
    before = {s.dir for s in plan(suite)}
    original = config_mod.skill_preset
    monkeypatch.setattr(config_mod, "skill_preset", lambda name, domain="maze": dataclasses.replace(original(name, domain), epochs=99.0))
    after = plan(suite)
    assert next(s for s in after if s.kind == "skills").config["settings"]["epochs"] == 99.0
    changed = {s.kind for s in after if s.dir not in before}
    assert changed == {"skills", "trial"}  # the dataset is reused; the skills and the spirl trials are new
    assert all(s.dir in before for s in after if s.kind == "trial" and s.config["method"] == "sac")


def test_report_reads_only_the_latest_plan(tmp_path):
    from benchmarks.report import stale_stages
    from benchmarks.stages import PLAN

    out = tmp_path / "out"
    for name in ("a-1", "a-2"):
        folder = out / "trial" / "sac" / name
        (folder / RUN).mkdir(parents=True)
        (folder / STAGE).write_text(json.dumps({"kind": "trial", "method": "sac", "env": "DCMRLMaze-target-v0", "task": 0, "seed": 0}))
        (folder / DONE).write_text("{}")
        (folder / RUN / "episodes.csv").write_text("episode,env_steps,return,success\n0,10,0.0,0\n1,20,1.0,1\n")
    assert len(load_runs(out)) == 2 and stale_stages(out) == []  # no plan.json: an older output folder, all read
    (out / PLAN).write_text(json.dumps({"stages": ["trial/sac/a-2"]}))
    runs = load_runs(out)
    assert [r["folder"].name for r in runs] == ["a-2"] and stale_stages(out) == ["trial/sac/a-1"]
