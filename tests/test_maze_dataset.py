"""The maze dataset generator: Minari round trip, determinism across workers, checks, faults and bad input."""

from __future__ import annotations

import os

import h5py
import numpy as np
import pytest

from dcmrl_envs.cli import main
from dcmrl_envs.datasets import common, workers
from dcmrl_envs.datasets.maze import (
    MazeDatasetConfig,
    check_maze_dataset,
    generate_maze_dataset,
    generate_maze_episodes,
)
from dcmrl_envs.maze.families import family_goals
from dcmrl_envs.maze.layout import free_cells, paper_layout
from dcmrl_envs.maze.planner import bfs_distances, next_cells

minari = pytest.importorskip("minari")


@pytest.fixture
def datasets(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


@pytest.fixture
def tiny(datasets):
    """A tiny dataset, written once per test."""
    generate_maze_dataset(MazeDatasetConfig(episodes=6, seed=3), "dcmrl/tiny-v0", progress=False)
    return minari.load_dataset("dcmrl/tiny-v0")


def test_tiny_dataset_loads_back_with_minari(tiny):
    assert tiny.total_episodes == 6
    env = tiny.recover_environment()
    assert env.spec.id == "DCMRLMaze-train-v0" and env.observation_space.shape == (4,)
    assert tiny.recover_environment(eval_env=True).spec.id == "DCMRLMaze-target-v0"
    meta = tiny.storage.metadata["dcmrl"]
    assert meta["domain"] == "maze" and meta["excluded_families"] == ["target"]
    assert "zeros" in tiny.storage.metadata["description"]
    episode_meta = list(tiny.storage.get_episode_metadata(tiny.episode_indices))
    for ep, m in zip(tiny.iterate_episodes(), episode_meta):
        assert ep.observations.shape == (len(ep) + 1, 4) and ep.observations.dtype == np.float32
        assert ep.actions.shape == (len(ep), 2) and np.abs(ep.actions).max() <= 1.0
        assert not ep.rewards.any()
        assert np.abs(ep.observations[0, :2] - m["start"]).max() <= 0.1 + 1e-5  # env's own start noise
        if m["reached"]:
            assert np.linalg.norm(ep.observations[-1, :2] - m["goal"]) <= 0.5 + 1e-5
        # the recovered DCMRLMaze-train-v0 terminates only at a task goal: an episode ending at its own goal is truncated
        assert not ep.terminations.any() and ep.truncations[-1]
    assert check_maze_dataset(tiny) == []


def test_the_namespace_says_what_it_holds_and_a_missing_dataset_names_the_generator(tiny, datasets):
    import json

    from dcmrl_envs.datasets.common import open_dataset

    meta = json.loads((datasets / "dcmrl" / "namespace_metadata.json").read_text())
    assert meta["display_name"] == "dcmrl" and "no download" in meta["description"]
    with pytest.raises(FileNotFoundError, match="dcmrl-datasets maze --dataset-id dcmrl/absent-v0"):
        open_dataset("dcmrl/absent-v0")


def test_same_seed_gives_identical_arrays_for_1_and_2_workers():
    cfg = MazeDatasetConfig(steps=2500, seed=11)
    one, s1 = generate_maze_episodes(cfg, workers=1, progress=False)
    two, s2 = generate_maze_episodes(cfg, workers=2, progress=False)
    assert s1.steps == s2.steps >= 2500 and s1.steps - len(one[-1]) < 2500  # the shortest prefix reaching 2500
    assert len(one) == len(two)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.metadata["goal"], b.metadata["goal"])
    other, _ = generate_maze_episodes(MazeDatasetConfig(steps=2500, seed=12), progress=False)
    assert not np.array_equal(other[0].observations, one[0].observations)


def test_controller_reaches_most_goals_and_no_goal_is_near_an_excluded_one():
    episodes, summary = generate_maze_episodes(MazeDatasetConfig(episodes=40, seed=0), progress=False)
    assert summary.success_rate >= 0.9
    target = np.asarray(family_goals("target"))
    for ep in episodes:
        assert np.min(np.linalg.norm(target - ep.metadata["goal"], axis=1)) > 1.0
    # excluding more families excludes their goals too
    cfg = MazeDatasetConfig(episodes=30, seed=0, exclude_families=("target", "top-target"))
    top = np.asarray(family_goals("top-target"))
    for ep in generate_maze_episodes(cfg, progress=False)[0]:
        assert np.min(np.linalg.norm(top - ep.metadata["goal"], axis=1)) > 1.0


