"""Videos of a policy: a few episodes of any trained policy (or the kitchen's scripted expert) as a GIF or an MP4.

:func:`record_video` is what ``dcmrl evaluate video`` runs. It loads a policy with
:func:`load_video_policy`, rolls out ``episodes`` episodes on one task of an env built with
``render_mode="rgb_array"``, keeps at most ``max_frames`` frames and writes them with ``imageio``
(GIF through its pillow plugin, MP4 through ``imageio-ffmpeg``), atomically: the file appears
whole, or not at all.

What acts, by the ``stage`` of the run's ``config.json``:

============================  ====================================================================
``pretrain-skills``           skills ``z ~ p(z | s)`` from the learned skill prior, every ``H`` steps
                              (as ``dcmrl evaluate skills`` rolls them out)
``adapt`` (DCMRL / SiMPL)     the adapted meta-learner: its fine-tuned high-level policy
                              ``pi(z | s, c)`` with the inferred task context ``c`` fixed, both
                              read from the run's ``checkpoint.pt`` (as ``dcmrl adapt`` acts)
``meta-train``                the meta-trained policy in *prior mode*: a fresh context ``c ~ N(0, I)``
                              per episode, as the conditioning episodes of ``dcmrl adapt`` act
                              (not adapted to the task: run ``dcmrl adapt`` for that)
``baseline-spirl``            SPiRL's high-level policy over skills (its latest checkpoint)
``baseline-sac``              SB3's SAC on raw actions, from the finished run's ``sb3_sac.zip``
``expert`` (no run)           the kitchen's scripted expert (:class:`~dcmrl_envs.kitchen.expert.KitchenExpert`)
============================  ====================================================================

PEARL and MTRL runs are not supported. Every policy over skills is rolled out by the project's
own hierarchical collector, :func:`~dcmrl_agent.common.collect.collect_episodes`, with the same
high-level callables the training code uses (``agent.policy_dist``, ``model.prior_dist``); the
frames come from a wrapper around the env (:class:`FrameRecorder`).

Frames: the maze draws its frames with numpy (352 x 352 for the 22 x 22 layouts); the kitchen
renders MuJoCo offscreen at 240 x 240, which needs an OpenGL backend without a display:
:func:`select_gl_backend` tries ``MUJOCO_GL=egl``, then ``osmesa`` (only when ``MUJOCO_GL`` is
unset; a value the user set is checked, never replaced). Kitchen frames are rendered without
shadows: a software OpenGL (Mesa on the CPU) takes about 0.8 s a frame with them, 0.13 s without.

Length: an episode longer than ``2 * max_frames`` steps is recorded every 2nd, 4th, ... step (the
stride doubles whenever the frames kept reach ``2 * max_frames``), and the clip is finally
thinned evenly to at most ``max_frames`` frames; the first frame of each episode and its last one
are recorded whatever the stride. A GIF's colours are quantised to one palette shared by all its
frames, so the pillow plugin stores only what changed between frames (a 240 x 240 kitchen clip of
140 frames is about 0.5 MB).

Example::

    from dcmrl_agent.video import record_video

    result = record_video("pretrained:maze-skills", "DCMRLMaze-target-v0", 0, "maze-skills.gif")
    print(result.frames, result.successes, result.bytes)
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Optional, SupportsFloat, Union

import gymnasium as gym
import numpy as np
import torch

from dcmrl_agent.common.checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    atomic_write_bytes,
    load_checkpoint,
    load_config_json,
)
from dcmrl_agent.common.collect import HighPolicyFn, SkillPolicyFn, collect_episodes
from dcmrl_agent.common.envs import FixedTask, domain_of_env, make_env
from dcmrl_agent.common.utils import resolve_device

#: the file formats :func:`record_video` writes, by suffix
VIDEO_SUFFIXES: tuple[str, ...] = (".gif", ".mp4")
#: frames per second a GIF can play (its delays are in 1/100 s; browsers slow delays under 0.02 s down)
MAX_FPS = 50
#: most frames a clip may keep (twice as many are held in memory while recording)
MAX_FRAMES_LIMIT = 2000
#: side of rendered kitchen frames (pixels; a multiple of 16, as video codecs like)
KITCHEN_FRAME_PX = 240
#: what ``--policy`` takes, for error messages
POLICY_KINDS = (
    "a run directory of pretrain-skills, adapt, meta-train, baseline spirl or baseline sac, pretrained:NAME, "
    "or expert (the kitchen's scripted expert)"
)
EXPERT = "expert"
#: ``config.json`` stages of the runs whose policy a video can show (see the module docstring)
STAGES = ("pretrain-skills", "adapt", "meta-train", "baseline-spirl", "baseline-sac")


class VideoError(ValueError):
    """An argument of a video is invalid, a dependency is missing, or no OpenGL backend can render."""


# ----------------------------------------------------------------------------------------- policies
@dataclass(frozen=True)
class SkillVideoPolicy:
    """A policy over skills: every ``horizon`` steps a skill latent from ``high_policy(episode)``, run by ``skill_policy``.

    Attributes:
        kind: the run's stage (``pretrain-skills``, ``adapt``, ``meta-train``, ``baseline-spirl``).
        domain: ``"maze"`` or ``"kitchen"``.
        label: the run as given (``--policy``).
        high_policy: episode index -> the high-level callable of
            :func:`~dcmrl_agent.common.collect.collect_episodes` for that episode.
        skill_policy: the frozen closed-loop skill policy.
        horizon: low-level steps per skill.
        latent_bound: sampled skills are clipped to ``[-latent_bound, latent_bound]``.
        obs_dim, action_dim: what the skills take and give.
        env_id, task: the env and task the run was trained on, when it records them.
        note: how it acts, when that needs saying (the summary line shows it).
    """

    kind: str
    domain: str
    label: str
    high_policy: Callable[[int], HighPolicyFn]
    skill_policy: SkillPolicyFn
    horizon: int
    latent_bound: float
    obs_dim: int
    action_dim: int
    env_id: Optional[str] = None
    task: Optional[int] = None
    note: str = ""


#: ``(env, episode index) -> actor``, called right after the env's reset; an actor maps an
#: observation to an action and may have a ``done`` attribute (the episode then ends once it is true)
ActorFactory = Callable[[gym.Env, int], Callable[[np.ndarray], np.ndarray]]


@dataclass(frozen=True)
class ActionVideoPolicy:
    """A policy on raw actions (SB3's SAC, the kitchen's scripted expert): ``make_actor(env, episode)`` per episode.

    Attributes:
        kind: ``baseline-sac`` or ``expert``.
        domain, label, env_id, task, note: as in :class:`SkillVideoPolicy`.
        make_actor: builds the episode's actor (:data:`ActorFactory`).
        obs_dim, action_dim: what the actor takes and gives (``None``: any, checked by the actor itself).
    """

    kind: str
    domain: str
    label: str
    make_actor: ActorFactory
    obs_dim: Optional[int] = None
    action_dim: Optional[int] = None
    env_id: Optional[str] = None
    task: Optional[int] = None
    note: str = ""


VideoPolicy = Union[SkillVideoPolicy, ActionVideoPolicy]


def _policy_error(policy: str, detail: str) -> CheckpointError:
    return CheckpointError(f"--policy {policy!r}: {detail}; --policy takes {POLICY_KINDS}")


def load_video_policy(
    policy: str,
    seed: int = 0,
    deterministic: bool = False,
    device: str | torch.device = "cpu",
) -> VideoPolicy:
    """The policy of run directory ``policy`` (or the kitchen expert for ``"expert"``), ready to act.

    The run's kind is read from the ``stage`` of its ``config.json`` (see the module docstring).

    Args:
        policy: a run directory, ``pretrained:NAME`` or ``"expert"``.
        seed: seeds what the policy draws itself (a meta-train run's prior-mode contexts, the
            expert's randomisation); the skill noise is the collector's, seeded per episode.
        deterministic: SB3's SAC acts with its mean action (the policies over skills take
            ``deterministic`` from :func:`record_video`).
        device: where the networks run.

    Raises:
        CheckpointError: no run there, a run of a kind without a supported policy (PEARL, MTRL, an
            unknown stage), or an unreadable checkpoint; the message names ``--policy``.
        VideoError: a SAC run without its ``sb3_sac.zip`` (not finished).
    """
    if policy == EXPERT:
        return _expert_policy(seed)
    try:
        record = load_config_json(policy)
    except (CheckpointError, FileNotFoundError) as err:
        raise _policy_error(policy, str(err)) from None
    stage = record.get("stage")
    dev = resolve_device(device)
    if stage == "pretrain-skills":
        return _skills_policy(policy, dev)
    if stage == "adapt":
        return _adapt_policy(policy, record, dev)
    if stage == "meta-train":
        return _meta_policy(policy, record, seed, dev)
    if stage == "baseline-spirl":
        return _spirl_policy(policy, record, dev)
    if stage == "baseline-sac":
        return _sac_policy(policy, record, deterministic, dev)
    if stage in ("baseline-pearl", "baseline-mtrl"):
        raise _policy_error(policy, f"{stage} runs cannot be shown (videos cover {', '.join(STAGES)} runs)")
    raise _policy_error(policy, f"its config.json has stage {stage!r}, not one of {', '.join(STAGES)}")


def _skill_act(skills: Any) -> SkillPolicyFn:
    def act(obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return skills.act(obs, z)

    return act


def _skills_policy(policy: str, dev: torch.device) -> SkillVideoPolicy:
    from dcmrl_agent.skills.model import load_skill_model

    model, cfg = load_skill_model(policy, dev)

    def prior(_episode: int) -> HighPolicyFn:
        return lambda obs, _idx: model.prior_dist(obs)

    return SkillVideoPolicy(
        "pretrain-skills", cfg.domain, policy, prior, _skill_act(model), cfg.horizon, 4.0, cfg.obs_dim, cfg.action_dim,
        note="skills from the skill prior",
    )  # fmt: skip


def _adapt_policy(policy: str, record: dict[str, Any], dev: torch.device) -> SkillVideoPolicy:
    from dcmrl_agent.meta.agent import load_meta_agent
    from dcmrl_agent.pretrained import resolve_run_dir

    method, meta = record.get("method"), record.get("meta")
    if method == "mtrl" or not isinstance(meta, str):
        raise _policy_error(policy, f"an adapt run of {method!r} (MTRL and PEARL adaptations cannot be shown)")
    try:
        meta_stage = load_config_json(meta).get("stage")
    except (CheckpointError, FileNotFoundError) as err:
        raise _policy_error(policy, f"its meta-training run is gone ({err})") from None
    if meta_stage != "meta-train":
        raise _policy_error(policy, f"an adaptation of a {meta_stage!r} run (only DCMRL / SiMPL adaptations can be shown)")
    agent, skills, _ = load_meta_agent(meta, dev)
    run = resolve_run_dir(policy)
    state = load_checkpoint(os.path.join(run, CHECKPOINT_NAME), ["agent", "context"], map_location="cpu")
    try:
        agent.load_agent_state(state["agent"])
    except (RuntimeError, KeyError) as err:
        raise _policy_error(policy, f"its checkpoint does not fit its meta-training run ({str(err).splitlines()[0][:120]})") from None
    agent.eval()
    context = state["context"].to(dev)[None]

    def adapted(_episode: int) -> HighPolicyFn:
        return lambda obs, _idx: agent.policy_dist(obs, context.expand(obs.shape[0], -1))

    cfg = skills.config
    return SkillVideoPolicy(
        "adapt", agent.config.domain, policy, adapted, _skill_act(skills), cfg.horizon, agent.config.latent_bound,
        cfg.obs_dim, cfg.action_dim, record.get("env"), record.get("task"), note=f"{method} adapted, context fixed",
    )  # fmt: skip


def _meta_policy(policy: str, record: dict[str, Any], seed: int, dev: torch.device) -> SkillVideoPolicy:
    from dcmrl_agent.meta.agent import load_meta_agent

    agent, skills, _ = load_meta_agent(policy, dev)
    agent.eval()
    gen = torch.Generator().manual_seed(seed)
    dim = agent.config.context_dim

    def prior_mode(_episode: int) -> HighPolicyFn:
        context = torch.randn((1, dim), generator=gen).to(dev)  # one context per episode, drawn in episode order
        return lambda obs, _idx: agent.policy_dist(obs, context.expand(obs.shape[0], -1))

    cfg = skills.config
    return SkillVideoPolicy(
        "meta-train", agent.config.domain, policy, prior_mode, _skill_act(skills), cfg.horizon, agent.config.latent_bound,
        cfg.obs_dim, cfg.action_dim, record.get("env"),
        note=f"{record.get('method', 'meta')} not adapted: context ~ N(0, I) per episode; dcmrl adapt gives the adapted policy",
    )  # fmt: skip


def _spirl_policy(policy: str, record: dict[str, Any], dev: torch.device) -> SkillVideoPolicy:
    from dcmrl_agent.common.config import BaselineConfig, from_dict
    from dcmrl_agent.pretrained import resolve_run_dir
    from dcmrl_agent.rl.sac import KLSAC
    from dcmrl_agent.skills.model import load_skill_model

    if not isinstance(record.get("config"), dict) or "skills" not in record:
        raise _policy_error(policy, "its config.json lacks the run's config or its skills")
    config = from_dict(BaselineConfig, record["config"])
    model, cfg = load_skill_model(record["skills"], dev)
    agent = KLSAC(cfg.obs_dim, cfg.latent_dim, config.spirl, prior=model.prior, device=dev, seed=0)
    state = load_checkpoint(os.path.join(resolve_run_dir(policy), CHECKPOINT_NAME), ["agent"], map_location=dev)
    try:
        agent.load_training_state(state["agent"])
    except (RuntimeError, KeyError, ValueError) as err:
        raise _policy_error(policy, f"its checkpoint does not fit its skills ({str(err).splitlines()[0][:120]})") from None
    agent.eval()

    def spirl(_episode: int) -> HighPolicyFn:
        return lambda obs, _idx: agent.policy_dist(obs)

    return SkillVideoPolicy(
        "baseline-spirl", cfg.domain, policy, spirl, _skill_act(model), cfg.horizon, config.latent_bound, cfg.obs_dim,
        cfg.action_dim, record.get("env"), record.get("task"),
    )  # fmt: skip


def _sac_policy(policy: str, record: dict[str, Any], deterministic: bool, dev: torch.device) -> ActionVideoPolicy:
    from dcmrl_agent.pretrained import resolve_run_dir

    path = os.path.join(resolve_run_dir(policy), "sb3_sac.zip")
    if not os.path.isfile(path):
        raise VideoError(f"--policy {policy!r}: no sb3_sac.zip (SAC saves it when its run finishes); finish the run first")
    from stable_baselines3 import SAC

    model = SAC.load(path, device=dev)

    def make_actor(_env: gym.Env, _episode: int) -> Callable[[np.ndarray], np.ndarray]:
        return lambda obs: np.asarray(model.predict(obs, deterministic=deterministic)[0], dtype=np.float32)

    env_id = str(record.get("env"))
    obs_shape, act_shape = model.observation_space.shape or (0,), model.action_space.shape or (0,)
    return ActionVideoPolicy(
        "baseline-sac", domain_of_env(env_id), policy, make_actor, int(obs_shape[0]), int(act_shape[0]), env_id,
        record.get("task"),
    )  # fmt: skip


def _expert_policy(seed: int) -> ActionVideoPolicy:
    def make_actor(env: gym.Env, episode: int) -> Callable[[np.ndarray], np.ndarray]:
        from dcmrl_envs.kitchen.expert import KitchenExpert

        # created after the reset, on the episode's task; randomised from its own generator, no action noise
        return KitchenExpert(env.unwrapped, None, np.random.default_rng([seed, episode, 0xE8]))

    return ActionVideoPolicy(EXPERT, "kitchen", EXPERT, make_actor, note="the scripted expert")


# ------------------------------------------------------------------------------------------- frames
class FrameRecorder(gym.Wrapper):
    """Keeps ``env.render()`` frames of every episode run through it, at most ``2 * max_frames`` at a time.

    A frame is taken after each reset, after every ``stride``-th step (counted over all episodes)
    and after an episode's last step (:meth:`end_episode` for an episode that its policy ends). Whenever ``2 * max_frames`` frames are held, every other one
    is dropped and the stride doubles; :meth:`clip` thins what is left evenly to ``max_frames``.

    Args:
        env: an env built with ``render_mode="rgb_array"``.
        max_frames: most frames :meth:`clip` returns.
    """

    def __init__(self, env: gym.Env, max_frames: int) -> None:
        super().__init__(env)
        if max_frames < 1:
            raise ValueError(f"max_frames must be >= 1, got {max_frames}")
        self.max_frames = int(max_frames)
        self.stride = 1
        self.frames: list[np.ndarray] = []
        self._steps = 0
        self._last_captured = False

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._capture()
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        self._last_captured = False
        if terminated or truncated or self._steps % self.stride == 0:
            self._capture()
        return obs, reward, terminated, truncated, info

    def end_episode(self) -> None:
        """Take a frame of the current state unless the last step got one (an episode its policy ended early)."""
        if not self._last_captured:
            self._capture()

    def _capture(self) -> None:
        frame = self.env.render()
        if frame is None:
            raise VideoError("the env rendered no frame; build it with render_mode='rgb_array'")
        self.frames.append(np.array(frame, dtype=np.uint8, copy=True))
        self._last_captured = True
        if len(self.frames) >= 2 * self.max_frames:
            self.frames = self.frames[::2]
            self.stride *= 2

    def clip(self) -> list[np.ndarray]:
        """The frames kept, thinned evenly to at most ``max_frames`` (the first and the last kept)."""
        n = len(self.frames)
        if n <= self.max_frames:
            return list(self.frames)
        idx = np.unique(np.linspace(0, n - 1, self.max_frames).round().astype(int))
        return [self.frames[i] for i in idx]


# ------------------------------------------------------------------------------------ OpenGL, files
_GL_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="0.1"/></worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 16, 16)
r.update_scene(d)
r.render()
r.close()
"""
_gl_checked: dict[str, Optional[str]] = {}


