"""Ctrl-C and SIGTERM: one line naming where the run stopped and how to continue, exit status 130 / 143."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import dcmrl_agent.cli as cli
from dcmrl_agent.common.interrupt import Terminated, interrupted, where_it_stopped
from tests.cli_helpers import one_error_line, sigint_at_default

REPO = Path(__file__).resolve().parents[2]


def test_interrupted_line_names_the_epoch(tmp_path, capsys):
    (tmp_path / "progress.csv").write_text("epoch,x\n1,0.1\n2,0.2\n3,0.")
    (tmp_path / "checkpoint.pt").write_bytes(b"")
    assert where_it_stopped(str(tmp_path)) == " at epoch 3"
    assert interrupted("dcmrl meta-train", KeyboardInterrupt(), str(tmp_path)) == 130
    one_error_line(capsys, "dcmrl meta-train: interrupted at epoch 3 (Ctrl-C); `--resume` continues from its last checkpoint")
    assert interrupted("dcmrl meta-train", Terminated(), str(tmp_path / "none")) == 143
    one_error_line(capsys, "interrupted (SIGTERM) before its first checkpoint")


@pytest.mark.parametrize(("err", "status"), [(KeyboardInterrupt(), 130), (Terminated(), 143)])
def test_main_turns_an_interrupt_into_one_line(tmp_path, capsys, monkeypatch, err, status):
    def stop(*a, **k):
        raise err

    monkeypatch.setattr(cli, "_meta_train", stop)
    argv = ["meta-train", "--env", "DCMRLMaze-train10-v0", "--skills", "pretrained:maze-skills", "--out", str(tmp_path / "m")]
    assert cli.main(argv) == status
    one_error_line(capsys, "dcmrl meta-train: interrupted")


@pytest.mark.parametrize(("sig", "status", "how"), [(signal.SIGINT, 130, "Ctrl-C"), (signal.SIGTERM, 143, "SIGTERM")])
def test_a_real_signal_mid_training(tmp_path, sig, status, how):
    out = tmp_path / "m"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "dcmrl_agent.cli", "meta-train", "--env", "DCMRLMaze-train10-v0", "--skills",
            "pretrained:maze-skills", "--preset", "smoke", "--epochs", "100000", "--out", str(out), "--device", "cpu",
            "--no-progress", "--threads", "1"]  # fmt: skip
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_at_default)
    deadline = time.time() + 120
    while not (out / "checkpoint.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.strip().splitlines() if "AdroitHand" not in line]
    assert proc.returncode == status, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "dcmrl meta-train: interrupted at epoch" in lines[0] and f"({how}); `--resume` continues" in lines[0], err