def test_planner_connects_every_pair_of_connected_free_cells():
    layout = paper_layout()
    component = np.isfinite(bfs_distances(layout, (10, 10)))
    cells = [tuple(int(v) for v in c) for c in free_cells(layout) if component[tuple(c)]]
    for goal in cells:
        dist = bfs_distances(layout, goal)
        nxt = next_cells(layout, dist)
        for start in cells:
            cell, steps = start, 0
            while cell != goal:
                r, c = (int(v) for v in nxt[cell])
                assert abs(r - cell[0]) + abs(c - cell[1]) == 1 and layout[r, c] == 0
                assert dist[r, c] == dist[cell] - 1
                cell, steps = (r, c), steps + 1
            assert steps == dist[start]


def _corrupt(root, dataset_id, edit):
    with h5py.File(root / dataset_id / "data" / "main_data.hdf5", "a") as f:
        edit(f)


def test_check_catches_a_corrupted_dataset(datasets, tiny, capsys):
    assert main(["check", "dcmrl/tiny-v0"]) == 0

    def into_a_wall(f):
        obs = f["episode_1/observations"]
        obs[3] = np.array([10.0, 7.0, 0.0, 0.0], dtype=np.float32)  # (10, 7) is a wall cell

    _corrupt(datasets, "dcmrl/tiny-v0", into_a_wall)

    def wild_action(f):
        f["episode_2/actions"][0] = np.array([3.0, 0.0], dtype=np.float32)

    _corrupt(datasets, "dcmrl/tiny-v0", wild_action)

    def excluded_goal(f):
        f["episode_4"].attrs["goal"] = np.asarray(family_goals("target")[0])

    _corrupt(datasets, "dcmrl/tiny-v0", excluded_goal)
    capsys.readouterr()
    assert main(["check", "dcmrl/tiny-v0"]) == 1
    out = capsys.readouterr().out
    assert "episode 1: position jumps" in out and "episode 1: position [10.0, 7.0] at step 3 is inside a wall" in out
    assert "episode 2: actions out of [-1, 1]" in out
    assert "episode 4: its goal" in out and "excluded goal" in out


def test_cli_generates_summarises_refuses_existing_and_overwrites(datasets, capsys):
    def args(seed):
        return ["maze", "--episodes", "3", "--seed", str(seed), "--dataset-id", "dcmrl/cli-v0"]

    assert main(args(1)) == 0
    out = capsys.readouterr().out
    for word in ("episodes      3", "success rate", "steps/s"):
        assert word in out
    first = minari.load_dataset("dcmrl/cli-v0")[0].observations
    assert main(args(2)) == 2
    assert "already exists" in capsys.readouterr().err
    assert np.array_equal(minari.load_dataset("dcmrl/cli-v0")[0].observations, first)  # untouched
    assert main(args(2) + ["--overwrite"]) == 0
    second = minari.load_dataset("dcmrl/cli-v0")[0].observations
    assert not np.array_equal(first, second)
    assert [p.name for p in datasets.iterdir() if p.name.startswith(common.TMP_PREFIX)] == []