def probe_gl(backend: str, timeout: float = 120.0) -> Optional[str]:
    """``None`` if MuJoCo renders offscreen with ``MUJOCO_GL=backend``, else why not (one line).

    The check renders a one-sphere model in a child process, so a backend that fails (or crashes)
    leaves this process's OpenGL untouched; the answer is remembered.
    """
    if backend not in _gl_checked:
        env = {**os.environ, "MUJOCO_GL": backend}
        try:
            proc = subprocess.run([sys.executable, "-c", _GL_PROBE], env=env, capture_output=True, text=True, timeout=timeout)
        except (OSError, subprocess.TimeoutExpired) as err:
            _gl_checked[backend] = f"the check failed ({type(err).__name__})"
        else:
            lines = [line.strip() for line in proc.stderr.splitlines() if line.strip()]
            _gl_checked[backend] = None if proc.returncode == 0 else (lines[-1][:200] if lines else f"exit status {proc.returncode}")
    return _gl_checked[backend]


def select_gl_backend() -> str:
    """The MuJoCo OpenGL backend that renders offscreen here, set as ``MUJOCO_GL`` when the user set none.

    With ``MUJOCO_GL`` unset, ``egl`` is tried first, then ``osmesa``; a value the user set is
    checked and kept.

    Raises:
        VideoError: the user's ``MUJOCO_GL`` cannot render, or neither backend can.
    """
    user = os.environ.get("MUJOCO_GL")
    if user:
        why = probe_gl(user)
        if why is not None:
            raise VideoError(
                f"MUJOCO_GL={user!r} cannot render offscreen here ({why}); unset MUJOCO_GL to let dcmrl try egl and "
                "osmesa, or set a backend that works"
            )
        return user
    reasons = []
    for backend in ("egl", "osmesa"):
        why = probe_gl(backend)
        if why is None:
            os.environ["MUJOCO_GL"] = backend
            return backend
        reasons.append(f"{backend}: {why}")
    raise VideoError(
        "rendering a kitchen env needs an offscreen OpenGL backend for MuJoCo and none works here "
        f"({'; '.join(reasons)}); install EGL or OSMesa (Debian: apt-get install libegl1 libosmesa6) or set MUJOCO_GL"
    )


