"""The compute study's report (:mod:`benchmarks.diagnostics.scaling`): CPU-hours and end levels read from each
meta-training's progress.csv, target scores from its trials, the paper preset's projected cost."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from benchmarks.diagnostics.scaling import family_of, main, paper_projection, settings_of
from benchmarks.stages import DONE, PLAN, RUN, STAGE

ENV = "DCMRLMaze-target-v0"


def _meta(out: Path, name: str, method: str, args: list[str], key: str, epochs: int, posterior: float, cpu_s_per_epoch: float) -> str:
    folder = out / "meta" / f"{name}-seed0-{key}"
    (folder / RUN).mkdir(parents=True)
    (folder / STAGE).write_text(json.dumps({"kind": "meta", "method": method, "args": args, "seed": 0, "env": "DCMRLMaze-train-v0"}))
    (folder / RUN / "config.json").write_text(json.dumps({"task_ids": list(range(40))}))
    with (folder / RUN / "progress.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["epoch", "env_steps", "updates", "train_success", "posterior_success", "prior_success",
                    "diag/rewarded_sets", "diag/probe_accuracy", "diag/encoder_kl_mean", "time_s", "cpu_s"])  # fmt: skip
        for e in range(1, epochs + 1):
            w.writerow([e, 1000 + 30720 * e, 100 * e, posterior, posterior, 0.2, 0.5, 0.1, 3.0, 2 * cpu_s_per_epoch * e, cpu_s_per_epoch * e])
    return f"meta/{folder.name}"


def _trial(out: Path, name: str, task: int, key: str, success: int) -> str:
    folder = out / "trial" / name / ENV / f"task{task}-seed0-x"
    (folder / RUN).mkdir(parents=True)
    (folder / STAGE).write_text(json.dumps({"kind": "trial", "method": "dcmrl", "name": name, "env": ENV, "task": task, "seed": 0,
                                            "domain": "maze", "inputs": [key]}))  # fmt: skip
    (folder / DONE).write_text("{}")
    with (folder / RUN / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "env_steps", "return", "success", "conditioning"])
        for k in range(40):
            s = success if k >= 20 else 0
            w.writerow([k, 100 * (k + 1), float(s), s, int(k < 20)])
    return str(folder.relative_to(out))


def test_study_table_reads_cpu_hours_levels_and_target_scores(tmp_path):
    runs, dest = tmp_path / "runs", tmp_path / "report"
    stages = [
        _meta(runs, "simpl-clip-q", "simpl", ["--epochs", "20", "--critic-clips-skills"], "aaa", 20, 0.3, 36.0),
        _meta(runs, "dcmrl-big", "dcmrl", ["--epochs", "40", "--set", "updates_per_epoch=300"], "bbb", 10, 0.6, 360.0),
    ]
    stages += [_trial(runs, "simpl-clip-q", t, "aaa", int(t < 3)) for t in range(4)]  # 3 of 4 tasks solved after conditioning
    (runs / PLAN).write_text(json.dumps({"stages": stages}))
    (runs / "suite.json").write_text(json.dumps({"methods": [
        {"name": "simpl-clip-q", "method": "simpl", "args": ["--epochs", "20", "--critic-clips-skills"]},
        {"name": "dcmrl-big", "method": "dcmrl", "args": ["--epochs", "40", "--set", "updates_per_epoch=300"]},
    ]}))  # fmt: skip
    assert main([str(runs), "--out", str(dest), "--reps", "200"]) == 0
    rows = {r["method"]: r for r in csv.DictReader((dest / "scaling.csv").open())}
    q, big = rows["simpl-clip-q"], rows["dcmrl-big"]
    assert (q["family"], q["setting"], big["family"], big["setting"]) == ("simpl-clip", "q", "dcmrl", "big")
    assert float(q["cpu_hours"]) == pytest.approx(20 * 36 / 3600) and float(big["cpu_hours"]) == pytest.approx(1.0)  # cpu_s, not time_s
    assert float(q["train_posterior"]) == pytest.approx(0.3) and float(q["train_prior"]) == pytest.approx(0.2)
    assert float(q["ep30"]) == pytest.approx(0.75) and q["runs"] == "4"
    assert big["ep30"] == "" and big["runs"] == "0"  # not adapted yet: its meta-training row alone
    md = (dest / "scaling.md").read_text()
    assert "dcmrl-big (10 epochs so far)" in md and "projected" in md
    assert (dest / "scaling.png").exists() and (dest / "summary.csv").exists() and (dest / "meta_training.png").exists()

    # a follow-up study reads the first one's rows into its table (marked with their folder), not into its csv
    later = tmp_path / "later"
    assert main([str(runs), "--out", str(later), "--reps", "200", "--with-csv", str(dest / "scaling.csv")]) == 0
    md = (later / "scaling.md").read_text()
    assert "| simpl-clip (report) | q | 20 |" in md and "| simpl-clip | q | 20 |" in md
    assert "0.75 [" in md.split("simpl-clip (report) | q")[1].split("\n")[0]  # its target score came along
    assert len(list(csv.DictReader((later / "scaling.csv").open()))) == 2


def test_with_csv_refuses_a_missing_or_foreign_file_in_one_line(tmp_path, capsys):
    runs = tmp_path / "runs"
    stages = [_meta(runs, "simpl-clip-q", "simpl", ["--epochs", "20", "--critic-clips-skills"], "aaa", 20, 0.3, 36.0)]
    (runs / PLAN).write_text(json.dumps({"stages": stages}))
    assert main([str(runs), "--out", str(tmp_path / "r"), "--with-csv", str(tmp_path / "none.csv")]) == 2
    assert "--with-csv" in capsys.readouterr().err
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    assert main([str(runs), "--out", str(tmp_path / "r"), "--with-csv", str(tmp_path / "other.csv")]) == 2
    err = capsys.readouterr().err
    assert "not a scaling.csv" in err and len(err.strip().splitlines()) == 1


def test_the_paper_projection_counts_the_references_updates(tmp_path):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"cases": {"new/paper/1": {"updates_per_cpu_s_median": 0.25, "ms_per_update": 9000.0}}}))
    rows = [{"env_steps": str(10 * 30720 * k)} for k in range(3)]  # 30720 new high-level transitions an epoch
    p = paper_projection([rows], bench)
    assert p is not None and p["updates"] == 1000 * 256 and p["cpu_hours"] == pytest.approx(256000 * 4 / 3600)
    assert paper_projection([rows], tmp_path / "missing.json") is None


def test_families_and_settings_from_the_stage_arguments(tmp_path):
    assert family_of({"method": "simpl", "args": ["--critic-clips-skills"]}) == "simpl-clip"
    assert family_of({"method": "simpl", "args": []}) == "simpl" and family_of({"method": "dcmrl"}) == "dcmrl"
    assert settings_of(["--epochs", "100", "--critic-clips-skills", "--set", "a=1"]) == "epochs 100, a=1"
    assert main([str(tmp_path), "--out", str(tmp_path / "r")]) == 2  # not a runner's folder: one line, exit 2


def test_the_gpu_check_runs_anywhere_on_a_small_preset(tmp_path):
    from benchmarks.perf.bench_meta_cuda import main as bench_main

    assert bench_main(["--device", "cpu", "--presets", "smoke", "--steps", "1", "--warmup", "0", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "bench_meta_cuda.json").read_text())
    assert result["cases"]["smoke"]["s_per_update_median"] > 0 and result["reference_updates"] == 1000 * int(256 * 14007 / 30720)
