"""The shipped maze data: layout, layout sampler, family sizes and splits, planner."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dcmrl_envs.maze.families import family_goals, family_names, paper_start, paper_success_radius
from dcmrl_envs.maze.layout import (
    LayoutError,
    free_cells,
    is_free,
    layout_to_str,
    paper_layout,
    parse_layout,
    sample_layout,
)
from dcmrl_envs.maze.planner import bfs_distances, shortest_path

# The paper's layout, typed here so that the test does not trust the shipped file.
PAPER_ROWS = [
    "######################",
    "#OOOOOOOOOOOO#OOO#OOO#",
    "#OOOO#O#OOOOO#OOO#OOO#",
    "#OOO##O####OO#OOO#OOO#",
    "#OOOO#O#OOOOO#OOO#OOO#",
    "#OOOOOOOOOOOO#OO###OO#",
    "#OOOOOO#O#OOO#OOOOOOO#",
    "#O######O#OO###O###OO#",
    "#OOOOOO#O#OOOOOO#OOOO#",
    "#O#O#OOOOOOO###O#OOOO#",
    "#O#O####OOOOOOOO#OOOO#",
    "#O#O#OOOOOOOOOOO#OOOO#",
    "#OO#OOOO#O#OOOO####OO#",
    "#OO#OOOO#O######OO#OO#",
    "#OO#OOOO#O#OOOO####OO#",
    "#O###OOOOOOOOOOO#O#OO#",
    "#OOOOOOOOO#O#OOOO###O#",
    "#O###OO####O###OOOOOO#",
    "#OO#OOOOOO#O#OOOO###O#",
    "#OO#OOOOOOOOOOOOOO#OO#",
    "#OOOOOOOOOOOOOOOOO#OO#",
    "######################",
]

SIZES = {"train": 40, "train20": 20, "train10": 10, "target": 10, "top-train": 10, "top-target": 10, "bottom-target": 10}


def test_shipped_layout_is_the_papers_and_the_sampler_reproduces_it():
    assert layout_to_str(paper_layout()) == "\n".join(PAPER_ROWS)
    np.testing.assert_array_equal(sample_layout(20, 0), paper_layout())


def test_sampler_is_deterministic_and_seeds_differ():
    np.testing.assert_array_equal(sample_layout(30, 4), sample_layout(30, 4))
    assert not np.array_equal(sample_layout(20, 1), sample_layout(20, 0))
    big = sample_layout(40, 0)
    assert big.shape == (42, 42) and 0.25 <= big[1:-1, 1:-1].mean() < 0.4
    parse_layout(layout_to_str(big))  # a valid, enclosed layout


def test_layout_errors_are_layout_errors_and_value_errors():
    with pytest.raises(LayoutError):
        parse_layout("#")
    with pytest.raises(ValueError, match="no free cell"):
        parse_layout("###\n###\n###")
    with pytest.raises(ValueError, match="layout_seed"):
        sample_layout(20, -1)


def test_family_sizes_start_and_radius():
    assert {name: len(family_goals(name)) for name in family_names()} == SIZES
    assert paper_start() == (10.0, 10.0)
    assert paper_success_radius() == 1.0
    # spot checks against the paper's task file
    assert family_goals("train")[0] == (8.0, 2.0) and family_goals("train")[-1] == (15.0, 9.0)
    assert family_goals("target")[0] == (12.0, 7.0) and family_goals("target")[-1] == (20.0, 16.0)
    assert family_goals("train10") == family_goals("train20")[:10]


def test_every_goal_is_a_free_cell_and_reachable_from_the_start():
    layout = paper_layout()
    dist = bfs_distances(layout, (10, 10))
    for name in family_names():
        for goal in family_goals(name):
            assert is_free(layout, goal), (name, goal)
            assert np.isfinite(dist[int(goal[0]), int(goal[1])]), (name, goal)


def test_train_and_target_families_are_disjoint():
    target = set(family_goals("target"))
    for train in ("train", "train20", "train10"):
        assert not target & set(family_goals(train)), train
    top_train, top_target, bottom = (set(family_goals(n)) for n in ("top-train", "top-target", "bottom-target"))
    assert not top_train & top_target and not top_train & bottom and not top_target & bottom
    # the split really is top (large y = column) versus bottom
    assert min(g[1] for g in top_train | top_target) >= 17 and max(g[1] for g in bottom) <= 3
    for name in family_names():  # no duplicate goal within a family
        assert len(set(family_goals(name))) == len(family_goals(name)), name


def test_planner_paths_are_shortest_and_valid():
    layout = paper_layout()
    reachable = np.isfinite(bfs_distances(layout, (10, 10)))
    # the paper's maze has two enclosed pockets, (13, 16)-(13, 17) and (15, 17); the rest is connected
    assert [tuple(c) for c in free_cells(layout) if not reachable[tuple(c)]] == [(13, 16), (13, 17), (15, 17)]
    cells = [tuple(int(v) for v in c) for c in free_cells(layout) if reachable[tuple(c)]]
    rng = np.random.default_rng(0)
    pairs = [(cells[i], cells[j]) for i, j in rng.integers(len(cells), size=(150, 2))]
    for start, goal in pairs:
        path = shortest_path(layout, start, goal)
        assert path[0] == start and path[-1] == goal
        assert len(path) - 1 == bfs_distances(layout, goal)[start]
        for a, b in itertools.pairwise(path):
            assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 and layout[b] == 0


def test_planner_bad_cells():
    layout = paper_layout()
    with pytest.raises(ValueError, match="is a wall"):
        shortest_path(layout, (10, 10), (10, 7))
    with pytest.raises(ValueError, match="outside"):
        shortest_path(layout, (10, 10), (30, 7))
    walled = parse_layout("#####\n#O#O#\n#####")
    with pytest.raises(ValueError, match="cannot be reached"):
        shortest_path(walled, (1, 1), (1, 3))
