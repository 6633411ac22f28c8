"""``dcmrl evaluate video``: GIF / MP4 clips of every kind of run, read back; clear errors and no partial file."""

from __future__ import annotations

import importlib.util
import os
import re

import numpy as np
import pytest

from dcmrl_agent import video
from dcmrl_agent.cli import main
from dcmrl_agent.video import frames as video_frames
from tests.cli_helpers import one_error_line

iio = pytest.importorskip("imageio.v3")

TARGET = "DCMRLMaze-target-v0"
MAZE_PX = 352  # 22 cells of 16 pixels
HAS_FFMPEG = importlib.util.find_spec("imageio_ffmpeg") is not None


def render(policy, out, *extra, env=TARGET, task="1"):
    args = ["evaluate", "video", "--policy", str(policy), "--out", str(out)]
    args += (["--env", env] if env else []) + (["--task", task] if task is not None else [])
    return main([*args, *extra])


def printed_frames(capsys) -> tuple[int, str]:
    out = capsys.readouterr().out.strip()
    assert len(out.splitlines()) == 1, out
    return int(re.search(r"(\d+) frames", out).group(1)), out


def leftovers(folder) -> list[str]:
    return sorted(os.listdir(folder)) if os.path.isdir(folder) else []


# ------------------------------------------------------------------------------------- clips
def test_maze_gif_of_a_skills_run(untrained_skills, tmp_path, capsys):
    skills = untrained_skills(tmp_path / "skills")
    out = tmp_path / "clips" / "skills.gif"  # the folder is made
    assert render(skills, out, "--max-frames", "12", "--fps", "20") == 0
    frames, line = printed_frames(capsys)
    clip = iio.imread(out)
    assert clip.shape == (frames, MAZE_PX, MAZE_PX, 3) and 2 <= frames <= 12
    assert iio.immeta(out)["duration"] == 50 and iio.immeta(out)["loop"] == 0
    assert f"wrote {out}" in line and "success 0/1" in line and f"{TARGET} task 1" in line
    assert not np.array_equal(clip[0], clip[-1])  # the agent moved
    assert leftovers(out.parent) == ["skills.gif"]  # no temporary file left


def test_two_episodes_are_one_after_the_other(untrained_skills, tmp_path, capsys):
    skills = untrained_skills(tmp_path / "skills")
    out = tmp_path / "two.gif"
    assert render(skills, out, "--episodes", "2", "--max-frames", "10", "--seed", "3") == 0
    frames, line = printed_frames(capsys)
    assert "of 2 episodes (2000, 2000 steps)" in line and "success 0/2" in line
    assert iio.imread(out).shape[0] == frames <= 10


@pytest.mark.skipif(not HAS_FFMPEG, reason="imageio-ffmpeg is not installed")
def test_maze_mp4(untrained_skills, tmp_path, capsys):
    skills = untrained_skills(tmp_path / "skills")
    out = tmp_path / "skills.mp4"
    assert render(skills, out, "--max-frames", "8", "--deterministic") == 0
    frames, _ = printed_frames(capsys)
    assert iio.imread(out, plugin="FFMPEG").shape == (frames, MAZE_PX, MAZE_PX, 3)


def test_adapt_run_acts_with_its_context_on_its_own_task(untrained_meta_run, tmp_path, capsys):
    meta = untrained_meta_run(tmp_path)
    run = tmp_path / "adapt"
    assert main(["adapt", "--meta", meta, "--env", TARGET, "--task", "2", "--condition-episodes", "1", "--episodes", "1",
                 "--out", str(run), "--device", "cpu", "--no-progress"]) == 0  # fmt: skip
    capsys.readouterr()
    out = tmp_path / "adapt.gif"
    assert render(run, out, "--max-frames", "6", env=None, task=None) == 0  # env and task: the run's own
    frames, line = printed_frames(capsys)
    assert "(adapt)" in line and f"{TARGET} task 2" in line and "context fixed" in line
    assert iio.imread(out).shape == (frames, MAZE_PX, MAZE_PX, 3)


def test_meta_train_run_acts_in_prior_mode(untrained_meta_run, tmp_path, capsys):
    meta = untrained_meta_run(tmp_path)
    out = tmp_path / "meta.gif"
    assert render(meta, out, "--max-frames", "4") == 0
    frames, line = printed_frames(capsys)
    assert "(meta-train)" in line and "N(0, I)" in line and "dcmrl adapt" in line
    assert iio.imread(out).shape[0] == frames


def test_spirl_and_sac_runs(untrained_skills, tmp_path, capsys):
    skills = untrained_skills(tmp_path / "skills")
    common = ["--env", TARGET, "--task", "0", "--episodes", "1", "--preset", "smoke", "--device", "cpu"]
    assert main(["baseline", "spirl", "--skills", skills, *common, "--out", str(tmp_path / "spirl")]) == 0
    assert main(["baseline", "sac", *common, "--out", str(tmp_path / "sac")]) == 0
    capsys.readouterr()
    for kind in ("spirl", "sac"):
        out = tmp_path / f"{kind}.gif"
        assert render(tmp_path / kind, out, "--max-frames", "5", env=None, task=None) == 0
        frames, line = printed_frames(capsys)
        assert f"(baseline-{kind})" in line and f"{TARGET} task 0" in line
        assert iio.imread(out).shape == (frames, MAZE_PX, MAZE_PX, 3)


