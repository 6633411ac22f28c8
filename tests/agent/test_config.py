import dataclasses

import pytest

from dcmrl_agent.common.config import (
    DOMAINS,
    PRESETS,
    BaselineConfig,
    ConfigError,
    SACConfig,
    SkillConfig,
    from_dict,
    load_config,
    preset,
    save_config,
    to_dict,
)


@pytest.mark.parametrize("cls", [SkillConfig, SACConfig, BaselineConfig])
@pytest.mark.parametrize("domain", DOMAINS)
@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_round_trips_json_and_yaml(cls, domain, name, tmp_path):
    cfg = preset(cls, name, domain)
    assert dataclasses.is_dataclass(cfg)
    for ext in ("json", "yaml"):
        path = tmp_path / f"c.{ext}"
        save_config(cfg, path)
        assert load_config(cls, path) == cfg


def test_paper_numbers():
    maze, kitchen = preset(SkillConfig, "paper", "maze"), preset(SkillConfig, "paper", "kitchen")
    assert (maze.horizon, maze.latent_dim, maze.encoder_hidden, maze.policy_layers, maze.prior_layers) == (10, 10, 128, 4, 6)
    assert maze.beta == 1e-2 and kitchen.beta == 5e-4
    # the reference's kitchen checkpoints: 6-layer skill policy, 7-layer prior (quick keeps the sizes)
    for name in ("paper", "quick"):
        k = preset(SkillConfig, name, "kitchen")
        assert (k.horizon, k.latent_dim, k.encoder_hidden, k.policy_hidden, k.policy_layers, k.prior_layers) == (10, 10, 128, 128, 6, 7)
    # quick kitchen skills: beta 1.5e-4 for 400 epochs, the setting at which prior-driven skills reached
    # every subtask in >= 10% of episodes on a fresh evaluation seed (the reference's 5e-4, and every
    # beta tried at 240 epochs, left some under); the maze keeps 1e-2 and 20 epochs
    quick = preset(SkillConfig, "quick", "kitchen")
    assert (quick.beta, quick.epochs) == (1.5e-4, 400.0)
    assert (preset(SkillConfig, "quick", "maze").beta, preset(SkillConfig, "quick", "maze").epochs) == (1e-2, 20.0)
    sac = preset(SACConfig, "paper", "maze")
    assert (sac.gamma, sac.tau, sac.lr, sac.n_critics) == (0.99, 0.005, 3e-4, 2)


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SkillConfig().beta = 1.0  # type: ignore[misc]


def test_unknown_preset_domain_and_field_are_named(tmp_path):
    with pytest.raises(ConfigError, match="'huge'"):
        preset(SkillConfig, "huge")
    with pytest.raises(ConfigError, match="'antmaze'"):
        preset(SkillConfig, "smoke", "antmaze")
    with pytest.raises(ConfigError, match="'betta'"):
        from_dict(SkillConfig, {"betta": 0.1})
    with pytest.raises(ConfigError, match="'hidden'"):
        from_dict(BaselineConfig, {"sac": {"hidden": [1]}})
    with pytest.raises(ConfigError, match="expected a number"):
        from_dict(SkillConfig, {"beta": "big"})
    path = tmp_path / "c.yaml"
    path.write_text("preset: quick\nepochs: 3\nbogus: 1\n")
    with pytest.raises(ConfigError, match="'bogus'"):
        load_config(SkillConfig, path)


def test_preset_file_with_overrides(tmp_path):
    path = tmp_path / "c.json"
    path.write_text('{"preset": "smoke", "domain": "kitchen", "epochs": 1}')
    cfg = load_config(SkillConfig, path)
    assert cfg == dataclasses.replace(preset(SkillConfig, "smoke", "kitchen"), epochs=1.0)
    assert to_dict(cfg)["domain"] == "kitchen"


def test_wrong_type_in_file(tmp_path):
    path = tmp_path / "c.json"
    save_config(SACConfig(), path)
    with pytest.raises(ConfigError, match="holds a SACConfig"):
        load_config(SkillConfig, path)
    with pytest.raises(FileNotFoundError):
        load_config(SkillConfig, tmp_path / "missing.json")
