"""The rollout of a video: episodes of a policy on one task, recorded and written atomically."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Optional

import gymnasium as gym
import torch

from dcmrl_agent.common.checkpoint import atomic_write_bytes
from dcmrl_agent.common.collect import collect_episodes
from dcmrl_agent.common.envs import FixedTask, domain_of_env, make_env
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.video.frames import (
    KITCHEN_FRAME_PX,
    MAX_FPS,
    MAX_FRAMES_LIMIT,
    VIDEO_SUFFIXES,
    FrameRecorder,
    VideoError,
    check_writer,
    encode_video,
    gif_delay_ms,
    select_gl_backend,
    video_format,
)
from dcmrl_agent.video.policies import EXPERT, ActorFactory, SkillVideoPolicy, load_video_policy


@dataclass(frozen=True)
class VideoResult:
    """What :func:`record_video` returns."""

    #: the written file and its size in bytes
    path: str
    bytes: int
    #: frames in the file, each ``(height, width)``, and the rate it plays them at (a GIF's is rounded, :func:`gif_delay_ms`)
    frames: int
    frame_shape: tuple[int, int]
    fps: float
    #: the env, the task and the policy's kind (a ``config.json`` stage, or ``expert``)
    env_id: str
    task: int
    kind: str
    #: per episode: success, return, low-level steps
    successes: list[bool]
    returns: list[float]
    steps: list[int]
    #: per episode, the kitchen subtasks credited in order (``None`` in the maze)
    subtasks: Optional[list[list[str]]] = None
    #: the MuJoCo OpenGL backend used (``None`` in the maze, which draws with numpy)
    gl_backend: Optional[str] = None
    #: how the policy acted, when that needs saying
    note: str = ""


def _episode_seeds(seed: int, episodes: int) -> list[int]:
    from dcmrl_agent.skills.evaluate import episode_seeds

    return episode_seeds(seed, episodes)


def record_video(
    policy: str,
    env_id: Optional[str],
    task: Optional[int],
    out: str | os.PathLike[str],
    *,
    seed: int = 0,
    episodes: int = 1,
    fps: int = 15,
    max_frames: int = 200,
    deterministic: bool = False,
    overwrite: bool = False,
    device: str | torch.device = "cpu",
) -> VideoResult:
    """Roll out ``episodes`` episodes of ``policy`` on task ``task`` of ``env_id`` and write them to ``out``.

    Every argument is checked before anything is rolled out, and ``out`` is written atomically
    once every episode has run: on an error there is no (partial) file.

    Args:
        policy: a run directory, ``pretrained:NAME`` or ``"expert"`` (:func:`load_video_policy`).
        env_id: the env id; ``None``: the env the run trained on (adapt, baseline and meta-train runs record it).
        task: the task index within the env's family; ``None``: the run's own task, else 0.
        out: a ``.gif`` or ``.mp4`` path (its folder is created).
        seed: the episodes' reset seeds and the policy's own noise.
        episodes: episodes in the clip, one after the other.
        fps: frames per second (1 to :data:`MAX_FPS`).
        max_frames: most frames in the clip (1 to :data:`MAX_FRAMES_LIMIT`); longer episodes are
            recorded every 2nd, 4th, ... step (see :class:`FrameRecorder`).
        deterministic: act with the mean of the policy's Gaussian (skills, or SAC's actions)
            instead of sampling from it.
        overwrite: replace an existing ``out``.
        device: where the networks run.

    Raises:
        VideoError: a bad suffix, ``fps``, ``max_frames`` or ``episodes``, a missing writer, a
            policy for another domain, the expert on a maze, or no working OpenGL (kitchen).
        FileExistsError: ``out`` exists and ``overwrite`` is False.
        CheckpointError: ``policy`` is not a run whose policy can be shown (see :func:`load_video_policy`).
        ConfigError: an unknown env id.
    """
    from dcmrl_agent.common.checkpoint import check_seed

    out = os.fspath(out)
    suffix = video_format(out)
    if os.path.isdir(out):
        raise VideoError(f"--out {out!r} is a folder; give a file name ending in {' or '.join(VIDEO_SUFFIXES)}")
    if os.path.exists(out) and not overwrite:
        raise FileExistsError(f"--out {out!r} already exists; pass --overwrite or pick another --out")
    if not 1 <= fps <= MAX_FPS:
        raise VideoError(f"--fps must be an integer in [1, {MAX_FPS}], got {fps}")
    if not 1 <= max_frames <= MAX_FRAMES_LIMIT:
        raise VideoError(f"--max-frames must be an integer in [1, {MAX_FRAMES_LIMIT}], got {max_frames}")
    if episodes < 1:
        raise VideoError(f"--episodes must be >= 1, got {episodes}")
    if task is not None and task < 0:
        raise VideoError(f"--task must be >= 0, got {task}")
    check_seed(seed)
    check_writer(suffix)

    if env_id is not None:
        _env_domain(env_id)  # a bad id fails before the policy is loaded
    if policy == EXPERT and env_id is not None and _env_domain(env_id) != "kitchen":
        raise VideoError(
            f"--policy expert is the kitchen's scripted expert, but --env {env_id!r} is a maze env; "
            "use a kitchen env id (DCMRLKitchen-train-v0, DCMRLKitchen-target-v0)"
        )
    video_policy = load_video_policy(policy, seed=seed, deterministic=deterministic, device=device)
    env_id = env_id or video_policy.env_id
    if env_id is None:
        example = "DCMRLKitchen-target-v0" if video_policy.domain == "kitchen" else "DCMRLMaze-target-v0"
        raise VideoError(f"--env is needed: --policy {policy!r} records no env; e.g. --env {example}")
    task = task if task is not None else (video_policy.task if video_policy.task is not None else 0)
    env_domain = _env_domain(env_id)
    if env_domain != video_policy.domain:
        raise VideoError(f"--policy {policy!r} acts in the {video_policy.domain} domain, but --env {env_id!r} is a {env_domain} env")
    gl_backend = select_gl_backend() if env_domain == "kitchen" else None
    kwargs: dict[str, Any] = {"render_mode": "rgb_array"}
    if env_domain == "kitchen":
        kwargs.update(width=KITCHEN_FRAME_PX, height=KITCHEN_FRAME_PX)
    env = make_env(env_id, 0, kwargs)
    try:
        n_tasks = len(getattr(env.unwrapped, "tasks", ()))
        if n_tasks and not task < n_tasks:
            raise VideoError(f"--task {task} is out of range: {env_id} has tasks 0..{n_tasks - 1}")
        obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
        if (video_policy.obs_dim is not None and obs_shape != (video_policy.obs_dim,)) or (
            video_policy.action_dim is not None and act_shape != (video_policy.action_dim,)
        ):
            raise VideoError(
                f"--policy {policy!r} takes observations ({video_policy.obs_dim},) and gives actions ({video_policy.action_dim},); "
                f"{env_id} has {obs_shape} and {act_shape}"
            )
        if env_domain == "kitchen":
            env.unwrapped.model.vis.quality.shadowsize = 0  # no shadows: ~6x faster on a software OpenGL
        recorder = FrameRecorder(FixedTask(env, task), max_frames)
        dev = resolve_device(device)
        successes, returns, steps, credited = [], [], [], []
        for i, reset_seed in enumerate(_episode_seeds(seed, episodes)):
            if isinstance(video_policy, SkillVideoPolicy):
                (ep,) = collect_episodes(
                    [recorder], video_policy.high_policy(i), video_policy.skill_policy, [reset_seed], video_policy.horizon,
                    video_policy.latent_bound, deterministic=deterministic, device=dev,
                )  # fmt: skip
                success, ret, length, info = ep.success, ep.ret, ep.length, ep.info
            else:
                success, ret, length, info = _run_actor(recorder, video_policy.make_actor, i, reset_seed)
            recorder.end_episode()
            successes.append(bool(success))
            returns.append(float(ret))
            steps.append(int(length))
            credited.append(list(info.get("completed", ())))
        frames = recorder.clip()
    finally:
        env.close()
    data = encode_video(frames, suffix, fps)
    parent = os.path.dirname(os.path.abspath(out))
    os.makedirs(parent, exist_ok=True)
    atomic_write_bytes(out, data)
    return VideoResult(
        path=out, bytes=len(data), frames=len(frames), frame_shape=(int(frames[0].shape[0]), int(frames[0].shape[1])),
        fps=1000 / gif_delay_ms(fps) if suffix == ".gif" else float(fps),
        env_id=env_id, task=int(task), kind=video_policy.kind, successes=successes, returns=returns, steps=steps,
        subtasks=credited if env_domain == "kitchen" else None, gl_backend=gl_backend, note=video_policy.note,
    )  # fmt: skip


def _env_domain(env_id: str) -> str:
    from dcmrl_agent.common.config import ConfigError

    try:
        return domain_of_env(env_id)
    except ConfigError as err:
        raise VideoError(f"--env: {err}") from None


def _run_actor(env: gym.Env, make_actor: ActorFactory, episode: int, seed: int) -> tuple[bool, float, int, dict[str, Any]]:
    """One episode of a raw-action actor: ``(success, return, steps, last info)``."""
    obs, info = env.reset(seed=seed)
    actor = make_actor(env, episode)
    ret, length = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(actor(obs))
        ret += float(reward)
        length += 1
        if terminated or truncated or getattr(actor, "done", False):
            break
    success = bool(info.get("is_success", info.get("success", False)))
    return success, ret, length, dict(info)


def summary_line(result: VideoResult) -> str:
    """The one line ``dcmrl evaluate video`` prints: frames, episodes, success (subtasks), path and size."""
    n = len(result.successes)
    parts = [
        f"{result.frames} frames ({result.frame_shape[1]}x{result.frame_shape[0]}, {result.fps:.3g} fps) of {n} episode{'s' * (n != 1)} "
        f"({', '.join(map(str, result.steps))} steps) on {result.env_id} task {result.task}",
        f"success {sum(result.successes)}/{n}",
    ]
    if result.subtasks is not None:
        parts.append("subtasks credited " + ", ".join(str(len(s)) for s in result.subtasks) + " (" + "; ".join(" > ".join(s) or "none" for s in result.subtasks) + ")")
    if result.note:
        parts.append(result.note)
    if result.gl_backend:
        parts.append(f"MUJOCO_GL={result.gl_backend}")
    size = f"{result.bytes / 1e6:.2f} MB" if result.bytes >= 10_000 else f"{result.bytes} bytes"
    return f"evaluate video ({result.kind}): " + "; ".join(parts) + f"; wrote {result.path} ({size})"
