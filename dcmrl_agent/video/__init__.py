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
shadows: a software OpenGL (Mesa on the CPU) takes about 0.8 s a frame with them, 0.15 s without.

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

Modules: :mod:`~dcmrl_agent.video.policies` (what acts, by run kind), :mod:`~dcmrl_agent.video.frames`
(the frame recorder, OpenGL, GIF / MP4 encoding), :mod:`~dcmrl_agent.video.record` (the rollout).

The names below are loaded on first use, so ``import dcmrl_agent.video.frames`` (what the CLI's
parser reads its limits from) does not import torch.
"""

from __future__ import annotations

from dcmrl_envs.lazy import lazy_names

#: the submodules and the public names they define
_WHERE, __getattr__ = lazy_names(__name__, {
    "dcmrl_agent.video.frames": ("KITCHEN_FRAME_PX", "MAX_FPS", "MAX_FRAMES_LIMIT", "VIDEO_SUFFIXES", "FrameRecorder",
                                 "VideoError", "encode_video", "probe_gl", "select_gl_backend", "video_format"),
    "dcmrl_agent.video.policies": ("EXPERT", "ActionVideoPolicy", "SkillVideoPolicy", "VideoPolicy", "load_video_policy"),
    "dcmrl_agent.video.record": ("VideoResult", "record_video", "summary_line"),
})  # fmt: skip
__all__ = sorted(_WHERE)
