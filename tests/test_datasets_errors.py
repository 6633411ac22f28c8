"""``dcmrl-datasets`` on bad input, damaged files and failing disks: one line, exit 2, nothing left behind."""

from __future__ import annotations

import errno
import os
import re
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dcmrl_envs.cli import main
from dcmrl_envs.datasets import common
from dcmrl_envs.datasets.maze import MazeDatasetConfig, generate_maze_dataset
from tests.cli_helpers import one_error_line

minari = pytest.importorskip("minari")
REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def datasets(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


@pytest.fixture
def tiny(datasets):
    generate_maze_dataset(MazeDatasetConfig(episodes=3, seed=1), "dcmrl/tiny-v0", progress=False)
    return datasets / "dcmrl" / "tiny-v0" / "data"


def no_tmp_folders(root: Path) -> bool:
    return not root.exists() or [p for p in root.iterdir() if p.name.startswith(common.TMP_PREFIX)] == []


# ------------------------------------------------------------------------------------ damaged files
def test_check_names_a_truncated_hdf5_file(tiny, capsys):
    path = tiny / "main_data.hdf5"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    assert main(["check", "dcmrl/tiny-v0"]) == 2
    one_error_line(capsys, str(path), "truncated or corrupt")


def test_check_names_a_garbage_hdf5_file(tiny, capsys):
    (tiny / "main_data.hdf5").write_bytes(b"not an hdf5 file\n" * 10)
    assert main(["check", "dcmrl/tiny-v0"]) == 2
    one_error_line(capsys, "main_data.hdf5", "not a readable HDF5 file")


@pytest.mark.parametrize("content, message", [("{bad", "is not valid JSON"), ("[1, 2]", "holds a JSON list")])
def test_check_names_a_bad_metadata_file(tiny, capsys, content, message):
    (tiny / "metadata.json").write_text(content)
    assert main(["check", "dcmrl/tiny-v0"]) == 2
    one_error_line(capsys, str(tiny / "metadata.json"), message)


def test_check_names_a_missing_data_file(tiny, capsys):
    (tiny / "main_data.hdf5").unlink()
    assert main(["plot", "dcmrl/tiny-v0", "--out", str(tiny.parent / "x.png")]) == 2
    one_error_line(capsys, "has no", "main_data.hdf5")


# ------------------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    "argv, needle",
    [
        (["maze", "--episodes", "3", "--max-episode-steps", "5"], "--max-episode-steps: expected an integer >= 21 (episodes shorter than 20"),
        (["kitchen", "--episodes", "1", "--max-episode-steps", "5"], "--max-episode-steps: expected an integer >= 10"),
    ],
)
def test_settings_are_named_by_their_flag(argv, needle, datasets, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--no-progress"])
    assert exc.value.code == 2
    err = one_error_line(capsys, needle)
    assert "min_episode_steps" not in err and "max_episode_steps" not in err


@pytest.mark.parametrize(
    "argv",
    [["maze", "--seed", "-1"], ["demo", "--seed", "-1"], ["plot-tasks", "--dpi", "0", "--out", "x.png"], ["maze", "--workers", "-2"]],
)
def test_usage_errors_are_one_line(argv, datasets, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    one_error_line(capsys, "error: argument", "--help")


def test_a_folder_given_as_the_output_picture_is_refused(tmp_path, capsys):
    assert main(["plot-tasks", "--out", str(tmp_path)]) == 2
    one_error_line(capsys, "is a folder")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------ full / read-only disk
def test_a_full_disk_while_writing_is_one_line_and_leaves_no_temporary_folder(datasets, monkeypatch, capsys):
    real = os.replace

    def full(src, dst, *args, **kwargs):
        if common.TMP_PREFIX in str(src):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", full)
    assert main(["maze", "--episodes", "2", "--dataset-id", "dcmrl/full-v0", "--no-progress"]) == 2
    one_error_line(capsys, "No space left on device", "full-v0", "disk is full")
    assert no_tmp_folders(datasets) and not (datasets / "dcmrl" / "full-v0").exists()


def test_too_little_free_space_is_refused_before_writing(datasets, monkeypatch, capsys):
    import shutil

    monkeypatch.setattr(shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(10**9, 10**9 - 1000, 1000))
    assert main(["maze", "--episodes", "2", "--dataset-id", "dcmrl/small-v0", "--no-progress"]) == 2
    one_error_line(capsys, "the dataset needs about", str(datasets), "disk is full")
    assert no_tmp_folders(datasets) and not (datasets / "dcmrl" / "small-v0").exists()


def test_a_datasets_root_under_a_file_is_one_line(tmp_path, monkeypatch, capsys):
    (tmp_path / "file").write_text("x")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "file" / "sub"))
    assert main(["maze", "--episodes", "2", "--dataset-id", "dcmrl/ro-v0", "--no-progress"]) == 2
    one_error_line(capsys, "Not a directory", str(tmp_path / "file"))


def test_a_read_only_datasets_root_is_refused_before_generating(datasets, monkeypatch, capsys):
    datasets.mkdir(parents=True)
    real = Path.mkdir
    made = []

    def read_only(self, *args, **kwargs):
        if self.parent == datasets.resolve():
            raise OSError(errno.EROFS, "Read-only file system", str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", read_only)
    from dcmrl_envs.datasets import maze as maze_data

    monkeypatch.setattr(maze_data, "collect_episodes", lambda *a, **k: made.append(1))  # the binding the generator calls
    assert main(["maze", "--episodes", "2", "--dataset-id", "dcmrl/ro-v0", "--no-progress"]) == 2
    one_error_line(capsys, "Read-only file system", "read-only: pick another")
    assert made == []  # refused before any episode was generated


def test_written_files_are_readable_by_others(tiny):
    old = os.umask(0o022)
    os.umask(old)
    for path in tiny.parent.rglob("*"):
        if path.is_file():
            assert stat.S_IMODE(path.stat().st_mode) & 0o044 == 0o044 & ~old, path


# -------------------------------------------------------------------------------------- kill -9
def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_the_generator_leaves_no_worker_behind(datasets, tmp_path):
    env = {**os.environ, "PYTHONPATH": f"{REPO}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    log = tmp_path / "stderr.txt"
    with open(log, "wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "dcmrl_envs.cli", "maze", "--episodes", "100000", "--workers", "2", "--dataset-id", "dcmrl/k-v0"],
            stdout=subprocess.DEVNULL, stderr=err, env=env,
        )  # fmt: skip
    workers: list[int] = []
    try:
        deadline, text = time.monotonic() + 120, ""
        while time.monotonic() < deadline:  # the progress bar counts episodes once the workers are running
            text = log.read_text(errors="replace")
            if re.search(r"\|\s*[1-9]\d*/100000", text):
                break
            time.sleep(0.2)
        else:
            pytest.fail(f"no episode in 120 s: {text[-500:]}")
        workers = _children(proc.pid)
        assert len(workers) >= 2, workers
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert [w for w in workers if _alive(w)] == []
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