def test_frames_are_thinned_evenly_and_the_stride_doubles():
    import gymnasium as gym

    env = video.FrameRecorder(gym.make(TARGET, render_mode="rgb_array", max_episode_steps=100), max_frames=10)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    env.close()
    assert env.stride == 8 and len(env.frames) < 20  # 101 frames offered: kept at strides 1, 2, 4, 8
    assert len(env.clip()) == 10 and env.clip()[-1] is env.frames[-1]


# ------------------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "case",
    ["suffix", "missing-run", "task-range", "expert-on-maze", "not-a-run", "pearl-run", "other-domain"],
)
def test_bad_input_is_one_line_and_writes_nothing(case, untrained_skills, tmp_path, capsys):
    skills = untrained_skills(tmp_path / "skills")
    clips = tmp_path / "clips"
    out, policy, env, task = clips / "clip.gif", skills, TARGET, "0"
    needles: tuple[str, ...]
    if case == "suffix":
        out, needles = clips / "clip.avi", ("--out", "clip.avi", "'.avi'", ".gif or .mp4")
    elif case == "missing-run":
        policy, needles = str(tmp_path / "nothing"), ("--policy", "nothing", "no run directory", "pretrain-skills, adapt")
    elif case == "task-range":
        task, needles = "99", ("--task 99", "out of range", "tasks 0..9")
    elif case == "expert-on-maze":
        policy, needles = "expert", ("--policy expert", f"--env {TARGET!r}", "maze env", "DCMRLKitchen-target-v0")
    elif case == "not-a-run":
        policy, needles = str(tmp_path), ("--policy", "no config.json", "pretrain-skills, adapt")
    elif case == "pearl-run":
        from dcmrl_agent.common.checkpoint import save_config_json

        os.makedirs(tmp_path / "pearl")
        save_config_json(tmp_path / "pearl", {"stage": "baseline-pearl"})
        policy, needles = str(tmp_path / "pearl"), ("--policy", "baseline-pearl runs cannot be shown")
    else:
        env, needles = "DCMRLKitchen-target-v0", ("maze domain", "kitchen env")
    assert render(policy, out, env=env, task=task) == 2
    one_error_line(capsys, "dcmrl evaluate video: error:", *needles)
    assert not out.exists() and leftovers(clips) == []


def test_existing_file_needs_overwrite(untrained_skills, tmp_path, capsys):
    skills = untrained_skills(tmp_path / "skills")
    out = tmp_path / "clip.gif"
    out.write_bytes(b"keep")
    assert render(skills, out, "--max-frames", "2") == 2
    one_error_line(capsys, "--out", "already exists", "--overwrite")
    assert out.read_bytes() == b"keep"
    assert render(skills, out, "--max-frames", "2", "--overwrite") == 0
    assert iio.imread(out).shape[0] <= 2


def test_bad_numbers_are_usage_errors(tmp_path, capsys):
    for flag, value, allowed in (("--fps", "0", "[1, 50]"), ("--max-frames", "5000", "[1, 2000]"), ("--episodes", "0", "positive")):
        with pytest.raises(SystemExit) as exc:
            render("expert", tmp_path / "x.gif", flag, value)
        assert exc.value.code == 2
        one_error_line(capsys, flag, value, allowed)


def test_mp4_without_imageio_ffmpeg_says_what_to_install(untrained_skills, tmp_path, capsys, monkeypatch):
    skills = untrained_skills(tmp_path / "skills")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a))
    assert render(skills, tmp_path / "clip.mp4") == 2
    one_error_line(capsys, "imageio-ffmpeg", 'pip install "dcmrl[viz]"', ".gif")
    assert not (tmp_path / "clip.mp4").exists()


def test_a_user_gl_backend_that_cannot_render_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "nonsense")
    monkeypatch.setattr(video_frames, "_gl_checked", {})
    assert render("expert", tmp_path / "k.gif", env="DCMRLKitchen-target-v0", task="0") == 2
    one_error_line(capsys, "MUJOCO_GL='nonsense'", "cannot render", "unset MUJOCO_GL")
    assert leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------- kitchen
def _gl_works() -> bool:
    if os.environ.get("MUJOCO_GL"):
        return video.probe_gl(os.environ["MUJOCO_GL"]) is None
    return any(video.probe_gl(b) is None for b in ("egl", "osmesa"))


@pytest.mark.slow
def test_kitchen_expert_gif(tmp_path, capsys, monkeypatch):
    if not _gl_works():
        pytest.skip("no offscreen OpenGL backend for MuJoCo here")
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", ""))  # what the command sets is undone after the test
    out = tmp_path / "kitchen.gif"
    assert render("expert", out, "--max-frames", "6", env="DCMRLKitchen-target-v0", task="0") == 0
    frames, line = printed_frames(capsys)
    assert "subtasks credited 4" in line and "MUJOCO_GL=" in line
    clip = iio.imread(out)
    assert clip.shape == (frames, video.KITCHEN_FRAME_PX, video.KITCHEN_FRAME_PX, 3) and frames <= 6
    assert clip.std() > 10  # a picture, not a blank frame