def video_format(path: str | os.PathLike[str]) -> str:
    """The suffix of ``path`` (``.gif`` or ``.mp4``, lower case).

    Raises:
        VideoError: another suffix, or none.
    """
    suffix = os.path.splitext(os.fspath(path))[1].lower()
    if suffix not in VIDEO_SUFFIXES:
        raise VideoError(
            f"--out {os.fspath(path)!r}: unknown video format {suffix or '(no suffix)'!r}; use {' or '.join(VIDEO_SUFFIXES)}"
        )
    return suffix


def check_writer(suffix: str) -> None:
    """Raise :class:`VideoError` when the writer of ``suffix`` is not installed (imageio; imageio-ffmpeg for MP4)."""
    if importlib.util.find_spec("imageio") is None:
        raise VideoError(f'writing a {suffix} needs imageio, which is not installed; pip install "dcmrl[viz]"')
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise VideoError('writing an MP4 needs imageio-ffmpeg, which is not installed; pip install "dcmrl[viz]", or write a .gif')


def shared_palette(frames: Sequence[np.ndarray], colors: int = 256, sample: int = 16) -> list[np.ndarray]:
    """``frames`` with their colours mapped (without dithering) onto one palette built from up to ``sample`` of them.

    Pixels that do not change between frames then stay identical, so a GIF writer stores only the
    changed part of each frame.
    """
    from PIL import Image

    idx = np.unique(np.linspace(0, len(frames) - 1, min(sample, len(frames))).round().astype(int))
    palette = Image.fromarray(np.concatenate([frames[i] for i in idx], axis=0)).quantize(colors, method=Image.Quantize.MEDIANCUT)
    return [np.asarray(Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE).convert("RGB")) for f in frames]


def _even(frame: np.ndarray) -> np.ndarray:
    """``frame`` padded (edge pixels repeated) to even height and width, as H.264 in yuv420p needs."""
    h, w = frame.shape[:2]
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") if h % 2 or w % 2 else frame


def gif_delay_ms(fps: int) -> int:
    """The delay between GIF frames for ``fps``: whole 1/100 s, at least 2 (so 15 fps plays at 100 / 7 = 14.3)."""
    return 10 * max(2, round(100 / fps))


def encode_video(frames: Sequence[np.ndarray], suffix: str, fps: int) -> bytes:
    """``frames`` (``uint8 (H, W, 3)`` each) encoded as a looping GIF or an H.264 MP4 at ``fps`` frames per second."""
    import imageio.v3 as iio

    if not frames:
        raise VideoError("no frames to write")
    if suffix == ".gif":
        return iio.imwrite("<bytes>", np.stack(shared_palette(frames)), extension=".gif", duration=gif_delay_ms(fps), loop=0)
    return iio.imwrite(
        "<bytes>", np.stack([_even(f) for f in frames]), extension=".mp4", fps=fps, codec="libx264", macro_block_size=2,
    )  # fmt: skip


# ------------------------------------------------------------------------------------------ rollout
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
