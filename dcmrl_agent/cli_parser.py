"""The ``dcmrl`` command line's parser: every subcommand, its flags, help text and examples.

Built without importing torch (``dcmrl --help`` and argument errors stay fast and work without
the agent's extras); the handlers that run each subcommand are in :mod:`dcmrl_agent.cli`.
"""

from __future__ import annotations

import argparse
from typing import Any

from dcmrl_envs.argtypes import (
    OneLineParser,
    device,
    int_in,
    non_negative_int,
    positive_float,
    positive_int,
    seed,
)

#: the most torch threads and env worker processes a command takes (beyond that a typo, not a machine)
MAX_THREADS = 1024
MAX_WORKERS = 256


def _env_ids_text() -> str:
    """The env ids and their task ids, for the ``--help`` epilogs (no env is built)."""
    import dcmrl_envs

    try:
        counts = {b.train_env_id: len(b.train_tasks) for b in map(dcmrl_envs.benchmark, dcmrl_envs.list_benchmarks())}
        for b in map(dcmrl_envs.benchmark, dcmrl_envs.list_benchmarks()):
            counts.update({split.env_id: len(split.tasks) for split in b.test_splits.values()})
    except Exception:  # noqa: BLE001 - help text only: the ids without their task counts
        counts = {}
    ids = [*dcmrl_envs.MAZE_IDS, *dcmrl_envs.KITCHEN_IDS]
    return "env ids:\n  " + "\n  ".join(f"{i} (tasks 0..{counts[i] - 1})" if i in counts else i for i in ids)


PRESETS_TEXT = "presets: smoke (seconds, for tests), quick (CPU-sized, minutes to an hour), paper (the paper's settings)"


def _help(sub: Any, name: str, help: str, description: str, examples: str, ids: bool = True) -> argparse.ArgumentParser:
    """A subcommand whose ``--help`` has a description, examples, the presets and (``ids``) the env and task ids."""
    epilog = "examples:\n" + examples.rstrip() + "\n\n" + PRESETS_TEXT + ("\n\n" + _env_ids_text() if ids else "")
    return sub.add_parser(name, help=help, description=description, epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)


def _domain_of(name: str) -> str:
    return "kitchen" if "kitchen" in name.lower() else "maze"


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="quick", help="smoke (seconds), quick (CPU minutes) or paper (default: quick)")
    p.add_argument("--seed", type=seed, default=0, help="seed of every random choice (default 0)")
    p.add_argument("--out", default=None, help="run directory (required unless --print-config)")
    p.add_argument("--print-config", action="store_true", help="print the resolved configuration as JSON and exit")
    p.add_argument("--device", type=device, default="auto", help="auto (CUDA when present), cpu, cuda or cuda:N (default auto)")
    p.add_argument("--threads", type=int_in(0, MAX_THREADS), default=0, help=f"torch intra-op threads, 0..{MAX_THREADS} (0 = torch's default)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--tensorboard", default=None, metavar="DIR", help="also write the progress.csv / episodes.csv scalars as TensorBoard events to DIR")


def _meta_args(p: argparse.ArgumentParser, switches: bool) -> None:
    p.add_argument("--env", required=True, help="meta-training task family, e.g. DCMRLMaze-train10-v0")
    p.add_argument("--skills", required=True, help="a pretrain-skills run directory of the same domain")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
    p.add_argument("--epochs", type=positive_int, default=None, help="meta-training epochs (default: the preset's; more than a finished run's, with --resume, continues it)")
    p.add_argument("--stop-after", type=positive_int, default=None, help="stop (with a checkpoint) after this many epochs in total")
    p.add_argument(
        "--set", action="append", default=None, metavar="KEY=VALUE",
        help="override one MetaConfig field after the preset and the switches, value as JSON (repeatable), "
        "e.g. --set posterior_transitions=1024 --set updates_per_epoch=200; --print-config lists the fields",
    )  # fmt: skip
    p.add_argument(
        "--env-workers", type=int_in(1, MAX_WORKERS), default=None,
        help="step the envs in this many worker processes (same episodes; worth it for the kitchen's physics, not the maze; "
        "default: 2 for the kitchen when --threads allows 2 or more, else 1)",
    )  # fmt: skip
    if switches:
        p.add_argument("--no-contrastive", action="store_true", help="no contrastive task-context loss")
        p.add_argument("--no-gqvae", action="store_true", help="no GQ-VAE on contexts and skills")
        p.add_argument("--quantizer", choices=("gq", "vq"), default=None, help="Gaussian codes (gq, default) or plain vector codes (vq)")
        p.add_argument("--context-codes", type=non_negative_int, default=None, help="context codebook size (default 16; 0 = no GQ-VAE on the task context)")
        p.add_argument("--skill-codes", type=non_negative_int, default=None, help="skill codebook size (default 16; 0 = no GQ-VAE on the skill)")
        p.add_argument(
            "--execute-codes", action="store_true",
            help="the critic, actor and collector use the matched codes (default: the encoders' own Gaussians, clustered by the GQ-VAEs)",
        )  # fmt: skip
        p.add_argument(
            "--no-goal-forcing", action="store_true",
            help="no goal-transition forcing (the DCMRL code puts one stored goal-reaching transition in every task's batch)",
        )  # fmt: skip
        p.add_argument(
            "--contrastive-sampler", choices=("code", "two-stage"), default=None,
            help="how triplet sets are drawn: code (the public DCMRL code, default) or two-stage (the paper's reading)",
        )  # fmt: skip
        p.add_argument(
            "--raw-critic-skills", action="store_true",
            help="the critic values the raw skill sample, as the public code (default: the executed, clipped skill; raw diverged in DCMRL runs)",
        )  # fmt: skip
    else:
        p.add_argument(
            "--critic-clips-skills", action="store_true",
            help="the critic values the executed, clipped skill, as DCMRL's default (default: the raw sample, as SiMPL's code)",
        )  # fmt: skip
    _add_common(p)


