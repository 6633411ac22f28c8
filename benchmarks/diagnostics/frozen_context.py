"""Does the context a meta-learner infers at meta-test time steer it, before any fine-tuning?

    python -m benchmarks.diagnostics.frozen_context RUN --env DCMRLMaze-target-v0 --tasks 0-9 --out DIR
    python -m benchmarks.diagnostics.frozen_context pretrained:maze-dcmrl --env DCMRLMaze-train-v0 --tasks 0,5,9 --out DIR

For each task, ``dcmrl adapt``'s meta-test with no gradient update (``gradient_steps=0``): the
``--condition-episodes`` conditioning episodes with contexts drawn from N(0, I) (the same episodes as
a trial of the same ``--seed``), the context inferred from them, then ``--episodes`` episodes that act
with that context, frozen, and the meta-trained policy. A context that carries the task lifts the
frozen episodes above the conditioning ones; one that does not leaves them at the conditioning level.
On the training tasks it is the meta-test protocol's answer to meta-training's posterior-mode
success (``progress.csv``); on the target tasks it is what the first fine-tuning window (episodes
21-30) would score if fine-tuning did nothing.

Writes ``DIR/task{K}/`` (each an ``adapt`` run folder: ``episodes.csv``, ``context.json``) and
``DIR/frozen_context.json``; prints a table: per task the conditioning and frozen-context success,
and their means over tasks with 95% bootstrap intervals (tasks resampled). A task whose folder
holds all its episodes is read, not rerun; an interrupted one resumes from its checkpoint, so an
interrupted call continues.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional

import numpy as np

from dcmrl_envs.argtypes import OneLineParser, non_negative_int, positive_int

#: bootstrap resamples of the intervals over tasks
REPS = 5000


def parse_tasks(text: str) -> list[int]:
    """``0-9`` or ``0,3,5`` (or a mix, ``0-2,7``) as a sorted list of distinct task indices."""
    tasks: set[int] = set()
    try:
        for part in (p.strip() for p in text.split(",")):
            lo, _, hi = part.partition("-")
            first, last = int(lo), int(hi) if hi else int(lo)
            if first < 0 or last < first:
                raise ValueError
            tasks.update(range(first, last + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected task indices like 0-9 or 0,3,5, got {text!r}") from None
    return sorted(tasks)


def mean_interval(values: Sequence[float], seed: int = 0) -> list[float]:
    """``[mean, low, high]``: the mean over tasks with a 95% percentile-bootstrap interval (tasks resampled)."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) < 2:
        return [float(x.mean()), float("nan"), float("nan")]
    rng = np.random.default_rng(seed)
    boot = x[rng.integers(0, len(x), (REPS, len(x)))].mean(1)
    return [float(x.mean()), float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))]


def task_result(folder: Path) -> dict[str, float]:
    """Conditioning and frozen-context success of one task's ``episodes.csv``."""
    import pandas as pd

    ep = pd.read_csv(folder / "episodes.csv")
    cond, after = ep[ep.conditioning == 1], ep[ep.conditioning == 0]
    return {"conditioning": float(cond.success.mean()), "frozen": float(after.success.mean()), "episodes": int(len(after))}


def run_tasks(args: argparse.Namespace) -> dict[str, Any]:
    from dcmrl_agent.adapt import adapt, adapt_config_from
    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, load_config_json, logged_rows
    from dcmrl_agent.common.config import apply_overrides
    from dcmrl_agent.common.envs import domain_of_env
    from dcmrl_agent.pretrained import resolve_run_dir

    record = load_config_json(resolve_run_dir(args.run))
    base = adapt_config_from(args.preset or record.get("preset") or "quick", domain_of_env(args.env), args.condition_episodes, args.episodes)
    config = apply_overrides(base, [*(args.set or []), "gradient_steps=0"])
    out = Path(args.out)
    per_task: dict[int, dict[str, float]] = {}
    for task in args.tasks:
        folder = out / f"task{task}"
        if logged_rows(folder / "episodes.csv") < config.condition_episodes + config.episodes:  # not run, or interrupted: resume it
            adapt(config, args.run, args.env, task, folder, seed=args.seed, device=args.device, progress_bar=False,
                  resume=(folder / CHECKPOINT_NAME).exists())  # fmt: skip
        per_task[task] = task_result(folder)
    cond = [r["conditioning"] for r in per_task.values()]
    frozen = [r["frozen"] for r in per_task.values()]
    return {
        "run": args.run, "env": args.env, "seed": args.seed, "condition_episodes": config.condition_episodes,
        "episodes": config.episodes, "overrides": list(args.set or []), "tasks": per_task,
        "conditioning": mean_interval(cond, args.seed), "frozen": mean_interval(frozen, args.seed),
        "frozen_minus_conditioning": mean_interval(np.subtract(frozen, cond), args.seed),
    }  # fmt: skip


def _cell(v: list[float]) -> str:
    return f"{v[0]:.2f}" if np.isnan(v[1]) else f"{v[0]:.2f} [{v[1]:.2f}, {v[2]:.2f}]"


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = OneLineParser(prog="python -m benchmarks.diagnostics.frozen_context", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("run", help="a DCMRL / SiMPL meta-training run directory (or pretrained:NAME)")
    parser.add_argument("--env", required=True, help="env id of the tasks, e.g. DCMRLMaze-target-v0")
    parser.add_argument("--tasks", type=parse_tasks, required=True, help="task indices, e.g. 0-9 or 0,3,5")
    parser.add_argument("--out", required=True, help="output folder (one adapt run folder per task, frozen_context.json)")
    parser.add_argument("--condition-episodes", type=positive_int, default=None, help="conditioning episodes (default: the preset's, 20)")
    parser.add_argument("--episodes", type=positive_int, default=10, help="frozen-context episodes after conditioning (default 10)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="seed of each task's meta-test (default 0, as a trial's seed 0)")
    parser.add_argument("--preset", default=None, help="adaptation preset (default: the meta-training run's)")
    parser.add_argument("--set", action="append", default=None, metavar="KEY=VALUE",
                        help="override an adaptation field, e.g. --set context_transitions=1024 (gradient_steps is 0)")  # fmt: skip
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto (default cpu)")
    args = parser.parse_args(argv)
    from dcmrl_agent.common.checkpoint import CheckpointError
    from dcmrl_agent.common.config import ConfigError

    try:
        result = run_tasks(args)
    except (CheckpointError, ConfigError, FileNotFoundError, ValueError) as err:
        print(f"benchmarks.diagnostics.frozen_context: error: {err}", file=sys.stderr)
        return 2
    print(f"{result['run']} on {result['env']}, seed {result['seed']}: {result['condition_episodes']} conditioning episodes, "
          f"then {result['episodes']} with the inferred context frozen and no update")  # fmt: skip
    print("\n| task | conditioning | frozen context |\n| ---: | ---: | ---: |")
    for task, r in result["tasks"].items():
        print(f"| {task} | {r['conditioning']:.2f} | {r['frozen']:.2f} |")
    print(f"| mean | {_cell(result['conditioning'])} | {_cell(result['frozen'])} |")
    print(f"\nfrozen - conditioning: {_cell(result['frozen_minus_conditioning'])} (95% bootstrap over {len(result['tasks'])} tasks)")
    from benchmarks.stages import write_json_atomic

    write_json_atomic(Path(args.out, "frozen_context.json"), result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
