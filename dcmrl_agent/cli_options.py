"""Options and helpers that every training command of ``dcmrl`` shares (meta-train, ``baseline pearl``,
``baseline mtrl``, adapt): ``--env-kwargs`` parsing, ``--set``, the keyword arguments of an epoch-wise
trainer, ``--print-config``."""

from __future__ import annotations

import argparse
import json
from typing import Any, Optional

from dcmrl_agent.common.config import ConfigError, to_dict

#: env keywords the env id owns: ``family`` would run another family than the id (and config.json) names; custom
#: ``goals`` / ``tasks`` stay allowed (a goal of your own), recorded in config.json's ``env_kwargs``
ENV_OWNED_KWARGS = ("family",)


def env_kwargs_arg(text: Optional[str]) -> Optional[dict[str, Any]]:
    """``--env-kwargs`` parsed: a JSON object of ``gym.make`` keywords, none of :data:`ENV_OWNED_KWARGS`.

    Raises:
        ConfigError: not a JSON object, or ``family`` (it would run another family than the env id says).
    """
    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"--env-kwargs must be a JSON object, got {text!r}: {err}") from err
    if not isinstance(value, dict):
        raise ConfigError(f"--env-kwargs must be a JSON object, got {text!r}")
    owned = sorted(set(value) & set(ENV_OWNED_KWARGS))
    if owned:
        raise ConfigError(
            f"--env-kwargs may not set {', '.join(owned)}: the --env id chooses the tasks (and config.json records it); "
            "pass the env id of those tasks instead, e.g. --env DCMRLMaze-target-v0"
        )
    return value


def training_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments every epoch-wise training command passes on from the shared options (meta-train,
    ``baseline pearl``, ``baseline mtrl``): seed, device, resume, ``--stop-after``, the bar, the preset."""
    return {
        "seed": args.seed, "device": args.device, "resume": args.resume, "max_epochs": args.stop_after,
        "progress_bar": not args.no_progress, "preset": args.preset,
    }  # fmt: skip


def print_config(config: Any) -> int:
    """``--print-config``: the config as JSON on stdout."""
    print(json.dumps(to_dict(config), indent=2))
    return 0


def add_set_option(q: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable): any field of the command's config, typed and range-checked by its class."""
    q.add_argument(
        "--set", action="append", default=None, metavar="KEY=VALUE",
        help="override one config field (repeatable; VALUE is JSON; an unknown KEY lists the valid ones; --print-config shows them)",
    )  # fmt: skip
