"""The ``dcmrl`` console script.

Subcommands::

    dcmrl pretrain-skills --dataset ID --preset P --seed S --out DIR [--device auto|cpu|cuda] [--resume]
    dcmrl baseline spirl --env ID --task K --skills DIR --episodes N --seed S --out DIR [--preset P] [--resume]
    dcmrl baseline sac   --env ID --task K --episodes N --seed S --out DIR [--preset P] [--resume]
    dcmrl evaluate skills --skills DIR [--env ID] --episodes N --seed S --out DIR [--steps T]   (maze coverage / kitchen subtasks)
    dcmrl meta-train --env ID --skills DIR --preset P --seed S --out DIR [--resume] [switches]  (see meta_cli)
    dcmrl baseline simpl --env ID --skills DIR --preset P --seed S --out DIR [--resume]
    dcmrl adapt --meta DIR --env ID --task K --condition-episodes 20 --episodes N --seed S --out DIR [--resume]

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
    from dcmrl_agent import meta_cli

    meta_cli.add_subcommands(sub, bsub, _add_common)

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
    from dcmrl_agent.config import SkillConfig, load_config, skill_preset
    from dcmrl_agent.skills import pretrain_skills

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
def _make_task_env(env_id: str, task: int, max_episode_steps: int) -> Any:
    import gymnasium as gym

    import dcmrl_envs  # noqa: F401  (registers the ids)
    from dcmrl_agent.wrappers import FixedTask

    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    return FixedTask(gym.make(env_id, **kwargs), task)


def _baseline_spirl(args: argparse.Namespace) -> int:
    from dcmrl_agent.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
    from dcmrl_agent.config import baseline_preset, to_dict
    from dcmrl_agent.sac import KLSAC, LEARN_STATE_KEYS, Callback, learn
    from dcmrl_agent.skill_env import SkillEnv, TorchSkillPolicy
    from dcmrl_agent.skills import load_skill_model
    from dcmrl_agent.utils import CSVLog, episode_fields, episode_row, read_csv, resolve_device

    config = baseline_preset(args.preset, _domain_of(args.env))
    episodes = args.episodes if args.episodes is not None else config.episodes
    if args.checkpoint_every < 1:
        raise SystemExit(f"error: --checkpoint-every must be >= 1, got {args.checkpoint_every}")
    device = resolve_device(args.device)
    ckpt_path = os.path.join(args.out, CHECKPOINT_NAME)
    has_run = _refuse_existing_run(args.out, args.resume)  # before the skills are loaded
    model, skill_cfg = load_skill_model(args.skills, device)
    record = {
        "stage": "baseline-spirl", "env": args.env, "task": args.task, "skills": os.path.abspath(args.skills),
        "episodes": episodes, "seed": args.seed, "config": to_dict(config),
    }  # fmt: skip
    _start_or_resume(args.out, record, has_run)
    state = load_checkpoint(ckpt_path, LEARN_STATE_KEYS, map_location=device) if has_run and os.path.exists(ckpt_path) else None
    low = _make_task_env(args.env, args.task, config.max_episode_steps)
    env = SkillEnv(low, TorchSkillPolicy(model, device), skill_cfg.latent_dim, skill_cfg.horizon, config.latent_bound)
    agent = KLSAC(skill_cfg.obs_dim, skill_cfg.latent_dim, config.sac, prior=model.prior, device=device, seed=args.seed)
    fields = episode_fields(args.env)
    csv_path = os.path.join(args.out, "episodes.csv")
    log = CSVLog(csv_path, fields, truncate_after=(int(state["episodes"]) if state else 0) - 1, key="episode")

    class _Episodes(Callback):
        def on_episode_end(self, agent: KLSAC, record: Any) -> None:
            log.write(episode_row(fields, record.episode, record.env_steps, record.ret, record.success, record.info))

    learn(
        agent, env, episodes, seed=args.seed, callback=_Episodes(), state=state,
        checkpoint=lambda s: save_checkpoint(ckpt_path, s), checkpoint_every=args.checkpoint_every,
    )  # fmt: skip
    env.close()
    rows = read_csv(csv_path)
    successes = sum(r["success"] in ("1", "True", "true") for r in rows)
    print(f"baseline spirl: {len(rows)} episodes, {rows[-1]['env_steps'] if rows else 0} env steps, "
          f"{successes} successes; wrote {csv_path}")  # fmt: skip
    return 0


def _baseline_sac(args: argparse.Namespace) -> int:
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from dcmrl_agent.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
    from dcmrl_agent.config import baseline_preset, to_dict
    from dcmrl_agent.sb3_state import SAC_STATE_KEYS, restore_sac_state, sac_state
    from dcmrl_agent.utils import CSVLog, episode_fields, episode_row, resolve_device
    from dcmrl_agent.wrappers import SeededResets

    config = baseline_preset(args.preset, _domain_of(args.env))
    episodes = args.episodes if args.episodes is not None else config.episodes
    if args.checkpoint_every < 1:
        raise SystemExit(f"error: --checkpoint-every must be >= 1, got {args.checkpoint_every}")
    device = resolve_device(args.device)
    record = {"stage": "baseline-sac", "env": args.env, "task": args.task, "episodes": episodes, "seed": args.seed, "config": to_dict(config)}
    ckpt_path = os.path.join(args.out, CHECKPOINT_NAME)
    has_run = _refuse_existing_run(args.out, args.resume)
    _start_or_resume(args.out, record, has_run)
    state = load_checkpoint(ckpt_path, SAC_STATE_KEYS, map_location="cpu") if has_run and os.path.exists(ckpt_path) else None
    done_before = int(state["callback"]["done"]) if state is not None else 0
    fields = episode_fields(args.env)
    csv_path = os.path.join(args.out, "episodes.csv")
    log = CSVLog(csv_path, fields, truncate_after=done_before - 1, key="episode")
    if done_before >= episodes:
        print(f"baseline sac: {args.out} already finished its {episodes} episodes")
        return 0
    seeded = SeededResets(_make_task_env(args.env, args.task, config.max_episode_steps), args.seed)
    limit = seeded.spec.max_episode_steps if seeded.spec is not None and seeded.spec.max_episode_steps else 2000
    c = config.sac
    model = SAC(
        "MlpPolicy",
        seeded,
        learning_rate=c.lr,
        buffer_size=c.buffer_size,
        learning_starts=c.learning_starts,
        batch_size=c.batch_size,
        tau=c.tau,
        gamma=c.gamma,
        gradient_steps=c.gradient_steps,
        policy_kwargs={"net_arch": list(c.hidden_sizes)},
        device=device,
        seed=args.seed,
        verbose=0,
    )
    if state is not None:
        restore_sac_state(model, seeded, state)

    class _Episodes(BaseCallback):
        """One episodes.csv row per finished episode, a checkpoint every ``--checkpoint-every``; stops after ``episodes``."""

        def __init__(self, done: int, ret: float) -> None:
            super().__init__()
            self.done, self.ret, self.pending = done, ret, False

        def _on_rollout_start(self) -> None:  # between two env steps: a consistent state
            if self.pending:
                save_checkpoint(ckpt_path, sac_state(self.model, seeded, {"done": self.done, "ret": self.ret}))
                self.pending = False

        def _on_step(self) -> bool:
            self.ret += float(self.locals["rewards"][0])
            if self.locals["dones"][0]:
                info = self.locals["infos"][0]
                success = bool(info.get("is_success", info.get("success", False)))
                log.write(episode_row(fields, self.done, self.num_timesteps, self.ret, success, info))
                self.done += 1
                self.ret = 0.0
                self.pending = self.done % args.checkpoint_every == 0
            return self.done < episodes

    callback = _Episodes(done_before, float(state["callback"]["ret"]) if state is not None else 0.0)
    model.learn(total_timesteps=(episodes - done_before) * limit, callback=callback, reset_num_timesteps=state is None)
    # finished: what a resumed run needs to see (the state itself is not continued from)
    save_checkpoint(ckpt_path, sac_state(model, seeded, {"done": callback.done, "ret": 0.0}))
    tmp = os.path.join(args.out, ".sb3_sac.tmp.zip")
    model.save(tmp)  # SB3's own format (for SAC.load), written then renamed
    os.replace(tmp, os.path.join(args.out, "sb3_sac.zip"))
    model.env.close()
    print(f"baseline sac: {callback.done} episodes, {model.num_timesteps} env steps; wrote {csv_path}")
    return 0


def _refuse_existing_run(out: str, resume: bool) -> bool:
    """:func:`~dcmrl_agent.checkpoint.refuse_existing_run`, exiting with its message (the baselines' behaviour)."""
    from dcmrl_agent.checkpoint import refuse_existing_run

    try:
        return refuse_existing_run(out, resume)
    except FileExistsError as err:
        raise SystemExit(f"error: {err}") from err


def _start_or_resume(out: str, record: dict[str, Any], has_run: bool) -> None:
    """Check a run being resumed against ``record`` (``config.json``), then write ``config.json``."""
    from dcmrl_agent.checkpoint import check_same_run, save_config_json

    if has_run:
        check_same_run(out, record)
    os.makedirs(out, exist_ok=True)
    save_config_json(out, record)


# ------------------------------------------------------------------------------------- evaluate
def _evaluate_skills(args: argparse.Namespace) -> int:
    from dcmrl_agent.checkpoint import load_config_json
    from dcmrl_agent.evaluate import evaluate_skills
    from dcmrl_agent.skills import STAGE as SKILL_STAGE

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
    from dcmrl_agent.evaluate_kitchen import evaluate_kitchen_skills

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
    from dcmrl_agent import meta_cli
    from dcmrl_agent.checkpoint import CheckpointError
    from dcmrl_agent.config import ConfigError
    from dcmrl_agent.skills import DatasetError

    try:
        if meta_cli.handles(args):
            return meta_cli.run(args)
        if args.command == "pretrain-skills":
            return _pretrain(args)
        if args.command == "baseline" and args.baseline == "spirl":
            return _baseline_spirl(args)
        if args.command == "baseline" and args.baseline == "sac":
            return _baseline_sac(args)
        if args.command == "evaluate" and args.evaluate == "skills":
            return _evaluate_skills(args)
    except (FileExistsError, CheckpointError, ConfigError, DatasetError, FileNotFoundError, ValueError) as err:
        print(f"dcmrl {args.command}: error: {err}", file=sys.stderr)
        return 2
    raise AssertionError("unreachable")


if __name__ == "__main__":
    raise SystemExit(main())
