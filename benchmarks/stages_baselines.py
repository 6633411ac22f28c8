"""The stage commands of the ``baseline-meta`` family (:data:`dcmrl_agent.methods.FAMILIES`): PEARL,
PEARL-ft, SAC from scratch with PEARL's learner, and MTRL (used by :mod:`benchmarks.stages`).

Their meta-training is ``dcmrl baseline NAME``; their trials run ``dcmrl adapt --meta RUN``, which
dispatches on the meta run to the baseline's own meta-test, with the registry entry's ``test_args``
choosing among the methods that share one meta-training.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from dcmrl_agent import methods as registry

RUN = "run"


def _env_kwargs(config: dict[str, Any]) -> list[str]:
    return ["--env-kwargs", json.dumps(config["env_kwargs"])] if config.get("env_kwargs") else []


def meta_argv(config: dict[str, Any], input_dirs: dict[str, str], common: list[str]) -> list[str]:
    """``dcmrl baseline pearl`` / ``baseline mtrl`` for a meta stage."""
    spec = registry.get(config["method"])
    argv = [*spec.command, "--env", config["env"], "--preset", config["preset"], *common]
    if spec.needs_skills:
        argv += ["--skills", config.get("skills") or str(Path(input_dirs["skills"]) / RUN)]
    return argv + _env_kwargs(config) + list(config["args"])


def trial_argv(config: dict[str, Any], input_dirs: dict[str, str], common: list[str]) -> list[str]:
    """``dcmrl adapt --meta RUN`` of a PEARL-family or MTRL trial, on the suite's episode budget (conditioning included)."""
    spec, episodes = registry.get(config["method"]), int(config["episodes"])
    argv = ["adapt", "--meta", str(Path(input_dirs["meta"]) / RUN), "--env", config["env"], "--task", str(config["task"]), *common]
    if spec.conditioned:  # pearl, pearl-ft: the conditioning episodes count in the budget
        condition = int(config["condition_episodes"])
        argv += ["--condition-episodes", str(condition), "--episodes", str(episodes - condition)]
    else:  # pearl-sac (SAC from scratch) and mtrl: every episode is a training episode
        argv += ["--episodes", str(episodes)]
    return argv + list(spec.test_args) + _env_kwargs(config)
