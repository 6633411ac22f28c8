"""The ``dcmrl`` console script.

Subcommands::

    dcmrl pretrain-skills --dataset ID --preset P --seed S --out DIR [--device auto|cpu|cuda] [--resume]
    dcmrl baseline spirl --env ID --task K --skills DIR --episodes N --seed S --out DIR [--preset P] [--resume]
    dcmrl baseline sac   --env ID --task K --episodes N --seed S --out DIR [--preset P] [--resume]
    dcmrl evaluate skills --skills DIR [--env ID] --episodes N --seed S --out DIR [--steps T]   (maze coverage / kitchen subtasks)
    dcmrl meta-train --env ID --skills DIR --preset P --seed S --out DIR [--resume] [switches]
    dcmrl baseline simpl --env ID --skills DIR --preset P --seed S --out DIR [--resume]
    dcmrl adapt --meta DIR --env ID --task K --condition-episodes 20 --episodes N --seed S --out DIR [--resume]
    dcmrl baseline pearl --env ID --preset P --seed S --out DIR [--resume] [--print-config] [--env-kwargs JSON]
    dcmrl baseline mtrl --env TRAIN_ID --skills DIR --preset P --seed S --out DIR [--resume] [--print-config]
    dcmrl adapt --meta PEARL_RUN ... [--no-fine-tune | --from-scratch]   (PEARL / PEARL-ft / SAC from scratch)
    dcmrl adapt --meta MTRL_RUN --env ID --task K --episodes N ...       (MTRL: SPiRL from the distilled policy)

Every subcommand writes ``config.json`` under ``--out`` and refuses to touch an existing run
unless ``--resume`` is given.
Baselines write ``episodes.csv`` (``episode, env_steps, return,
success``, and ``subtasks`` in the kitchen: one row per training episode).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any, Optional


def _domain_of(name: str) -> str:
    return "kitchen" if "kitchen" in name.lower() else "maze"


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="quick", help="smoke (seconds), quick (CPU minutes) or paper (default: quick)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda (default auto)")
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0 = torch's default)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _meta_args(p: argparse.ArgumentParser, switches: bool) -> None:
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
    _add_common(p)


def _add_meta_subcommands(sub: Any, baseline_sub: Any) -> None:
    """Register ``meta-train``, ``adapt`` (on ``sub``) and ``simpl`` (on the ``baseline`` subparsers)."""
    m = sub.add_parser("meta-train", help="DCMRL meta-training on a family of tasks (switches give the ablations and SiMPL)")
    _meta_args(m, switches=True)
    s = baseline_sub.add_parser("simpl", help="SiMPL meta-training: DCMRL's code path with contrastive contexts and GQ-VAEs off")
    _meta_args(s, switches=False)
    a = sub.add_parser("adapt", help="meta-testing: condition a meta-trained policy on a target task, then fine-tune it")
    a.add_argument("--meta", required=True, help="a meta-train (or baseline simpl) run directory")
    a.add_argument("--env", required=True, help="target env id, e.g. DCMRLMaze-target-v0")
    a.add_argument("--task", type=int, required=True, help="task index within the env's family")
    a.add_argument("--condition-episodes", type=int, default=None, help="conditioning episodes (default: the preset's, 20)")
    a.add_argument("--episodes", type=int, default=None, help="fine-tuning episodes after conditioning (default: the preset's)")
    a.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
    from dcmrl_agent.baselines.pearl_cli import add_adapt_options

    add_adapt_options(a)
    _add_common(a)
    a.set_defaults(preset=None)
    for action in a._actions:
        if action.dest == "preset":
            action.help = "smoke, quick or paper (default: the meta-training run's preset)"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dcmrl`` (exposed for documentation and tests)."""
    parser = argparse.ArgumentParser(prog="dcmrl", description="DCMRL agents: skill pre-training, DCMRL meta-training and adaptation, and the baselines (SAC, SPiRL, SiMPL).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("pretrain-skills", help="pre-train skills (encoder, closed-loop policy, prior) on a Minari dataset")
    p.add_argument("--dataset", required=True, help="Minari dataset id, e.g. dcmrl/maze-planner-v0")
    p.add_argument("--domain", choices=("maze", "kitchen"), default=None, help="default: guessed from the dataset id")
    p.add_argument("--config", default=None, help="JSON/YAML SkillConfig file; overrides --preset")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    _add_common(p)

    b = sub.add_parser("baseline", help="run a baseline on one task")
    bsub = b.add_subparsers(dest="baseline", required=True)
    s = bsub.add_parser("spirl", help="SPiRL: KL-SAC from scratch on the high level, regularised to the pre-trained skill prior")
    s.add_argument("--skills", required=True, help="a pretrain-skills run directory")
    a = bsub.add_parser("sac", help="SB3 SAC on raw actions with the same episode budget")
    for q in (s, a):
        q.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
        q.add_argument("--checkpoint-every", type=int, default=10, help="episodes between resumable checkpoints (default 10)")
        q.add_argument("--env", required=True, help="env id, e.g. DCMRLMaze-target-v0")
        q.add_argument("--task", type=int, required=True, help="task index within the env's family")
        q.add_argument("--episodes", type=int, default=None, help="training episodes (default: the preset's)")
        _add_common(q)
    _add_meta_subcommands(sub, bsub)
    from dcmrl_agent.baselines.pearl_cli import add_baseline_parsers

    add_baseline_parsers(bsub, _add_common)

    e = sub.add_parser("evaluate", help="evaluate pre-trained skills")
    esub = e.add_subparsers(dest="evaluate", required=True)
    k = esub.add_parser(
        "skills",
        help="skills sampled from the learned prior vs uniform random actions: maze coverage, kitchen subtasks (PNG + JSON)",
        description="Roll out N episodes driven by skills z ~ p(z|s) through the skill env and N episodes of uniform "
        "random actions from the same starts (a fixed number of low-level steps each). Maze skills: goal termination "
        "off; write coverage.json (visited-cell coverage of the free cells, overall and per episode) and coverage.png "
        "(trajectories and visit maps side by side). Kitchen skills: write subtasks.json (per subtask, the fraction of "
        "episodes that completed it in any order; subtasks per episode) and subtasks.png (bars of both sets). "
        "Everything goes under --out.",
    )
    k.add_argument("--skills", required=True, help="a pretrain-skills run directory (maze or kitchen domain)")
    k.add_argument(
        "--env", default=None,
        help="env id of the skills' domain (default DCMRLMaze-train-v0 for maze skills, DCMRLKitchen-train-v0 for kitchen skills)",
    )  # fmt: skip
    k.add_argument("--episodes", type=int, default=20, help="episodes per set (default 20)")
    k.add_argument("--steps", type=int, default=0, help="low-level steps per episode (0 = the env's time limit: maze 2000, kitchen 280)")
    k.add_argument("--latent-bound", type=float, default=4.0, help="clip of the skill latent in the skill env (default 4)")
    k.add_argument("--seed", type=int, default=0, help="seed of the starts, latents and random actions (default 0)")
    k.add_argument("--out", required=True, help="output directory (coverage.json + coverage.png, or subtasks.json + subtasks.png)")
    k.add_argument("--overwrite", action="store_true", help="replace existing results in --out")
    k.add_argument("--device", default="cpu", help="cpu, cuda or auto (default cpu: one observation at a time)")
    k.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0 = torch's default)")
    return parser


# ------------------------------------------------------------------------------ pretrain-skills
def _pretrain(args: argparse.Namespace) -> int:
    from dcmrl_agent.common.config import SkillConfig, load_config, skill_preset
    from dcmrl_agent.skills.pretrain import pretrain_skills

    domain = args.domain or _domain_of(args.dataset)
    config = load_config(SkillConfig, args.config) if args.config else skill_preset(args.preset, domain)
    result = pretrain_skills(
        config, args.dataset, args.out, seed=args.seed, device=args.device, resume=args.resume, progress_bar=not args.no_progress
    )
    m = result.last_metrics
    print(
        f"pretrain-skills: {result.step}/{result.total_steps} steps in {result.out_dir}; "
        f"val action MSE {m.get('val_rec_mse', float('nan')):.4f}, val prior KL {m.get('val_prior_kl', float('nan')):.3f}"
    )
    return 0


# ------------------------------------------------------------------------------------ baselines
def _baseline_spirl(args: argparse.Namespace) -> int:
    from dcmrl_agent.baselines.spirl import run_spirl

    r = run_spirl(
        args.env, args.task, args.skills, args.out, episodes=args.episodes, preset=args.preset, seed=args.seed,
        device=args.device, resume=args.resume, checkpoint_every=args.checkpoint_every,
    )  # fmt: skip
    print(f"baseline spirl: {r.episodes} episodes, {r.env_steps} env steps, {r.successes} successes; wrote {r.csv_path}")
    return 0


def _baseline_sac(args: argparse.Namespace) -> int:
    from dcmrl_agent.baselines.sac import run_sac

    r = run_sac(
        args.env, args.task, args.out, episodes=args.episodes, preset=args.preset, seed=args.seed,
        device=args.device, resume=args.resume, checkpoint_every=args.checkpoint_every,
    )  # fmt: skip
    if r.already_done:
        print(f"baseline sac: {args.out} already finished its {r.episodes} episodes")
    else:
        print(f"baseline sac: {r.episodes} episodes, {r.env_steps} env steps; wrote {r.csv_path}")
    return 0


# ---------------------------------------------------------------------- meta-train, simpl, adapt
def _meta_train(args: argparse.Namespace, simpl: bool) -> int:
    from dcmrl_agent.common.envs import domain_of_env
    from dcmrl_agent.meta.config import meta_preset, with_switches
    from dcmrl_agent.meta.train import meta_train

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

    from dcmrl_agent.adapt import adapt, adapt_config_from
    from dcmrl_agent.baselines.pearl_cli import adapt_other
    from dcmrl_agent.common.checkpoint import load_config_json
    from dcmrl_agent.common.envs import domain_of_env

    status = adapt_other(args)  # PEARL and MTRL runs have their own meta-test
    if status is not None:
        return status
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


# ------------------------------------------------------------------------------------- evaluate
def _evaluate_skills(args: argparse.Namespace) -> int:
    from dcmrl_agent.common.checkpoint import load_config_json
    from dcmrl_agent.skills.evaluate import evaluate_skills
    from dcmrl_agent.skills.model import STAGE as SKILL_STAGE

    record = load_config_json(args.skills)
    if record.get("stage") == SKILL_STAGE and record.get("config", {}).get("domain") == "kitchen":
        return _evaluate_kitchen_skills(args)
    result = evaluate_skills(
        args.skills, args.env or "DCMRLMaze-train-v0", args.out, episodes=args.episodes, seed=args.seed, steps=args.steps,
        latent_bound=args.latent_bound, device=args.device, overwrite=args.overwrite,
    )  # fmt: skip
    p, r = result.prior_skills, result.random
    print(
        f"evaluate skills: {args.episodes} episodes x {p.steps} steps; coverage of the free cells: "
        f"prior skills {p.coverage:.3f} (per episode {p.per_episode_mean:.3f}), "
        f"random actions {r.coverage:.3f} (per episode {r.per_episode_mean:.3f}); wrote {result.json_path}, {result.png_path}"
    )
    return 0


def _evaluate_kitchen_skills(args: argparse.Namespace) -> int:
    from dcmrl_agent.skills.evaluate_kitchen import evaluate_kitchen_skills

    result = evaluate_kitchen_skills(
        args.skills, args.env or "DCMRLKitchen-train-v0", args.out, episodes=args.episodes, seed=args.seed,
        steps=args.steps, latent_bound=args.latent_bound, device=args.device, overwrite=args.overwrite,
    )  # fmt: skip
    p, r = result.prior_skills, result.random
    print(
        f"evaluate skills: {args.episodes} episodes x {p.steps} steps; subtasks completed per episode (any order): "
        f"prior skills {p.mean_completed:.2f} ({p.any_rate:.0%} with any), random actions {r.mean_completed:.2f} "
        f"({r.any_rate:.0%} with any); wrote {result.json_path}, {result.png_path}"
    )
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of the ``dcmrl`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    if getattr(args, "threads", 0):
        import torch

        torch.set_num_threads(args.threads)
    from dcmrl_agent.common.checkpoint import CheckpointError
    from dcmrl_agent.common.config import ConfigError
    from dcmrl_agent.skills.data import DatasetError

    try:
        if args.command == "meta-train" or (args.command == "baseline" and args.baseline == "simpl"):
            return _meta_train(args, simpl=args.command == "baseline")
        if args.command == "adapt":
            return _adapt(args)
        if args.command == "pretrain-skills":
            return _pretrain(args)
        if args.command == "baseline" and args.baseline == "spirl":
            return _baseline_spirl(args)
        if args.command == "baseline" and args.baseline == "sac":
            return _baseline_sac(args)
        if args.command == "baseline" and args.baseline in ("pearl", "mtrl"):
            from dcmrl_agent.baselines.pearl_cli import run_baseline

            return run_baseline(args)
        if args.command == "evaluate" and args.evaluate == "skills":
            return _evaluate_skills(args)
    except (FileExistsError, CheckpointError, ConfigError, DatasetError, FileNotFoundError, ValueError) as err:
        print(f"dcmrl {args.command}: error: {err}", file=sys.stderr)
        return 2
    raise AssertionError("unreachable")


if __name__ == "__main__":
    raise SystemExit(main())
