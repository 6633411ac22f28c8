"""Does a meta-trained encoder tell the *tasks* apart, or only the episodes in its buffers?

    python -m benchmarks.context_probe RUN [RUN ...] [--sizes 256 1024] [--out FILE.json]

For each meta-training run (its final ``checkpoint.pt``: agent and encoder buffers), the
nearest-centroid probe of :mod:`dcmrl_agent.meta.diagnostics` twice per set size: on disjoint halves
of each task's episodes (the ``diag/probe_accuracy`` of ``progress.csv``: only what the task changes
tells the halves of one task from other tasks) and on one pool per task (centroid and held-back sets
drawn from the same episodes: an encoder that recognises particular episodes scores here too).
Chance is 1 / tasks. A large gap between the two says the context describes the set's episodes,
not the task.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any, Optional

from dcmrl_envs.argtypes import OneLineParser, positive_int


def probe_run(run: str, sizes: Sequence[int], sets_per_task: int = 4, seed: int = 0) -> dict[str, Any]:
    import torch

    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, load_checkpoint
    from dcmrl_agent.meta.agent import load_meta_agent
    from dcmrl_agent.meta.buffers import TaskBuffers
    from dcmrl_agent.meta.diagnostics import context_probe, probe_generator
    from dcmrl_agent.pretrained import resolve_run_dir

    agent, skills, record = load_meta_agent(run, "cpu")
    agent.eval()
    state = load_checkpoint(f"{resolve_run_dir(run)}/{CHECKPOINT_NAME}", ["buffers", "epoch"])
    n_tasks = len(record["task_ids"])
    buffers = TaskBuffers(n_tasks, skills.config.obs_dim, skills.config.latent_dim, agent.config, torch.device("cpu"), prior=agent.prior)
    buffers.load_state_dict(state["buffers"])
    pooled = TaskBuffers(n_tasks, skills.config.obs_dim, skills.config.latent_dim, agent.config, torch.device("cpu"))
    pooled.enc = [[torch.cat(episodes)] for episodes in buffers.enc]
    out: dict[str, Any] = {"run": run, "epoch": int(state["epoch"]), "tasks": n_tasks, "chance": 1.0 / n_tasks, "sizes": {}}
    for n in sizes:
        disjoint = context_probe(agent, buffers, range(n_tasks), n, sets_per_task, probe_generator(seed, -1))
        same = context_probe(agent, pooled, range(n_tasks), n, sets_per_task, probe_generator(seed, -1))
        out["sizes"][str(n)] = {"disjoint_halves": disjoint["diag/probe_accuracy"], "one_pool": same["diag/probe_accuracy"]}
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = OneLineParser(prog="python -m benchmarks.context_probe", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="meta-train run directories (or pretrained:NAME)")
    parser.add_argument("--sizes", type=positive_int, nargs="+", default=[256, 1024], help="transitions per set (default 256 1024)")
    parser.add_argument("--out", default=None, metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    from dcmrl_agent.common.checkpoint import CheckpointError

    results = []
    for run in args.runs:
        try:
            results.append(probe_run(run, args.sizes))
        except (CheckpointError, FileNotFoundError) as err:
            print(f"benchmarks.context_probe: error: {err}", file=sys.stderr)
            return 2
    print("| run | epoch | set size | disjoint halves | one pool | chance |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in results:
        for n, v in r["sizes"].items():
            print(f"| {r['run']} | {r['epoch']} | {n} | {v['disjoint_halves']:.3f} | {v['one_pool']:.3f} | {r['chance']:.3f} |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
