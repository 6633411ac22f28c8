"""The ``dcmrl`` console script.

Subcommands::

    dcmrl pretrain-skills --dataset ID --preset P --seed S --out DIR [--device auto|cpu|cuda] [--resume]
    dcmrl baseline spirl --env ID --task K --skills DIR --episodes N --seed S --out DIR [--preset P] [--resume]
    dcmrl baseline sac   --env ID --task K --episodes N --seed S --out DIR [--preset P] [--resume]
    dcmrl evaluate skills --skills DIR [--env ID] --episodes N --seed S --out DIR [--steps T]   (maze coverage / kitchen subtasks)
    dcmrl evaluate video --policy RUN|expert [--env ID] [--task K] --out FILE.gif|FILE.mp4 [--episodes N] [--fps F] [--max-frames M]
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
import dataclasses
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any, Optional, TypeVar

from dcmrl_agent.cli_parser import (  # noqa: F401  (build_parser is part of this module's API)
    MAX_THREADS,
    MAX_WORKERS,
    _domain_of,
    build_parser,
)
from dcmrl_envs.argtypes import (
    describe_os_error,
    one_line,
    quiet_notices,
)

_R = TypeVar("_R")


def _print_config(config: Any, preset: Optional[str]) -> int:
    """``--print-config``: the resolved configuration as JSON on stdout."""
    import json

    from dcmrl_agent.common.config import to_dict

    print(json.dumps({"type": type(config).__name__, "preset": preset, **to_dict(config)}, indent=2))
    return 0


# ------------------------------------------------------------------------------ pretrain-skills
def _pretrain(args: argparse.Namespace) -> int:
    from dcmrl_agent.common.config import SkillConfig, apply_overrides, load_config, skill_preset
    from dcmrl_agent.skills.pretrain import pretrain_skills

    domain = args.domain or _domain_of(args.dataset)
    config = load_config(SkillConfig, args.config) if args.config else skill_preset(args.preset, domain)
    if args.epochs is not None:
        config = dataclasses.replace(config, epochs=args.epochs)
    config = apply_overrides(config, args.set)
    if args.print_config:
        return _print_config(config, None if args.config else args.preset)
    result = pretrain_skills(
        config, args.dataset, args.out, seed=args.seed, device=args.device, resume=args.resume, progress_bar=not args.no_progress,
        tensorboard=args.tensorboard,
    )
    m = result.last_metrics
    print(
        f"pretrain-skills: {result.step}/{result.total_steps} steps in {result.out_dir}; "
        f"val action MSE {m.get('val_rec_mse', float('nan')):.4f}, val prior KL {m.get('val_prior_kl', float('nan')):.3f}"
    )
    return 0


# ------------------------------------------------------------------------------------ baselines
def _baseline_config(args: argparse.Namespace) -> Any:
    from dcmrl_agent.common.config import apply_overrides, baseline_preset
    from dcmrl_agent.common.envs import domain_of_env

    return apply_overrides(baseline_preset(args.preset, domain_of_env(args.env)), args.set)


def _baseline_spirl(args: argparse.Namespace) -> int:
    from dcmrl_agent.baselines.spirl import run_spirl

    if args.print_config:
        return _print_config(_baseline_config(args), args.preset)
    r = run_spirl(
        args.env, args.task, args.skills, args.out, episodes=args.episodes, preset=args.preset, overrides=args.set or (), seed=args.seed,
        device=args.device, resume=args.resume, checkpoint_every=args.checkpoint_every, tensorboard=args.tensorboard,
    )  # fmt: skip
    print(f"baseline spirl: {r.episodes} episodes, {r.env_steps} env steps, {r.successes} successes; wrote {r.csv_path}")
    return 0


def _baseline_sac(args: argparse.Namespace) -> int:
    from dcmrl_agent.baselines.sac import run_sac

    if args.print_config:
        return _print_config(_baseline_config(args), args.preset)
    r = run_sac(
        args.env, args.task, args.out, episodes=args.episodes, preset=args.preset, overrides=args.set or (), seed=args.seed,
        device=args.device, resume=args.resume, checkpoint_every=args.checkpoint_every, tensorboard=args.tensorboard,
    )  # fmt: skip
    if r.already_done:
        print(f"baseline sac: {args.out} already finished its {r.episodes} episodes")
    else:
        print(f"baseline sac: {r.episodes} episodes, {r.env_steps} env steps; wrote {r.csv_path}")
    return 0


# ---------------------------------------------------------------------- meta-train, simpl, adapt
def _meta_train(args: argparse.Namespace, simpl: bool) -> int:
    from dcmrl_agent.cli_options import training_options
    from dcmrl_agent.common.config import apply_overrides
    from dcmrl_agent.common.envs import domain_of_env
    from dcmrl_agent.meta.config import meta_preset, simpl_config, with_switches
    from dcmrl_agent.meta.train import auto_env_workers, meta_train

    config = meta_preset(args.preset, domain_of_env(args.env))
    if simpl:
        config = with_switches(simpl_config(config), epochs=args.epochs, critic_clips_skills=True if args.critic_clips_skills else None)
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
            goal_forcing=False if args.no_goal_forcing else None,
            contrastive_sampler=args.contrastive_sampler,
            critic_clips_skills=False if args.raw_critic_skills else None,
        )
    config = apply_overrides(config, args.set)
    if args.print_config:
        return _print_config(config, args.preset)
    result = meta_train(
        config, args.env, args.skills, args.out, **training_options(args), tensorboard=args.tensorboard,
        env_workers=args.env_workers or auto_env_workers(config.domain),
    )  # fmt: skip
    row = result.last_row or _last_progress_row(result.out_dir)  # a finished run resumed: nothing ran now
    already = "" if result.last_row else "already finished, "
    print(
        f"{'baseline simpl' if simpl else 'meta-train'} ({config.method}): {already}{result.epoch}/{result.total_epochs} epochs in "
        f"{result.out_dir}; last epoch training-task success {row.get('train_success', float('nan')):.2f}, "
        f"return {row.get('train_return', float('nan')):.2f}"
    )
    return 0


def _last_progress_row(out_dir: str) -> dict[str, float]:
    from dcmrl_agent.common.utils import read_csv

    path = os.path.join(out_dir, "progress.csv")
    rows = read_csv(path) if os.path.isfile(path) else []
    out: dict[str, float] = {}
    for key, value in (rows[-1] if rows else {}).items():
        try:
            out[key] = float(value)
        except (TypeError, ValueError):
            pass
    return out


def _adapt(args: argparse.Namespace) -> int:

    from dcmrl_agent.adapt import adapt, adapt_config_from
    from dcmrl_agent.baselines.cli import adapt_other
    from dcmrl_agent.cli_options import env_kwargs_arg
    from dcmrl_agent.common.checkpoint import load_config_json
    from dcmrl_agent.common.config import apply_overrides
    from dcmrl_agent.common.envs import domain_of_env

    record = load_config_json(args.meta)
    _note_unfinished(name="dcmrl adapt", meta=args.meta, record=record)
    status = adapt_other(args)  # PEARL and MTRL runs have their own meta-test
    if status is not None:
        return status
    preset = args.preset or record.get("preset") or "quick"
    config = apply_overrides(adapt_config_from(preset, domain_of_env(args.env), args.condition_episodes, args.episodes), args.set)
    if args.print_config:
        return _print_config(config, preset)
    result = adapt(
        config, args.meta, args.env, args.task, args.out, seed=args.seed, device=args.device,
        progress_bar=not args.no_progress, resume=args.resume, skills_dir=args.skills, tensorboard=args.tensorboard,
        env_kwargs=env_kwargs_arg(args.env_kwargs),
    )  # fmt: skip

    def rate(x: float) -> str:
        return "-" if x != x else f"{x:.2f}"  # no episodes of that kind: no rate

    print(
        f"adapt: task {args.task}, {result.episodes} episodes ({config.condition_episodes} conditioning); success "
        f"{rate(result.condition_success)} while conditioning, {rate(result.finetune_success)} while fine-tuning; "
        f"wrote {os.path.join(result.out_dir, 'episodes.csv')}"
    )
    return 0


def _note_unfinished(name: str, meta: str, record: dict[str, Any]) -> None:
    """A one-line note on stderr when the meta-training run in ``meta`` stopped before its last epoch."""
    from dcmrl_agent.pretrained import is_pretrained

    epochs = record.get("config", {}).get("epochs") if isinstance(record.get("config"), dict) else None
    if not isinstance(epochs, int) or is_pretrained(meta):
        return
    done = _last_progress_row(meta).get("epoch")
    if done is not None and done < epochs:
        print(
            f"{name}: note: the meta-training run in {meta!r} is unfinished (epoch {done:g} of {epochs}); adapting its last "
            "checkpoint (`--resume` it to finish first)",
            file=sys.stderr,
        )


# ------------------------------------------------------------------------------------- evaluate
def _evaluate_skills(args: argparse.Namespace) -> int:
    from dcmrl_agent.common.checkpoint import load_config_json
    from dcmrl_agent.skills.evaluate import evaluate_skills
    from dcmrl_agent.skills.model import STAGE as SKILL_STAGE

    record = load_config_json(args.skills)
    if record.get("stage") == SKILL_STAGE and record.get("config", {}).get("domain") == "kitchen":
        return _evaluate_kitchen_skills(args)
    result = _evaluate_with(evaluate_skills, "DCMRLMaze-train-v0", args)
    p, r = result.prior_skills, result.random
    print(
        f"evaluate skills: {args.episodes} episodes x {p.steps} steps; coverage of the free cells: "
        f"prior skills {p.coverage:.3f} (per episode {p.per_episode_mean:.3f}), "
        f"random actions {r.coverage:.3f} (per episode {r.per_episode_mean:.3f}); wrote {result.json_path}, {result.png_path}"
    )
    return 0


def _evaluate_with(evaluate: Callable[..., _R], default_env: str, args: argparse.Namespace) -> _R:
    """``evaluate`` (the maze's or the kitchen's skill evaluation) with the options of ``dcmrl evaluate skills``."""
    return evaluate(
        args.skills, args.env or default_env, args.out, episodes=args.episodes, seed=args.seed, steps=args.steps,
        latent_bound=args.latent_bound, device=args.device, overwrite=args.overwrite,
    )  # fmt: skip


def _evaluate_kitchen_skills(args: argparse.Namespace) -> int:
    from dcmrl_agent.skills.evaluate_kitchen import evaluate_kitchen_skills

    result = _evaluate_with(evaluate_kitchen_skills, "DCMRLKitchen-train-v0", args)
    p, r = result.prior_skills, result.random
    print(
        f"evaluate skills: {args.episodes} episodes x {p.steps} steps; subtasks completed per episode (any order): "
        f"prior skills {p.mean_completed:.2f} ({p.any_rate:.0%} with any), random actions {r.mean_completed:.2f} "
        f"({r.any_rate:.0%} with any); wrote {result.json_path}, {result.png_path}"
    )
    return 0


def _evaluate_video(args: argparse.Namespace) -> int:
    from dcmrl_agent.video import record_video, summary_line

    result = record_video(
        args.policy, args.env, args.task, args.out, seed=args.seed, episodes=args.episodes, fps=args.fps,
        max_frames=args.max_frames, deterministic=args.deterministic, overwrite=args.overwrite,
    )  # fmt: skip
    print(summary_line(result))
    return 0


def _pretrained_list() -> int:
    from dcmrl_agent.pretrained import list_pretrained

    models = list_pretrained()
    if not models:
        print("no pretrained models in this install")
        return 0
    for m in models:
        last = ", ".join(f"{k} {v}" for k, v in m.get("last_progress", {}).items())
        print(f"pretrained:{m['name']:<14} {m['description']} ({m.get('bytes', 0) / 1e6:.1f} MB){'; ' + last if last else ''}")
        print(f"    made by: {m.get('command', '?')}")
    return 0
#: what ``dcmrl`` prints when torch is missing (a ``pip install .`` without the ``agent`` extra)
TORCH_MISSING = (
    "dcmrl: error: torch is not installed ({err}); the dcmrl command needs the 'agent' extra: install the CPU "
    "build of torch first (pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu; an unpinned "
    'torch pulls a multi-GB CUDA build), then pip install "dcmrl[agent]"'
)


def _command_name(args: argparse.Namespace) -> str:
    return " ".join(str(x) for x in (args.command, getattr(args, "baseline", None), getattr(args, "evaluate", None)) if x)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of the ``dcmrl`` console script; returns the exit status."""
    quiet_notices()
    args = build_parser().parse_args(argv)
    name = f"dcmrl {_command_name(args)}"
    if hasattr(args, "print_config") and not args.print_config and args.out is None:
        print(f"{name}: error: the following arguments are required: --out (see {name} --help)", file=sys.stderr)
        return 2
    try:
        import torch
    except ImportError as err:
        print(TORCH_MISSING.format(err=err), file=sys.stderr)
        return 2
    if getattr(args, "threads", 0):
        torch.set_num_threads(args.threads)
    from dcmrl_agent.common.interrupt import interrupted, interrupts_as_exceptions

    with interrupts_as_exceptions():
        try:
            return _dispatch(args, name)
        except KeyboardInterrupt as err:  # Ctrl-C, and SIGTERM (Terminated): one line, 130 / 143
            out = getattr(args, "out", None)
            return interrupted(name, err, out if isinstance(out, str) and not out.startswith("pretrained:") else None)


