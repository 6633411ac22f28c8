import os

import numpy as np
import pytest
import torch

from dcmrl_agent.common.checkpoint import (
    CheckpointError,
    load_checkpoint,
    load_config_json,
    numpy_rng_state,
    save_checkpoint,
    save_config_json,
    set_numpy_rng_state,
    set_torch_rng_state,
    torch_rng_state,
)


def test_round_trip_and_no_temporary_files(tmp_path):
    path = tmp_path / "c.pt"
    net = torch.nn.Linear(3, 2)
    save_checkpoint(path, {"model": net.state_dict(), "step": 7})
    state = load_checkpoint(path, ["model", "step"])
    assert state["step"] == 7
    assert all(torch.equal(state["model"][k], v) for k, v in net.state_dict().items())
    assert os.listdir(tmp_path) == ["c.pt"]
    save_checkpoint(path, {"step": 8})  # overwrite in place
    assert load_checkpoint(path)["step"] == 8


def test_missing_truncated_and_incomplete(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "nope.pt")
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"model": torch.nn.Linear(30, 20).state_dict()})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(path)
    save_checkpoint(path, {"model": {}})
    with pytest.raises(CheckpointError, match="lacks optimizer"):
        load_checkpoint(path, ["model", "optimizer"])
    torch.save({"x": 1}, path)
    with pytest.raises(CheckpointError, match="not a dcmrl checkpoint"):
        load_checkpoint(path)


def test_rng_states_round_trip(tmp_path):
    rng = np.random.default_rng(11)
    rng.random(3)
    gen = torch.Generator().manual_seed(5)
    torch.rand(3, generator=gen)
    save_checkpoint(tmp_path / "r.pt", {"np": numpy_rng_state(rng), "torch": torch_rng_state(gen)})
    state = load_checkpoint(tmp_path / "r.pt")
    rng2, gen2 = np.random.default_rng(0), torch.Generator()
    set_numpy_rng_state(rng2, state["np"])
    set_torch_rng_state(gen2, state["torch"])
    assert rng.random() == rng2.random()
    assert torch.equal(torch.rand(4, generator=gen), torch.rand(4, generator=gen2))


def test_config_json(tmp_path):
    save_config_json(tmp_path, {"a": 1, "b": [1, 2]})
    assert load_config_json(tmp_path) == {"a": 1, "b": [1, 2]}
    with pytest.raises(CheckpointError, match="no config.json"):
        load_config_json(tmp_path / "elsewhere")
    (tmp_path / "config.json").write_text("{")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_config_json(tmp_path)
