"""The runner owns the flags it sets on every stage: a suite method's ``args`` that set one are refused at plan time,
in one line naming the suite file, the method and the flag."""

from __future__ import annotations

import pytest
import yaml

from benchmarks.suite import RUNNER_FLAGS, SuiteError, load_suite, parse_suite, runner_flag
from tests.cli_helpers import sigint_at_default
from tests.test_benchmarks import SMALL


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["--seed", "3"], "--seed"),
        (["--seed=3"], "--seed"),
        (["--see", "3"], "--seed"),  # argparse would expand it
        (["--out", "/tmp/x"], "--out"),
        (["--env", "DCMRLMaze-target-v0"], "--env"),
        (["--task", "1"], "--task"),
        (["--resume"], "--resume"),
        (["--epochs", "5", "--skills", "pretrained:maze-skills"], "--skills"),
        (["--env-kwargs", "{}"], "--env-kwargs"),
    ],
)
def test_runner_flags_refused_in_method_args(tmp_path, args, flag):
    data = {**SMALL, "methods": ["sac", {"name": "dcmrl-x", "method": "dcmrl", "args": args}]}
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SuiteError) as err:
        load_suite(str(path))
    text = str(err.value)
    assert str(path) in text and "'dcmrl-x'" in text and flag in text and "\n" not in text


@pytest.mark.parametrize("args", [["--epochs", "5"], ["--env-workers", "2"], ["--set", "seed=1"], ["--stop-after", "3"]])
def test_method_flags_still_pass(args):
    assert runner_flag(args) is None
    parse_suite({**SMALL, "methods": [{"name": "d", "method": "dcmrl", "args": args}]})


def test_every_shipped_suite_leaves_the_runner_flags_alone():
    from benchmarks.suite import SUITES_DIR

    for path in sorted(SUITES_DIR.glob("*.yaml")):
        suite = load_suite(str(path))
        assert all(runner_flag(m.args) is None for m in suite.methods), path
    assert "--seed" in RUNNER_FLAGS and "--resume" in RUNNER_FLAGS


def test_every_flag_the_runner_sets_is_refused_in_args(tmp_path):
    """RUNNER_FLAGS is kept by hand: every flag a stage's command gets from the runner (not from the
    method's ``args``) must be in it, or a suite could set it a second time through ``args``."""
    from benchmarks.stages import plan, stage_command
    from benchmarks.suite import SUITES_DIR

    set_by_runner: set[str] = set()
    for path in sorted(SUITES_DIR.glob("*.yaml")):
        stages = plan(load_suite(str(path)))
        by_key = {s.key: s for s in stages}
        for stage in stages:
            inputs = {by_key[d].kind: str(tmp_path / by_key[d].dir) for d in stage.deps}
            _, argv = stage_command(stage.config, str(tmp_path / stage.dir), inputs, threads=1, resume=True)
            own = argv[: len(argv) - len(stage.config.get("args", []))] if stage.kind == "meta" else argv
            if stage.kind == "trial":  # a single-task method's args end its command line
                own = [a for a in argv if a not in stage.config.get("args", [])]
            set_by_runner |= {a.split("=", 1)[0] for a in own if a.startswith("--")}
    assert set_by_runner  # the suites were read
    missing = sorted(set_by_runner - set(RUNNER_FLAGS) - {"--dataset-id", "--overwrite"})
    assert not missing, f"flags the runner sets but does not own in RUNNER_FLAGS: {missing}"


def test_sigterm_stops_the_runner_with_one_line(tmp_path):
    """SIGTERM (as Ctrl-C) stops the runner and its stage workers: one line, exit 143, no traceback."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "demo"
    proc = subprocess.Popen(
        [sys.executable, "-m", "benchmarks.run", "maze-demo", "--out", str(out), "--workers", "1", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not (out / "suite.json").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    time.sleep(1.0)  # inside a stage
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("benchmarks.run: interrupted (SIGTERM); the same command resumes")


def test_ctrl_c_stops_the_runner_and_its_workers_with_one_line(tmp_path):
    """Ctrl-C in a terminal reaches the runner and every pool worker (one process group): the runner
    alone speaks, one line, exit 130; no worker prints its own line or a traceback."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "demo"
    proc = subprocess.Popen(
        [sys.executable, "-m", "benchmarks.run", "maze-demo", "--out", str(out), "--workers", "2", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=sigint_at_default,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not list(out.glob("*/*/run")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    time.sleep(2.0)  # a stage's command is running in a worker
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "interrupted" in line]
    assert lines == [lines[-1]] and lines[0].startswith("benchmarks.run: interrupted (Ctrl-C)"), err


def test_seeds_select_one_seed_and_what_it_needs(capsys):
    """--seeds 1 (a session adding a seed to an earlier report) runs seed 1's meta-trainings and trials only."""
    from benchmarks.run import main as run_main

    assert run_main(["maze-evidence", "--dry-run", "--seeds", "1", "--methods", "dcmrl,spirl", "--out", "/nonexistent/x"]) == 0
    listed = [line.split()[1] for line in capsys.readouterr().out.splitlines()]
    assert listed and all("-seed1-" in s for s in listed)
    assert {s.split("/")[0] for s in listed} == {"meta", "trial"} and sum(s.startswith("meta/") for s in listed) == 1
    assert sum("/spirl/" in s for s in listed) == 10 and sum("/dcmrl/" in s for s in listed) == 10
    assert run_main(["maze-evidence", "--dry-run", "--seeds", "7", "--out", "/nonexistent/x"]) == 2
    assert "unknown seed 7; the plan's seeds: 0, 1, 2" in capsys.readouterr().err
