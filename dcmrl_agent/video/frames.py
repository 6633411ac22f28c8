"""Frames and files of a video: the recorder wrapper, MuJoCo's offscreen OpenGL, GIF / MP4 encoding.

* :class:`FrameRecorder` keeps ``env.render()`` frames of the episodes run through it, thinning
  them (the stride doubles) so that a long episode holds at most ``2 * max_frames`` at a time.
* :func:`select_gl_backend` finds an OpenGL backend MuJoCo renders with offscreen (kitchen):
  ``MUJOCO_GL=egl``, then ``osmesa``, each checked in a child process; a ``MUJOCO_GL`` the user set
  is checked and kept.
* :func:`encode_video` turns frames into the bytes of a GIF (imageio's pillow plugin, one palette
  shared by every frame so only what changed is stored) or an H.264 MP4 (imageio-ffmpeg).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Sequence
from typing import Any, Optional, SupportsFloat

import gymnasium as gym
import numpy as np

#: the file formats :func:`record_video` writes, by suffix
VIDEO_SUFFIXES: tuple[str, ...] = (".gif", ".mp4")
#: frames per second a GIF can play (its delays are in 1/100 s; browsers slow delays under 0.02 s down)
MAX_FPS = 50
#: most frames a clip may keep (twice as many are held in memory while recording)
MAX_FRAMES_LIMIT = 2000
#: side of rendered kitchen frames (pixels; a multiple of 16, as video codecs like)
KITCHEN_FRAME_PX = 240


class VideoError(ValueError):
    """An argument of a video is invalid, a dependency is missing, or no OpenGL backend can render."""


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
