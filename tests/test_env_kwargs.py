"""Env constructor arguments are checked: bool means bool, sizes and radii positive and finite, layouts bounded,
unknown keywords refused in one line (``make_env``), and ``--env-kwargs`` cannot change the task set."""

from __future__ import annotations

import math

import pytest

from dcmrl_envs.kitchen.env import DCMRLKitchenEnv
from dcmrl_envs.maze.env import DCMRLMazeEnv


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"goal_observable": "no"}, "goal_observable must be True or False, got 'no'"),
        ({"goal_observable": "False"}, "goal_observable must be True or False, got 'False'"),
        ({"allow_degenerate": 1}, "allow_degenerate must be True or False"),
        ({"success_radius": math.inf}, "success_radius must be a finite number > 0, got inf"),
        ({"success_radius": math.nan}, "success_radius must be a finite number > 0"),
        ({"success_radius": 0}, "success_radius must be a finite number > 0"),
        ({"render_cell_px": 0}, "render_cell_px must be an integer in [1, 256], got 0"),
        ({"render_cell_px": 2.5}, "render_cell_px must be an integer"),
        ({"layout_size": 2000, "layout_seed": 0}, "layout_size must be an integer in [8, 100], got 2000"),
    ],
)
def test_maze_kwargs_checked(kwargs, needle):
    with pytest.raises(ValueError) as err:
        DCMRLMazeEnv("train10", **kwargs)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_maze_numpy_bool_still_accepted():
    import numpy as np

    assert DCMRLMazeEnv("train10", goal_observable=np.bool_(True)).observation_space.shape == (6,)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"goal_observable": "no"}, "goal_observable must be True or False"),
        ({"width": 0, "height": 0}, "width must be an integer in [1, 4096], got 0"),
        ({"height": -3}, "height must be an integer in [1, 4096], got -3"),
        ({"robot_noise_ratio": math.nan}, "robot_noise_ratio must be a finite number in [0, 1], got nan"),
        ({"object_noise_ratio": -0.1}, "object_noise_ratio must be a finite number in [0, 1]"),
    ],
)
def test_kitchen_kwargs_checked(kwargs, needle):
    with pytest.raises(ValueError) as err:
        DCMRLKitchenEnv("train", **kwargs)
    assert needle in str(err.value)


def test_unknown_env_kwarg_one_line():
    from dcmrl_agent.common.config import ConfigError
    from dcmrl_agent.common.envs import make_env

    with pytest.raises(ConfigError, match=r"^env 'DCMRLMaze-train10-v0' takes no keyword argument 'bogus'; it takes: family, "):
        make_env("DCMRLMaze-train10-v0", 0, {"bogus": 1})
    make_env("DCMRLMaze-train10-v0", 50, {"reward_type": "dense"}).close()  # known ones still pass


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ('{"family": "target"}', "--env-kwargs may not set family"),
        ('{"bogus": 1}', "takes no keyword argument 'bogus'"),
        ('{"goal_observable": "no"}', "goal_observable must be True or False"),
        ('{"success_radius": Infinity}', "success_radius must be a finite number > 0, got inf"),
        ("[1]", "--env-kwargs must be a JSON object"),
    ],
)
def test_cli_env_kwargs_one_line(tmp_path, capsys, kwargs, needle):
    from dcmrl_agent.cli import main
    from tests.cli_helpers import one_error_line

    out = tmp_path / "p"
    argv = ["baseline", "pearl", "--env", "DCMRLMaze-train10-v0", "--preset", "smoke", "--out", str(out), "--device", "cpu",
            "--no-progress", "--env-kwargs", kwargs]  # fmt: skip
    assert main(argv) == 2
    one_error_line(capsys, "dcmrl baseline pearl: error:", needle)
    assert not out.exists()


def test_env_kwargs_and_config_fields_share_one_check():
    """One validation layer: the env constructors' number checks are the config fields' Check."""
    import dcmrl_agent.common.validation as agent_side
    from dcmrl_envs.validation import Check, check_number

    assert agent_side.Check is Check and agent_side.check_value.__module__ == "dcmrl_envs.validation"
    with pytest.raises(ValueError, match=r"^width must be an integer in \[1, 4096\], got 0$"):
        check_number("width", 0, low=1, high=4096, integer=True)
    with pytest.raises(ValueError, match=r"^radius must be a finite number > 0, got nan$"):
        check_number("radius", float("nan"), low=0, low_open=True)
    assert check_number("radius", 2, low=0, low_open=True) == 2.0 and isinstance(check_number("n", 3, integer=True), int)
