"""The kitchen dataset generator: orderings, Minari round trip, determinism across workers, checks."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from dcmrl_envs.cli import main
from dcmrl_envs.datasets.kitchen import (
    KitchenDatasetConfig,
    check_kitchen_dataset,
    dataset_orderings,
    generate_kitchen_dataset,
    generate_kitchen_episodes,
    kitchen_dataset_stats,
)
from dcmrl_envs.kitchen.families import family_tasks
from dcmrl_envs.tasks import KITCHEN_SUBTASKS

minari = pytest.importorskip("minari")

TARGET = {t.subtasks for t in family_tasks("target")}


@pytest.fixture
def datasets(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def test_orderings_are_all_4_of_7_but_the_targets():
    orderings = dataset_orderings()
    assert len(orderings) == 7 * 6 * 5 * 4 - 10 == len(set(orderings))
    assert not TARGET & set(orderings)
    assert all(len(set(o)) == 4 and set(o) <= set(KITCHEN_SUBTASKS) for o in orderings)
    train = {t.subtasks for t in family_tasks("train")}
    assert train <= set(orderings)  # the meta-training orderings can appear in the data


def test_tiny_dataset_loads_back_and_records_orderings(datasets):
    cfg = KitchenDatasetConfig(episodes=2, seed=5, max_episode_steps=40)
    generate_kitchen_dataset(cfg, "dcmrl/kitchen-tiny-v0", progress=False)
    ds = minari.load_dataset("dcmrl/kitchen-tiny-v0")
    assert ds.total_episodes == 2 and ds.recover_environment().spec.id == "DCMRLKitchen-train-v0"
    assert ds.storage.metadata["dcmrl"]["domain"] == "kitchen"
    for ep, m in zip(ds.iterate_episodes(), ds.storage.get_episode_metadata(ds.episode_indices)):
        assert ep.observations.shape == (len(ep) + 1, 59) and ep.observations.dtype == np.float32
        assert ep.actions.shape == (len(ep), 9) and np.abs(ep.actions).max() <= 1.0
        assert not ep.rewards.any() and len(ep) <= 40
        ordering = tuple(json.loads(m["ordering"]))
        assert ordering not in TARGET and [KITCHEN_SUBTASKS[i] for i in m["ordering_ids"]] == list(ordering)
        completed = json.loads(m["completed"])
        assert tuple(completed) == ordering[: len(completed)]
    # 40 steps are too few for four subtasks: the check reports the low success rates, and nothing else
    problems = check_kitchen_dataset(ds)
    assert problems == [
        "all-four success rate 0.00 is below 0.8",
        "all four within 280 steps in 0.00 of the episodes, below 0.8",
    ]
    assert check_kitchen_dataset(ds, min_success_rate=0.0) == []
    stats = kitchen_dataset_stats(ds)
    assert stats["episodes"] == 2 and stats["all_four_within_limit"] == 0 and stats["task_limit"] == 280


def test_same_seed_gives_identical_arrays_for_1_and_2_workers():
    cfg = KitchenDatasetConfig(episodes=3, seed=2, max_episode_steps=25)
    one, _ = generate_kitchen_episodes(cfg, workers=1, progress=False)
    two, _ = generate_kitchen_episodes(cfg, workers=2, progress=False)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        assert a.metadata["ordering"] == b.metadata["ordering"]
    assert len({ep.metadata["ordering"] for ep in one}) > 1 or not np.array_equal(one[0].actions, one[1].actions)


@pytest.mark.slow
def test_full_episodes_complete_their_four_subtasks():
    cfg = KitchenDatasetConfig(episodes=3, seed=0)
    assert cfg.max_episode_steps == 300  # the tasks' 280 steps plus a margin
    episodes, summary = generate_kitchen_episodes(cfg, progress=False)
    assert summary.success_rate >= 1 / 3
    for ep in episodes:
        if ep.metadata["all_done"]:
            assert ep.metadata["n_completed"] == 4
        assert not ep.terminations.any() and ep.truncations[-1]  # the recovered task env has no terminal state there


def test_check_catches_a_target_ordering_and_a_wild_action(datasets, capsys):
    generate_kitchen_dataset(KitchenDatasetConfig(episodes=2, max_episode_steps=20), "dcmrl/k-v0", progress=False)
    path = datasets / "dcmrl" / "k-v0" / "data" / "main_data.hdf5"
    with h5py.File(path, "a") as f:
        f["episode_0"].attrs["ordering"] = json.dumps(list(family_tasks("target")[0].subtasks))
        f["episode_0"].attrs["completed"] = json.dumps([])
        f["episode_1/actions"][3] = np.full(9, 2.0, dtype=np.float32)
    assert main(["check", "dcmrl/k-v0", "--min-success-rate", "0"]) == 1
    out = capsys.readouterr().out
    assert "all four subtasks within 280 steps: 0/2 (0%)" in out
    assert "episode 0: ordering" in out and "is a target ordering" in out
    assert "episode 1: actions out of [-1, 1]" in out


def test_plot_and_cli_errors(datasets, tmp_path, capsys):
    assert main(["kitchen", "--episodes", "1", "--max-episode-steps", "15", "--dataset-id", "dcmrl/kp-v0"]) == 0
    assert "episodes      1" in capsys.readouterr().out
    out = tmp_path / "k.png"
    assert main(["plot", "dcmrl/kp-v0", "--out", str(out)]) == 0 and out.read_bytes()[:4] == b"\x89PNG"
    assert main(["kitchen", "--episodes", "1", "--max-episode-steps", "15", "--dataset-id", "dcmrl/kp-v0"]) == 2
    assert "already exists" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["kitchen", "--action-noise", "3"])
    with pytest.raises(ValueError, match="max_episode_steps"):
        KitchenDatasetConfig(max_episode_steps=3)
