"""``dcmrl baseline pearl`` and ``dcmrl adapt --meta PEARL_RUN`` (registered by :mod:`dcmrl_agent.baselines.cli`).

    dcmrl baseline pearl --env ID --preset P --seed S --out DIR [--resume] [--print-config] [--env-kwargs JSON]
    dcmrl adapt --meta PEARL_RUN --env ID --task K [--no-fine-tune | --from-scratch] ...
"""

from __future__ import annotations

import argparse
import os
from typing import Any


def add_pearl_parser(bsub: Any) -> argparse.ArgumentParser:
    """Register ``baseline pearl`` (its own options; the caller adds the shared ones)."""
    p = bsub.add_parser("pearl", help="PEARL meta-training on primitive actions (no skills, no offline data)")
    p.add_argument("--env", required=True, help="meta-training task family, e.g. DCMRLMaze-train10-v0")
    p.add_argument("--env-kwargs", default=None, help='gym.make keyword arguments as JSON, e.g. \'{"reward_type": "dense"}\'')
    return p


def add_pearl_adapt_options(a: argparse.ArgumentParser) -> None:
    """The options of ``dcmrl adapt`` that only PEARL runs read."""
    a.add_argument("--no-fine-tune", action="store_true",
                   help="PEARL runs: act with the inferred context, no gradient update (PEARL, not PEARL-ft)")  # fmt: skip
    a.add_argument("--from-scratch", action="store_true",
                   help="PEARL runs: SAC with the same networks from random weights, no conditioning (the control)")  # fmt: skip


def run_pearl(args: argparse.Namespace) -> int:
    """``dcmrl baseline pearl``."""
    from dcmrl_agent.baselines.pearl.config import pearl_config_from
    from dcmrl_agent.baselines.pearl.train import meta_train_pearl
    from dcmrl_agent.cli_options import env_kwargs_arg, print_config, training_options
    from dcmrl_agent.common.config import apply_overrides
    from dcmrl_agent.common.envs import domain_of_env

    config = apply_overrides(pearl_config_from(args.preset, domain_of_env(args.env), args.epochs), args.set)
    if args.print_config:
        return print_config(config)
    r = meta_train_pearl(config, args.env, args.out, **training_options(args), env_kwargs=env_kwargs_arg(args.env_kwargs))
    row = r.last_row
    print(
        f"baseline pearl: {r.epoch}/{r.total_epochs} epochs in {r.out_dir}; last epoch training-task return "
        f"{row.get('posterior_return', float('nan')):.3g} (posterior mode), {row.get('prior_return', float('nan')):.3g} (prior mode)"
    )
    return 0


def adapt_pearl_command(args: argparse.Namespace, preset: str, domain: str) -> int:
    """``dcmrl adapt`` for a PEARL ``--meta`` run."""
    from dcmrl_agent.baselines.pearl.adapt import adapt_pearl
    from dcmrl_agent.baselines.pearl.config import pearl_adapt_config_from
    from dcmrl_agent.cli_options import env_kwargs_arg, print_config
    from dcmrl_agent.common.config import apply_overrides

    config = pearl_adapt_config_from(
        preset, domain, args.condition_episodes, args.episodes, fine_tune=not args.no_fine_tune, from_scratch=args.from_scratch
    )
    config = apply_overrides(config, args.set)
    if args.print_config:
        return print_config(config)
    r = adapt_pearl(
        config, args.meta, args.env, args.task, args.out, seed=args.seed, device=args.device,
        progress_bar=not args.no_progress, resume=args.resume, env_kwargs=env_kwargs_arg(args.env_kwargs),
    )  # fmt: skip
    print(
        f"adapt ({r.method}): task {args.task}, {r.episodes} episodes ({config.condition_episodes} conditioning); success "
        f"{r.condition_success:.2f} while conditioning, {r.after_success:.2f} after; wrote {os.path.join(r.out_dir, 'episodes.csv')}"
    )
    return 0