def _baseline_pearl_mtrl(args: argparse.Namespace) -> int:
    from dcmrl_agent.baselines.cli import run_baseline

    return run_baseline(args)


#: the handler of every method's training command, keyed by the registry's ``MethodSpec.command``
#: (:mod:`dcmrl_agent.methods`; ``tests/agent/test_methods.py`` checks that each method's command has one)
TRAINING_COMMANDS: dict[tuple[str, ...], Callable[[argparse.Namespace], int]] = {
    ("meta-train",): lambda args: _meta_train(args, simpl=False),
    ("baseline", "simpl"): lambda args: _meta_train(args, simpl=True),
    ("baseline", "spirl"): _baseline_spirl,
    ("baseline", "sac"): _baseline_sac,
    ("baseline", "pearl"): _baseline_pearl_mtrl,
    ("baseline", "mtrl"): _baseline_pearl_mtrl,
}


def command_of(args: argparse.Namespace) -> tuple[str, ...]:
    """The parsed command as the registry names it: ``("meta-train",)``, ``("baseline", "sac")``..."""
    return ("baseline", args.baseline) if args.command == "baseline" else (args.command,)


def _dispatch(args: argparse.Namespace, name: str) -> int:
    """Run the parsed subcommand; bad input is one line and exit status 2."""
    from dcmrl_agent.common.checkpoint import CheckpointError
    from dcmrl_agent.common.config import ConfigError
    from dcmrl_agent.common.locks import FolderLockedError
    from dcmrl_agent.skills.data import DatasetError

    try:
        train = TRAINING_COMMANDS.get(command_of(args))
        if train is not None:
            return train(args)
        if args.command == "adapt":
            return _adapt(args)
        if args.command == "pretrain-skills":
            return _pretrain(args)
        if args.command == "pretrained":
            return _pretrained_list()
        if args.command == "evaluate" and args.evaluate == "skills":
            return _evaluate_skills(args)
        if args.command == "evaluate" and args.evaluate == "video":
            return _evaluate_video(args)
    except (FileExistsError, CheckpointError, ConfigError, DatasetError, FileNotFoundError, ValueError, FolderLockedError) as err:
        text = describe_os_error(err) if isinstance(err, OSError) else str(err)
        print(f"{name}: error: {one_line(text)}", file=sys.stderr)
        return 2
    except ImportError as err:
        print(f'{name}: error: a dependency is missing ({err}); pip install "dcmrl[agent]"', file=sys.stderr)
        return 2
    except OSError as err:  # a full or read-only disk, a path under a file, no permission...
        print(f"{name}: error: {describe_os_error(err)}", file=sys.stderr)
        return 2
    raise AssertionError("unreachable")


if __name__ == "__main__":
    raise SystemExit(main())
