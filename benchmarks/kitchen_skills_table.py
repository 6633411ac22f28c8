"""Markdown table of kitchen skill evaluations (``dcmrl evaluate skills`` subtasks.json files).

    python -m benchmarks.kitchen_skills_table docs/results/kitchen-skills/subtasks_beta1e-4_300eps*.json

One row per file (its name, evaluation seed and episodes), then one pooled row per group of files
given as ``--pool NAME=FILE,FILE``: per subtask the share of prior-driven episodes that completed
it in any order, subtasks per episode, and the lowest subtask with its 95% Wilson interval.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

SUBTASKS = ("bottom burner", "top burner", "light switch", "slide cabinet", "hinge cabinet", "microwave", "kettle")


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a binomial share."""
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def load(path: Path) -> list[list[str]]:
    """The prior-driven episodes of one subtasks.json: the subtasks each completed."""
    episodes = json.loads(path.read_text())["prior_skills"]["per_episode"]
    if not isinstance(episodes, list) or not episodes:
        raise ValueError("no prior-driven episodes")
    return episodes


def counts(files: list[Path]) -> tuple[int, dict[str, int], int]:
    """Episodes, per-subtask completions and total completions over the files' prior-driven sets."""
    episodes, per, total = 0, dict.fromkeys(SUBTASKS, 0), 0
    for path in files:
        for done in load(path):
            episodes += 1
            total += len(set(done))
            for name in set(done):
                per[name] += 1
    return episodes, per, total


def row(label: str, files: list[Path]) -> str:
    n, per, total = counts(files)
    low = min(SUBTASKS, key=lambda s: per[s])
    lo, hi = wilson(per[low], n)
    cells = [f"{100 * per[s] / n:.1f}%" for s in SUBTASKS]
    return f"| {label} | {n} | {total / n:.2f} | " + " | ".join(cells) + f" | {low} {100 * per[low] / n:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] |"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="*", type=Path, help="subtasks.json files, one row each")
    parser.add_argument("--pool", action="append", default=[], metavar="NAME=FILE,FILE", help="a pooled row")
    args = parser.parse_args(argv)
    pools = []
    for spec in args.pool:
        name, sep, paths = spec.partition("=")
        if not sep or not paths:
            print(f"--pool: {spec!r} is not NAME=FILE,FILE", file=sys.stderr)
            return 2
        pools.append((name, [Path(p) for p in paths.split(",")]))
    for path in [*args.files, *(p for _, group in pools for p in group)]:
        try:
            load(path)
        except (OSError, ValueError, KeyError, TypeError) as err:
            print(f"{path}: not a readable subtasks.json of `dcmrl evaluate skills` ({err})", file=sys.stderr)
            return 2
    print("| evaluation | episodes | subtasks / episode | " + " | ".join(SUBTASKS) + " | lowest [95% Wilson] |")
    print("| --- | ---: | ---: | " + " | ".join("---:" for _ in SUBTASKS) + " | ---: |")
    for path in args.files:
        seed = json.loads(path.read_text()).get("seed")
        print(row(f"{path.name} (seed {seed})", [path]))
    for name, group in pools:
        print(row(f"{name} (pooled)", group))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