def _add_meta_subcommands(sub: Any, baseline_sub: Any) -> None:
    """Register ``meta-train``, ``adapt`` (on ``sub``) and ``simpl`` (on the ``baseline`` subparsers)."""
    m = _help(
        sub, "meta-train", "DCMRL meta-training on a family of tasks (switches give the ablations and SiMPL)",
        "Meta-train DCMRL on the tasks of a training family with frozen pre-trained skills: a set-transformer task "
        "encoder, a residual skill policy on the skill prior, twin Q-functions, the triplet loss on task contexts, "
        "GQ-VAEs and goal-transition forcing, as the public DCMRL code (docs/fidelity.md). Writes config.json, "
        "progress.csv (one row per epoch) and checkpoint.pt under --out; --resume continues exactly.",
        "  dcmrl meta-train --env DCMRLMaze-train-v0 --skills runs/skills --preset quick --seed 0 --out runs/dcmrl\n"
        "  dcmrl meta-train --env DCMRLMaze-train-v0 --skills pretrained:maze-skills --preset smoke --out /tmp/m\n"
        "  dcmrl meta-train ... --no-contrastive --no-gqvae      # ablations\n"
        "  dcmrl meta-train --env DCMRLKitchen-train-v0 --skills runs/kskills --print-config",
    )  # fmt: skip
    _meta_args(m, switches=True)
    s = _help(
        baseline_sub, "simpl", "SiMPL meta-training: DCMRL's code path with its additions off (triplet loss, GQ-VAEs, goal forcing)",
        "Meta-train SiMPL (Nam et al. 2022) on a training family: the same code path as meta-train with DCMRL's "
        "additions off. Adapt the result with dcmrl adapt.",
        "  dcmrl baseline simpl --env DCMRLMaze-train-v0 --skills runs/skills --preset quick --seed 0 --out runs/simpl",
    )  # fmt: skip
    _meta_args(s, switches=False)
    a = _help(
        sub, "adapt", "meta-testing: condition a meta-trained policy on a target task, then fine-tune it",
        "Meta-test a DCMRL or SiMPL run on one target task: --condition-episodes episodes with contexts drawn from "
        "N(0, I), the encoder mean over their transitions fixed as the task's context, then KL-regularised SAC "
        "fine-tuning for --episodes episodes. Writes episodes.csv (one row per episode; conditioning 1/0) and "
        "context.json under --out.",
        "  dcmrl adapt --meta runs/dcmrl --env DCMRLMaze-target-v0 --task 0 --seed 0 --out runs/adapt-t0\n"
        "  dcmrl adapt --meta pretrained:maze-simpl --env DCMRLMaze-target-v0 --task 3 --episodes 30 --out /tmp/a",
    )  # fmt: skip
    a.add_argument("--meta", required=True, help="a meta-train (or baseline simpl) run directory")
    a.add_argument("--env", required=True, help="target env id, e.g. DCMRLMaze-target-v0")
    a.add_argument("--task", type=non_negative_int, required=True, help="task index within the env's family")
    a.add_argument("--condition-episodes", type=non_negative_int, default=None, help="conditioning episodes (default: the preset's, 20)")
    a.add_argument("--episodes", type=non_negative_int, default=None, help="fine-tuning episodes after conditioning (default: the preset's)")
    a.add_argument(
        "--skills", default=None,
        help="where the meta-training run's skills are now, if their folder was moved (default: the path it recorded)",
    )  # fmt: skip
    a.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
    from dcmrl_agent.baselines.cli import add_adapt_options

    add_adapt_options(a)
    _add_common(a)
    a.set_defaults(preset=None)
    for action in a._actions:
        if action.dest == "preset":
            action.help = "smoke, quick or paper (default: the meta-training run's preset)"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dcmrl`` (exposed for documentation and tests)."""
    from dcmrl_agent.baselines.cli import add_baseline_parsers
    from dcmrl_agent.cli_options import add_set_option
    from dcmrl_envs import __version__

    parser = OneLineParser(prog="dcmrl", description="DCMRL agents: skill pre-training, DCMRL meta-training and adaptation, and the baselines (SAC, SPiRL, SiMPL).")
    parser.add_argument("--version", action="version", version=f"dcmrl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = _help(
        sub, "pretrain-skills", "pre-train skills (encoder, closed-loop policy, prior) on a Minari dataset",
        "SPiRL-style skill pre-training on an offline Minari dataset: an LSTM skill encoder q(z|s,a), a closed-loop "
        "skill policy pi(a|s,z) (behaviour cloning) and a skill prior p(z|s). Writes config.json, progress.csv and "
        "checkpoint.pt under --out; the run directory is what --skills takes elsewhere.",
        "  dcmrl-datasets maze --preset quick --seed 0         # the dataset first\n"
        "  dcmrl pretrain-skills --dataset dcmrl/maze-planner-v0 --preset quick --seed 0 --out runs/skills\n"
        "  dcmrl pretrain-skills --dataset dcmrl/kitchen-scripted-v0 --preset quick --out runs/kskills --print-config",
        ids=False,
    )  # fmt: skip
    p.add_argument("--dataset", required=True, help="Minari dataset id, e.g. dcmrl/maze-planner-v0")
    p.add_argument("--domain", choices=("maze", "kitchen"), default=None, help="default: guessed from the dataset id")
    p.add_argument("--config", default=None, help="JSON/YAML SkillConfig file; overrides --preset")
    p.add_argument("--epochs", type=positive_float, default=None, help="training epochs (default: the preset's or the config file's)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint (a larger training length continues a finished run)")
    add_set_option(p)
    _add_common(p)

    from dcmrl_agent.methods import baseline_summary

    b = sub.add_parser("baseline", help="run a baseline: " + baseline_summary(short=True), description=baseline_summary())
    bsub = b.add_subparsers(dest="baseline", required=True)
    s = _help(
        bsub, "spirl", "SPiRL: KL-SAC from scratch on the high level, regularised to the pre-trained skill prior",
        "SPiRL (Pertsch et al. 2020) on one target task, as SiMPL's code runs it: a policy over skills residual on "
        "the skill prior, KL-regularised SAC. Writes episodes.csv (one row per episode) under --out.",
        "  dcmrl baseline spirl --env DCMRLMaze-target-v0 --task 0 --skills runs/skills --episodes 50 --seed 0 --out runs/spirl",
    )  # fmt: skip
    s.add_argument("--skills", required=True, help="a pretrain-skills run directory (or pretrained:NAME)")
    a = _help(
        bsub, "sac", "SB3 SAC on raw actions with the same episode budget",
        "SAC (Stable-Baselines3) on the raw actions of one target task, no skills, no meta-training. Writes "
        "episodes.csv under --out and the model in SB3's format (sb3_sac.zip).",
        "  dcmrl baseline sac --env DCMRLMaze-target-v0 --task 0 --episodes 50 --seed 0 --out runs/sac",
    )  # fmt: skip
    for q in (s, a):
        q.add_argument("--resume", action="store_true", help="continue the run in --out exactly from its checkpoint")
        q.add_argument("--checkpoint-every", type=positive_int, default=10, help="episodes between resumable checkpoints (default 10)")
        q.add_argument("--env", required=True, help="env id, e.g. DCMRLMaze-target-v0")
        q.add_argument("--task", type=non_negative_int, required=True, help="task index within the env's family")
        q.add_argument("--episodes", type=positive_int, default=None, help="training episodes (default: the preset's)")
        add_set_option(q)
        _add_common(q)
    _add_meta_subcommands(sub, bsub)

    add_baseline_parsers(bsub, _add_common)

    pt = sub.add_parser(
        "pretrained", help="models shipped with the package, usable wherever a run directory is expected (pretrained:NAME)"
    )
    ptsub = pt.add_subparsers(dest="pretrained", required=True)
    ptsub.add_parser("list", help="list the shipped models: name, what they are, the command that made them")

    e = sub.add_parser("evaluate", help="evaluate pre-trained skills, or watch a policy (a GIF / MP4 of its episodes)")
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
    k.add_argument("--episodes", type=positive_int, default=20, help="episodes per set (default 20)")
    k.add_argument("--steps", type=non_negative_int, default=0, help="low-level steps per episode (0 = the env's time limit: maze 2000, kitchen 280)")
    k.add_argument("--latent-bound", type=positive_float, default=4.0, help="clip of the skill latent in the skill env (default 4)")
    k.add_argument("--seed", type=seed, default=0, help="seed of the starts, latents and random actions (default 0)")
    k.add_argument("--out", required=True, help="output directory (coverage.json + coverage.png, or subtasks.json + subtasks.png)")
    k.add_argument("--overwrite", action="store_true", help="replace existing results in --out")
    k.add_argument("--device", type=device, default="cpu", help="cpu, cuda or auto (default cpu: one observation at a time)")
    k.add_argument("--threads", type=int_in(0, MAX_THREADS), default=0, help=f"torch intra-op threads, 0..{MAX_THREADS} (0 = torch's default)")
    _add_video_parser(esub)
    return parser


def _add_video_parser(esub: Any) -> None:
    """Register ``evaluate video`` on the ``evaluate`` subparsers."""
    from dcmrl_agent.video.frames import MAX_FPS, MAX_FRAMES_LIMIT  # no torch at parse time

    v = _help(
        esub, "video", "render episodes of a trained policy (or the kitchen's scripted expert) to a GIF or an MP4",
        "Roll out --episodes episodes of a policy on one task and write their frames to --out (.gif, or .mp4 with "
        "imageio-ffmpeg: pip install \"dcmrl[viz]\"). The run's kind comes from the stage in its config.json: "
        "pretrain-skills (skills drawn from the skill prior every H steps), adapt (the adapted DCMRL / SiMPL policy "
        "with its inferred context fixed), meta-train (not adapted: a context drawn from N(0, I) per episode, as "
        "adapt's conditioning episodes act; run dcmrl adapt to see the adapted policy), baseline spirl (its latest "
        "checkpoint) and baseline sac (the finished run's sb3_sac.zip); --policy expert is the kitchen's scripted "
        "expert. PEARL and MTRL runs are not supported. Episodes longer than 2 x --max-frames steps are recorded "
        "every 2nd, 4th, ... step, and the clip keeps at most --max-frames frames. The kitchen renders MuJoCo "
        "offscreen: with MUJOCO_GL unset, egl is tried, then osmesa. Prints one summary line (frames, episodes, "
        "success and kitchen subtasks, the file and its size).",
        "  dcmrl evaluate video --policy pretrained:maze-skills --env DCMRLMaze-target-v0 --task 0 --out skills.gif\n"
        "  dcmrl adapt --meta pretrained:maze-simpl --env DCMRLMaze-target-v0 --task 0 --preset quick --episodes 10 --out /tmp/a\n"
        "  dcmrl evaluate video --policy /tmp/a --out adapted.gif          # env and task: the run's own\n"
        "  dcmrl evaluate video --policy expert --env DCMRLKitchen-target-v0 --task 0 --out kitchen.mp4",
    )  # fmt: skip
    v.add_argument("--policy", required=True, metavar="RUN", help="a run directory (pretrain-skills, adapt, meta-train, baseline spirl or sac), pretrained:NAME, or expert")
    v.add_argument("--env", default=None, help="env id (default: the env the run recorded; needed for skills runs and the expert)")
    v.add_argument("--task", type=non_negative_int, default=None, help="task index within the env's family (default: the run's own task, else 0)")
    v.add_argument("--out", required=True, metavar="FILE", help="the video file: FILE.gif or FILE.mp4 (written whole, or not at all)")
    v.add_argument("--seed", type=seed, default=0, help="seed of the episodes' starts and of the policy's noise (default 0)")
    v.add_argument("--episodes", type=positive_int, default=1, help="episodes in the clip, one after the other (default 1)")
    v.add_argument("--fps", type=int_in(1, MAX_FPS), default=15, help=f"frames per second, 1..{MAX_FPS} (default 15)")
    v.add_argument(
        "--max-frames", type=int_in(1, MAX_FRAMES_LIMIT), default=200,
        help=f"most frames in the clip, 1..{MAX_FRAMES_LIMIT} (default 200; longer episodes skip frames)",
    )  # fmt: skip
    v.add_argument("--deterministic", action="store_true", help="act with the mean of the policy's Gaussian instead of sampling")
    v.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
