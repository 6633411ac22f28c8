"""``dcmrl baseline mtrl`` and ``dcmrl adapt --meta MTRL_RUN`` (registered by :mod:`dcmrl_agent.baselines.cli`).

    dcmrl baseline mtrl --env TRAIN_ID --skills DIR --preset P --seed S --out DIR [--resume] [--print-config]
    dcmrl adapt --meta MTRL_RUN --env ID --task K --episodes N ...
"""

from __future__ import annotations

import argparse
from typing import Any


def add_mtrl_parser(bsub: Any) -> argparse.ArgumentParser:
    """Register ``baseline mtrl`` (its own options; the caller adds the shared ones)."""
    m = bsub.add_parser("mtrl", help="MTRL: per-task skill policies distilled into one shared policy (Distral) over the pre-trained skills")
    m.add_argument("--env", required=True, help="meta-training task family, e.g. DCMRLMaze-train10-v0")
    m.add_argument("--skills", required=True, help="a pretrain-skills run directory of the same domain (or pretrained:NAME)")
    return m


def run_mtrl(args: argparse.Namespace) -> int:
    """``dcmrl baseline mtrl``."""
    from dcmrl_agent.baselines.mtrl.config import mtrl_config_from
    from dcmrl_agent.baselines.mtrl.train import train_mtrl
    from dcmrl_agent.cli_options import print_config, training_options
    from dcmrl_agent.common.config import apply_overrides
    from dcmrl_agent.common.envs import domain_of_env

    config = apply_overrides(mtrl_config_from(args.preset, domain_of_env(args.env), args.epochs), args.set)
    if args.print_config:
        return print_config(config)
    r = train_mtrl(config, args.env, args.skills, args.out, **training_options(args))
    row = r.last_row
    print(
        f"baseline mtrl: {r.epoch}/{r.total_epochs} epochs in {r.out_dir}; task-policy success {row.get('task_success', float('nan')):.2f}, "
        f"distilled-policy success {row.get('shared_success', float('nan')):.2f} (last evaluation)"
    )
    return 0


def adapt_mtrl_command(args: argparse.Namespace, preset: str, domain: str) -> int:
    """``dcmrl adapt`` for an MTRL ``--meta`` run: SPiRL starting from the shared policy."""
    from dcmrl_agent.baselines.mtrl.adapt import finetune_mtrl
    from dcmrl_agent.baselines.mtrl.config import finetune_config_from
    from dcmrl_agent.cli_options import print_config
    from dcmrl_agent.common.config import ConfigError

    if args.no_fine_tune or args.from_scratch or args.env_kwargs:
        raise ConfigError("--no-fine-tune, --from-scratch and --env-kwargs apply to PEARL runs only")
    if args.condition_episodes:
        raise ConfigError("MTRL has no conditioning episodes; leave --condition-episodes out (or 0)")
    config = finetune_config_from(preset, domain)
    if args.print_config:
        return print_config(config)
    r = finetune_mtrl(
        args.meta, args.env, args.task, args.out, episodes=args.episodes, preset=preset, seed=args.seed,
        device=args.device, resume=args.resume,
    )  # fmt: skip
    print(f"adapt (mtrl): {r.episodes} episodes, {r.env_steps} env steps, {r.successes} successes; wrote {r.csv_path}")
    return 0