def test_plot_writes_a_png(datasets, tiny, tmp_path):
    out = tmp_path / "cover.png"
    assert main(["plot", "dcmrl/tiny-v0", "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_interrupted_write_leaves_no_half_written_dataset(datasets, monkeypatch):
    real = minari.create_dataset_from_buffers

    def interrupted(*args, **kwargs):
        real(*args, **kwargs)  # the files exist in the temporary folder...
        raise KeyboardInterrupt  # ...when the user presses Ctrl-C

    monkeypatch.setattr(minari, "create_dataset_from_buffers", interrupted)
    with pytest.raises(KeyboardInterrupt):
        generate_maze_dataset(MazeDatasetConfig(episodes=2), "dcmrl/cut-v0", progress=False)
    assert not (datasets / "dcmrl" / "cut-v0").exists()
    assert [p for p in datasets.iterdir() if p.name.startswith(common.TMP_PREFIX)] == []
    with pytest.raises(FileNotFoundError, match="no dataset 'dcmrl/cut-v0'"):
        from dcmrl_envs.datasets.cli import _load

        _load("dcmrl/cut-v0")


def test_stale_temporary_folders_of_dead_processes_are_removed(datasets):
    datasets.mkdir(parents=True, exist_ok=True)
    dead = datasets / f"{common.TMP_PREFIX}999999999-abc"
    alive = datasets / f"{common.TMP_PREFIX}{os.getpid()}-abc"
    dead.mkdir()
    alive.mkdir()
    common.remove_stale_tmp_dirs()
    assert not dead.exists() and alive.exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["maze", "--episodes", "0"],
        ["maze", "--episodes", "-3"],
        ["maze", "--episodes", "3", "--steps", "100"],
        ["maze", "--action-noise", "5"],
        ["maze", "--workers", "zero"],
        ["maze", "--exclude-families", "elsewhere"],
        ["check"],
    ],
)
def test_nonsense_arguments_are_usage_errors(argv, datasets, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err


@pytest.mark.parametrize("dataset_id, message", [("not an id!", "malformed dataset id"), ("dcmrl/maze", "name-vN")])
def test_bad_dataset_ids(dataset_id, message, datasets, capsys):
    assert main(["maze", "--episodes", "1", "--dataset-id", dataset_id]) == 2
    assert message in capsys.readouterr().err


def test_config_errors():
    with pytest.raises(ValueError, match="exactly one of episodes and steps"):
        MazeDatasetConfig()
    with pytest.raises(ValueError, match="unknown family"):
        MazeDatasetConfig(episodes=1, exclude_families=("nowhere",))
    with pytest.raises(ValueError, match="cell_noise"):
        MazeDatasetConfig(episodes=1, cell_noise=0.6)
    with pytest.raises(ValueError, match="workers must be >= 1"):
        list(workers.generate_episodes(lambda: None, lambda s, i: None, [0], workers=0))


def test_a_relative_datasets_path_works(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", "relative/minari")
    generate_maze_dataset(MazeDatasetConfig(episodes=2), "dcmrl/rel-v0", progress=False)
    assert minari.load_dataset("dcmrl/rel-v0").total_episodes == 2
    assert (tmp_path / "relative" / "minari" / "dcmrl" / "rel-v0").is_dir()


def test_shared_episode_checks_on_hand_made_episodes():
    class Ep:  # the attributes of a Minari EpisodeData that the checks read
        def __init__(self, obs, act, rewards=None):
            self.id, self.observations, self.actions = 7, obs, act
            self.rewards = np.zeros(len(act)) if rewards is None else rewards

        def __len__(self):
            return len(self.actions)

    obs, act = np.zeros((4, 4), np.float32), np.zeros((3, 2), np.float32)
    assert common.check_episode_arrays(Ep(obs, act), 4, 2) == ([], True)
    problems, usable = common.check_episode_arrays(Ep(obs.astype(np.float64), act), 4, 2)
    assert not usable and "observations must be float32 (4, 4)" in problems[0]
    nan = obs.copy()
    nan[2, 1] = np.nan
    assert common.check_episode_arrays(Ep(nan, act), 4, 2) == (["episode 7: non-finite values"], False)
    problems, usable = common.check_episode_arrays(Ep(obs, np.full((3, 2), 1.5, np.float32), np.ones(3)), 4, 2)
    assert usable and len(problems) == 2 and "actions out of [-1, 1]" in problems[0] and "non-zero rewards" in problems[1]


def test_no_episode_ends_inside_a_target_success_disc(datasets):
    """Goals are excluded by the success radius plus the end tolerance, so no episode ends at a target."""
    from dcmrl_envs.datasets.maze import target_visits

    cfg = MazeDatasetConfig(episodes=40, seed=0)
    assert cfg.exclusion_radius == pytest.approx(1.0 + cfg.goal_radius)
    generate_maze_dataset(cfg, "dcmrl/targets-v0", progress=False)
    data = minari.load_dataset("dcmrl/targets-v0")
    ended, passed, n = target_visits(data)
    assert n == 40 and ended == 0 and passed >= ended
    targets = np.asarray(family_goals("target"), dtype=float)
    for ep in data.iterate_episodes():
        assert np.linalg.norm(targets - ep.observations[-1, :2], axis=1).min() >= 1.0


def test_check_reports_episodes_that_end_at_a_target_goal(datasets):
    """With the old 1.0 exclusion some episodes end inside a target disc: check names them."""
    from dcmrl_envs.datasets.maze import target_visits

    generate_maze_dataset(MazeDatasetConfig(episodes=60, seed=0, exclusion_radius=0.0), "dcmrl/near-v0", progress=False)
    data = minari.load_dataset("dcmrl/near-v0")
    ended, _, _ = target_visits(data)
    problems = [p for p in check_maze_dataset(data) if "a solved target task" in p]
    assert ended > 0 and len(problems) == ended
