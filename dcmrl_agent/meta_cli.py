"""The ``dcmrl meta-train``, ``dcmrl adapt`` and ``dcmrl baseline simpl`` subcommands.

Kept apart from :mod:`dcmrl_agent.cli` (which only registers them) and free of heavy imports, so
that ``dcmrl --help`` stays fast; the work is done by :mod:`dcmrl_agent.meta_train` and
:mod:`dcmrl_agent.adapt`.

::

    dcmrl meta-train --env DCMRLMaze-train10-v0 --skills DIR --preset P --seed S --out DIR [--resume]
                     [--device auto] [--epochs N] [--no-contrastive] [--no-gqvae] [--quantizer gq|vq]
                     [--context-codes K] [--skill-codes K]
    dcmrl baseline simpl --env ID --skills DIR --preset P --seed S --out DIR [--resume] [--epochs N]
    dcmrl adapt --meta DIR --env DCMRLMaze-target-v0 --task K --condition-episodes 20 --episodes N
                --seed S --out DIR [--preset P] [--resume]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any


def _meta_args(p: argparse.ArgumentParser, add_common: Callable[[argparse.ArgumentParser], None], switches: bool) -> None:
    p.add_argument("--env", required=True, help="meta-training task family, e.g. DCMRLMaze-train10-v0")
    p.add_argument("--skills", required=True, help="a pretrain-skills run directory of the same domain")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
    p.add_argument("--epochs", type=int, default=None, help="meta-training epochs (default: the preset's)")
    p.add_argument("--stop-after", type=int, default=None, help="stop (with a checkpoint) after this many epochs in total")
    if switches:
        p.add_argument("--no-contrastive", action="store_true", help="no contrastive task-context loss")
        p.add_argument("--no-gqvae", action="store_true", help="no GQ-VAE on contexts and skills")
        p.add_argument("--quantizer", choices=("gq", "vq"), default=None, help="Gaussian codes (gq, default) or plain vector codes (vq)")
        p.add_argument("--context-codes", type=int, default=None, help="context codebook size (default 16; 0 = no GQ-VAE on the task context)")
        p.add_argument("--skill-codes", type=int, default=None, help="skill codebook size (default 16; 0 = no GQ-VAE on the skill)")
        p.add_argument(
            "--execute-codes", action="store_true",
            help="the critic, actor and collector use the matched codes (default: the encoders' own Gaussians, clustered by the GQ-VAEs)",
        )  # fmt: skip
    add_common(p)


def add_subcommands(sub: Any, baseline_sub: Any, add_common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Register ``meta-train``, ``adapt`` (on ``sub``) and ``simpl`` (on the ``baseline`` subparsers)."""
    m = sub.add_parser("meta-train", help="DCMRL meta-training on a family of tasks (switches give the ablations and SiMPL)")
    _meta_args(m, add_common, switches=True)
    s = baseline_sub.add_parser("simpl", help="SiMPL meta-training: DCMRL's code path with contrastive contexts and GQ-VAEs off")
    _meta_args(s, add_common, switches=False)
    a = sub.add_parser("adapt", help="meta-testing: condition a meta-trained policy on a target task, then fine-tune it")
    a.add_argument("--meta", required=True, help="a meta-train (or baseline simpl) run directory")
    a.add_argument("--env", required=True, help="target env id, e.g. DCMRLMaze-target-v0")
    a.add_argument("--task", type=int, required=True, help="task index within the env's family")
    a.add_argument("--condition-episodes", type=int, default=None, help="conditioning episodes (default: the preset's, 20)")
    a.add_argument("--episodes", type=int, default=None, help="fine-tuning episodes after conditioning (default: the preset's)")
    a.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
    add_common(a)
    a.set_defaults(preset=None)
    for action in a._actions:
        if action.dest == "preset":
            action.help = "smoke, quick or paper (default: the meta-training run's preset)"


def handles(args: argparse.Namespace) -> bool:
    """Whether ``args`` is one of this module's subcommands."""
    return args.command in ("meta-train", "adapt") or (args.command == "baseline" and getattr(args, "baseline", None) == "simpl")


def run(args: argparse.Namespace) -> int:
    """Run the parsed subcommand; errors propagate to :func:`dcmrl_agent.cli.main`, which reports them."""
    if args.command == "adapt":
        return _adapt(args)
    return _meta_train(args, simpl=args.command == "baseline")


def _meta_train(args: argparse.Namespace, simpl: bool) -> int:
    from dcmrl_agent.meta_train import domain_of_env, meta_preset, meta_train, with_switches

    config = meta_preset(args.preset, domain_of_env(args.env))
    if simpl:
        config = with_switches(config, contrastive=False, gqvae=False, epochs=args.epochs)
    else:
        config = with_switches(
            config,
            contrastive=False if args.no_contrastive else None,
            gqvae=False if args.no_gqvae else None,
            quantizer=args.quantizer,
            context_codes=args.context_codes,
            skill_codes=args.skill_codes,
            epochs=args.epochs,
            execute_codes=True if args.execute_codes else None,
        )
    result = meta_train(
        config, args.env, args.skills, args.out, seed=args.seed, device=args.device, resume=args.resume,
        max_epochs=args.stop_after, progress_bar=not args.no_progress, preset=args.preset,
    )  # fmt: skip
    row = result.last_row
    print(
        f"{'baseline simpl' if simpl else 'meta-train'} ({config.method}): {result.epoch}/{result.total_epochs} epochs in "
        f"{result.out_dir}; last epoch training-task success {row.get('train_success', float('nan')):.2f}, "
        f"return {row.get('train_return', float('nan')):.2f}"
    )
    return 0


def _adapt(args: argparse.Namespace) -> int:
    import os

    from dcmrl_agent.adapt import adapt, adapt_config_from
    from dcmrl_agent.checkpoint import load_config_json
    from dcmrl_agent.meta_train import domain_of_env

    preset = args.preset or load_config_json(args.meta).get("preset") or "quick"
    config = adapt_config_from(preset, domain_of_env(args.env), args.condition_episodes, args.episodes)
    result = adapt(
        config, args.meta, args.env, args.task, args.out, seed=args.seed, device=args.device,
        progress_bar=not args.no_progress, resume=args.resume,
    )  # fmt: skip
    print(
        f"adapt: task {args.task}, {result.episodes} episodes ({config.condition_episodes} conditioning); success "
        f"{result.condition_success:.2f} while conditioning, {result.finetune_success:.2f} while fine-tuning; "
        f"wrote {os.path.join(result.out_dir, 'episodes.csv')}"
    )
    return 0
