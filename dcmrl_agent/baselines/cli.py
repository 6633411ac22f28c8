"""Registers PEARL's and MTRL's commands (:mod:`dcmrl_agent.baselines.pearl.cli`, :mod:`dcmrl_agent.baselines.mtrl.cli`) in :mod:`dcmrl_agent.cli`.

    dcmrl baseline pearl --env ID --preset P --seed S --out DIR [--resume] [--print-config] [--env-kwargs JSON]
    dcmrl baseline mtrl --env TRAIN_ID --skills DIR --preset P --seed S --out DIR [--resume] [--print-config]
    dcmrl adapt --meta PEARL_RUN --env ID --task K [--no-fine-tune | --from-scratch] ...
    dcmrl adapt --meta MTRL_RUN --env ID --task K --episodes N ...

``dcmrl adapt`` dispatches on the ``stage`` of the ``--meta`` run's ``config.json``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any, Optional

from dcmrl_agent.cli_options import add_set_option, print_config
from dcmrl_agent.common.config import ConfigError
from dcmrl_envs.argtypes import positive_int


def add_adapt_options(a: argparse.ArgumentParser) -> None:
    """The options of ``dcmrl adapt`` that only PEARL / MTRL runs read."""
    from dcmrl_agent.baselines.pearl.cli import add_pearl_adapt_options

    add_pearl_adapt_options(a)
    add_set_option(a)
    a.add_argument(
        "--env-kwargs",
        default=None,
        help='gym.make keyword arguments of the target env as JSON, e.g. \'{"goals": [[12, 7]]}\' (a goal of your own: '
        "task 0 of that family); DCMRL / SiMPL / PEARL runs (PEARL's default: the meta-training run's)",
    )


def add_baseline_parsers(bsub: Any, add_common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Register ``baseline pearl`` and ``baseline mtrl``."""
    from dcmrl_agent.baselines.mtrl.cli import add_mtrl_parser
    from dcmrl_agent.baselines.pearl.cli import add_pearl_parser

    p, m = add_pearl_parser(bsub), add_mtrl_parser(bsub)
    for q in (p, m):
        q.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
        more = "; more than a finished run's, with --resume, continues it" if q is p else ""
        q.add_argument("--epochs", type=positive_int, default=None, help=f"training epochs (default: the preset's{more})")
        q.add_argument(
            "--stop-after", type=positive_int, default=None, help="stop (with a checkpoint) after this many epochs in total"
        )
        add_set_option(q)
        add_common(q)


def run_baseline(args: argparse.Namespace) -> int:
    """``dcmrl baseline pearl`` / ``dcmrl baseline mtrl``."""
    if args.baseline == "pearl":
        from dcmrl_agent.baselines.pearl.cli import run_pearl

        return run_pearl(args)
    from dcmrl_agent.baselines.mtrl.cli import run_mtrl

    return run_mtrl(args)


def adapt_other(args: argparse.Namespace) -> Optional[int]:
    """``dcmrl adapt`` for a PEARL or MTRL ``--meta`` run (and ``--print-config`` for any); ``None`` = not handled here."""
    from dcmrl_agent.baselines.mtrl.cli import adapt_mtrl_command
    from dcmrl_agent.baselines.mtrl.config import STAGE as MTRL_STAGE
    from dcmrl_agent.baselines.pearl.cli import adapt_pearl_command
    from dcmrl_agent.baselines.pearl.config import STAGE as PEARL_STAGE
    from dcmrl_agent.common.checkpoint import load_config_json
    from dcmrl_agent.common.envs import domain_of_env

    record = load_config_json(args.meta)
    stage = record.get("stage")
    preset = args.preset or record.get("preset") or "quick"
    domain = domain_of_env(args.env)
    if stage not in (PEARL_STAGE, MTRL_STAGE) and (args.no_fine_tune or args.from_scratch):
        raise ConfigError("--no-fine-tune and --from-scratch apply to PEARL runs only")
    if stage == PEARL_STAGE:
        return adapt_pearl_command(args, preset, domain)
    if stage == MTRL_STAGE:
        if args.set:
            raise ConfigError("--set does not apply to MTRL's target-task stage (SPiRL's preset); pick --preset")
        return adapt_mtrl_command(args, preset, domain)
    if args.print_config:
        from dcmrl_agent.adapt import adapt_config_from
        from dcmrl_agent.common.config import apply_overrides

        return print_config(apply_overrides(adapt_config_from(preset, domain, args.condition_episodes, args.episodes), args.set))
    return None
