"""``dcmrl_envs.benchmark(name)``: the task families as Meta-World-style benchmarks."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

import dcmrl_envs
from dcmrl_envs import Benchmark, benchmark, list_benchmarks
from dcmrl_envs.tasks import KitchenTask, MazeTask

#: name -> (train size, {test split: size})
SIZES = {
    "maze": (40, {"target": 10}),
    "maze-20": (20, {"target": 10}),
    "maze-10": (10, {"target": 10}),
    "maze-top": (10, {"aligned": 10, "misaligned": 10}),
    "kitchen": (23, {"target": 10}),
}
#: every (benchmark, split) pair, "train" included
SPLITS = [(name, split) for name, (_, tests) in SIZES.items() for split in ("train", *tests)]


def test_list_benchmarks_names_every_benchmark():
    assert list_benchmarks() == list(SIZES)
    assert all(isinstance(benchmark(name), Benchmark) for name in list_benchmarks())


@pytest.mark.parametrize("name", list(SIZES))
def test_sizes_splits_and_ids(name):
    bench = benchmark(name)
    n_train, tests = SIZES[name]
    assert bench.name == name
    assert len(bench.train_tasks) == n_train
    assert {split: len(s.tasks) for split, s in bench.test_splits.items()} == tests
    first = next(iter(tests))  # the default test split is the first one
    assert bench.test_tasks == bench.test_splits[first].tasks and bench.test_env_id == bench.test_splits[first].env_id
    assert isinstance(bench.train_tasks, tuple) and isinstance(bench.test_tasks, tuple)
    kind = KitchenTask if name == "kitchen" else MazeTask
    assert all(isinstance(t, kind) for s in ("train", *tests) for t in bench.split(s).tasks)
    ids = dcmrl_envs.KITCHEN_IDS if name == "kitchen" else dcmrl_envs.MAZE_IDS
    assert bench.train_env_id in ids and all(s.env_id in ids for s in bench.test_splits.values())


def test_maze_top_splits_are_the_top_and_bottom_families():
    bench = benchmark("maze-top")
    assert bench.train_env_id == "DCMRLMaze-top-train-v0"
    assert bench.test_splits["aligned"].env_id == "DCMRLMaze-top-target-v0"
    assert bench.test_splits["misaligned"].env_id == "DCMRLMaze-bottom-target-v0"
    assert min(t.goal[1] for t in bench.test_splits["aligned"].tasks) >= 17  # top: large column
    assert max(t.goal[1] for t in bench.test_splits["misaligned"].tasks) <= 3  # bottom


@pytest.mark.parametrize("name", list(SIZES))
def test_train_and_test_tasks_are_disjoint(name):
    bench = benchmark(name)
    train = set(bench.train_tasks)
    assert len(train) == len(bench.train_tasks)
    for split in bench.test_splits.values():
        assert not train & set(split.tasks), split.name
        assert len(set(split.tasks)) == len(split.tasks)


@pytest.mark.parametrize("name, split", SPLITS)
def test_made_env_runs_the_benchmarks_tasks(name, split):
    # guards against the Meta-World registration bug (an id giving another split's tasks)
    bench = benchmark(name)
    if split == "train":
        env = bench.make_train_env()
    elif split == next(iter(bench.test_splits)):
        env = bench.make_test_env()
    else:
        env = bench.make_env(split)
    try:
        assert env.spec.id == bench.split(split).env_id
        assert env.unwrapped.tasks == bench.split(split).tasks
    finally:
        env.close()


def test_make_env_passes_kwargs_through():
    bench = benchmark("maze-10")
    env = bench.make_train_env(goal_observable=True, reward_type="dense", task_seed=4)
    assert env.observation_space.shape == (6,) and env.unwrapped.reward_type == "dense"
    assert env.unwrapped.task_seed == 4 and env.spec.kwargs["task_seed"] == 4
    env = bench.make_env("target", max_episode_steps=7)
    assert env.spec.max_episode_steps == 7


def test_benchmarks_are_frozen_and_shared():
    bench = benchmark("maze")
    with pytest.raises(dataclasses.FrozenInstanceError):
        bench.name = "other"  # type: ignore[misc]
    with pytest.raises(TypeError):
        bench.test_splits["other"] = bench.train  # type: ignore[index]
    assert benchmark("maze") is bench and hash(bench) == hash(benchmark("maze"))


@pytest.mark.parametrize("name", ["ML10", "Maze", "", None, 3])
def test_unknown_benchmark_names_the_value_and_the_known_ones(name):
    with pytest.raises(ValueError) as err:
        benchmark(name)
    text = str(err.value)
    assert repr(name) in text and all(known in text for known in SIZES)


def test_unknown_split_names_the_splits():
    with pytest.raises(ValueError, match=r"no split 'target'.*'train', 'aligned', 'misaligned'"):
        benchmark("maze-top").make_env("target")


def test_benchmarks_need_neither_mujoco_nor_torch():
    code = (
        "import sys, dcmrl_envs\n"
        "for name in dcmrl_envs.list_benchmarks():\n"
        "    b = dcmrl_envs.benchmark(name); b.train_tasks, b.test_tasks, dict(b.test_splits)\n"
        "bad = [m for m in ('mujoco', 'torch', 'gymnasium_robotics') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
