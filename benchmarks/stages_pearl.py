"""The stage commands of PEARL, PEARL-ft, SAC-from-scratch with PEARL's learner, and MTRL (used by :mod:`benchmarks.stages`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RUN = "run"


def pearl_mtrl_settings(kind: str, method: str, preset: str, domain: str) -> dict[str, Any]:
    """The resolved preset of a PEARL-family or MTRL stage (part of its key)."""
    from dcmrl_agent.common.config import to_dict

    if method == "mtrl":
        from dcmrl_agent.baselines.mtrl import finetune_config_from, mtrl_preset

        return (
            to_dict(mtrl_preset(preset, domain))
            if kind == "meta"
            else to_dict(finetune_config_from(preset, domain, mtrl_preset(preset, domain)))
        )
    if kind == "meta":
        from dcmrl_agent.baselines.pearl import pearl_preset

        return to_dict(pearl_preset(preset, domain))
    from dcmrl_agent.baselines.pearl_adapt import pearl_adapt_preset

    return to_dict(pearl_adapt_preset(preset, domain))


def _env_kwargs(config: dict[str, Any]) -> list[str]:
    return ["--env-kwargs", json.dumps(config["env_kwargs"])] if config.get("env_kwargs") else []


def meta_argv(config: dict[str, Any], input_dirs: dict[str, str], common: list[str]) -> list[str]:
    """``dcmrl baseline pearl`` / ``baseline mtrl`` for a meta stage."""
    argv = ["baseline", config["method"], "--env", config["env"], "--preset", config["preset"], *common]
    if config["method"] == "mtrl":
        argv += ["--skills", config.get("skills") or str(Path(input_dirs["skills"]) / RUN)]
    return argv + _env_kwargs(config) + list(config["args"])


def trial_argv(config: dict[str, Any], input_dirs: dict[str, str], common: list[str]) -> list[str]:
    """``dcmrl adapt --meta RUN`` of a PEARL-family or MTRL trial, on the suite's episode budget (conditioning included)."""
    method, episodes = config["method"], int(config["episodes"])
    argv = [
        "adapt",
        "--meta",
        str(Path(input_dirs["meta"]) / RUN),
        "--env",
        config["env"],
        "--task",
        str(config["task"]),
        *common,
    ]
    if method in ("pearl", "pearl-ft"):
        condition = int(config["condition_episodes"])
        argv += ["--condition-episodes", str(condition), "--episodes", str(episodes - condition)]
        argv += ["--no-fine-tune"] if method == "pearl" else []
    else:  # pearl-sac (SAC from scratch) and mtrl: every episode is a training episode
        argv += ["--episodes", str(episodes)] + (["--from-scratch"] if method == "pearl-sac" else [])
    return argv + _env_kwargs(config)
