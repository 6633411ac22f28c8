"""Tables and plots of a benchmark run: ``python -m benchmarks.report OUT [--window 10]``.

Reads every finished trial under ``OUT`` (``trial/**/stage.json`` with ``run/episodes.csv``) of the
runner's latest plan (``plan.json``; folders of an earlier plan are named and ignored; an output
folder without ``plan.json`` is read whole) and writes:

- ``results_tidy.csv``: one row per (method, env, task, seed, episode);
- ``results.md``: per target env and method, the mean and 95% bootstrap confidence interval over
  runs (task x seed) of the target-task score at episodes 20, 50, 100, 200, 500 and the last one,
  and the interquartile mean (IQM) of the last one. The score is success (maze) or the number of
  subtasks completed in order (kitchen), smoothed over the ``--window`` episodes ending there;
- ``curves.png`` / ``curves.svg``: learning curves with 95% bands per method, one panel per target
  env, with the levels the papers report drawn for reference;
- ``trajectories.png`` (maze, when trials saved ``run/trajectories.npz``): adaptation trajectories at
  episodes 20, 40 and 100, like the paper's qualitative figure;
- ``meta_training.png``: training-task success (kitchen: subtasks completed in order) over the
  meta-training epochs of each meta stage.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional

import numpy as np

from benchmarks.stages import DONE, PLAN, RUN, STAGE
from benchmarks.stats import bootstrap_ci, iqm, smooth, value_at
from dcmrl_envs.argtypes import OneLineParser, positive_int, seed

CHECKPOINTS = (20, 50, 100, 200, 500)
REFERENCE_COLOURS = {"SiMPL": "black", "SPiRL": "saddlebrown", "SAC": "gray"}
TRAJECTORY_EPISODES = (20, 40, 100)

#: Levels read off the SiMPL paper's figures (as summarised in the project's reference notes):
#: (method, episode range start, episode range end, level). Drawn as dashed reference segments.
PAPER_LEVELS: dict[str, list[tuple[str, int, int, float]]] = {
    "maze": [
        ("SiMPL (paper)", 20, 20, 0.43),
        ("SiMPL (paper)", 60, 100, 0.90),
        ("SiMPL (paper)", 350, 500, 1.00),
        ("SPiRL (paper)", 500, 500, 0.87),
        ("SAC (paper, at most)", 0, 500, 0.10),
    ],
    "kitchen": [
        ("SiMPL (paper)", 20, 20, 1.70),
        ("SiMPL (paper)", 100, 100, 2.55),
        ("SiMPL (paper)", 200, 200, 2.70),
        ("SPiRL (paper)", 200, 200, 2.20),
        ("SAC (paper)", 0, 200, 0.10),
    ],
}


def planned_stages(out: Path) -> Optional[set[str]]:
    """The stage folders (relative to ``out``) of the suite's latest plan, or ``None`` without a ``plan.json``.

    A folder left from an earlier plan (the suite or a preset edited since) is not part of the
    current results and must not be mixed into them.
    """
    path = out / PLAN
    if not path.is_file():
        return None
    return set(json.loads(path.read_text())["stages"])


def _current(out: Path, pattern: str) -> list[Path]:
    """The stage folders under ``out`` matching ``pattern`` (``.../stage.json``) that the latest plan lists."""
    planned = planned_stages(out)
    folders = [f.parent for f in sorted(out.glob(pattern))]
    return [f for f in folders if planned is None or f.relative_to(out).as_posix() in planned]


def stale_stages(out: Path) -> list[str]:
    """Stage folders under ``out`` that the latest plan no longer lists (ignored by the report)."""
    planned = planned_stages(out)
    if planned is None:
        return []
    found = sorted(f.parent.relative_to(out).as_posix() for f in out.glob("**/" + STAGE))
    return [d for d in found if d not in planned]


def load_runs(out: Path) -> list[dict[str, Any]]:
    """Every finished trial of the latest plan: its stage config plus its per-episode arrays."""
    runs = []
    for folder in _current(out, "trial/**/" + STAGE):
        stage_file = folder / STAGE
        csv_path = folder / RUN / "episodes.csv"
        if not (folder / DONE).exists() or not csv_path.exists():
            continue
        config = json.loads(stage_file.read_text())
        with csv_path.open(newline="") as f:
            rows = list(csv.DictReader(f))
        if not rows:
            continue
        missing = {"episode", "env_steps", "return", "success"} - set(rows[0])
        if missing:
            raise ValueError(f"{csv_path}: missing column(s) {sorted(missing)}")
        domain = config.get("domain", "maze")
        score_col = "subtasks" if domain == "kitchen" and "subtasks" in rows[0] else ("return" if domain == "kitchen" else "success")
        runs.append(
            {
                "method": config.get("name", config["method"]),
                "base_method": config["method"],
                "env": config["env"],
                "task": int(config["task"]),
                "seed": int(config["seed"]),
                "domain": domain,
                "folder": folder,
                "episode": np.array([int(r["episode"]) for r in rows]),
                "env_steps": np.array([int(float(r["env_steps"])) for r in rows]),
                "return": np.array([float(r["return"]) for r in rows]),
                "success": np.array([float(r["success"] in ("1", "True", "true", "1.0")) for r in rows]),
                "conditioning": np.array([int(float(r.get("conditioning", 0) or 0)) for r in rows]),
                "score": np.array(
                    [float(r["success"] in ("1", "True", "true", "1.0")) if score_col == "success" else float(r[score_col]) for r in rows]
                ),
            }
        )
    return runs


def write_tidy(runs: list[dict[str, Any]], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "base_method", "env", "task", "seed", "episode", "env_steps", "return", "success", "score", "conditioning"])
        for r in runs:
            for k in range(len(r["episode"])):
                w.writerow([r["method"], r["base_method"], r["env"], r["task"], r["seed"], r["episode"][k], r["env_steps"][k],
                            r["return"][k], int(r["success"][k]), r["score"][k], r["conditioning"][k]])


def summarise(runs: list[dict[str, Any]], window: int, seed: int = 0) -> list[dict[str, Any]]:
    """One row per (env, method): checkpoint statistics over runs."""
    rows = []
    for env in sorted({r["env"] for r in runs}):
        methods = list(dict.fromkeys(r["method"] for r in runs if r["env"] == env))
        for method in methods:
            group = [r for r in runs if r["env"] == env and r["method"] == method]
            row: dict[str, Any] = {"env": env, "method": method, "runs": len(group), "episodes": min(len(r["score"]) for r in group)}
            for ep in CHECKPOINTS:
                values = [value_at(r["score"], ep, window) for r in group]
                row[f"ep{ep}"] = bootstrap_ci(values, seed=seed) if all(np.isfinite(values)) else None
            finals = [value_at(r["score"], len(r["score"]), window) for r in group]
            row["final"] = bootstrap_ci(finals, seed=seed)
            row["iqm_final"] = bootstrap_ci(finals, iqm, seed=seed)
            rows.append(row)
    return rows


def _fmt(cell: Optional[tuple[float, float, float]]) -> str:
    if cell is None:
        return "—"
    point, low, high = cell
    return f"{point:.2f} [{low:.2f}, {high:.2f}]"


def markdown_table(rows: list[dict[str, Any]], domain: str, window: int) -> str:
    score = "subtasks completed in order (of 4)" if domain == "kitchen" else "success rate"
    lines = [
        f"Target-task {score}, mean over runs (task x seed) with 95% bootstrap CI, each run smoothed over the "
        f"{window} episodes ending at the given episode; IQM = interquartile mean over runs of the final value.",
        "",
        "| target env | method | runs | " + " | ".join(f"ep {e}" for e in CHECKPOINTS) + " | final | IQM final |",
        "| --- | --- | ---: | " + " | ".join("---:" for _ in CHECKPOINTS) + " | ---: | ---: |",
    ]
    for r in rows:
        cells = [_fmt(r[f"ep{e}"]) for e in CHECKPOINTS]
        lines.append(
            f"| {r['env']} | {r['method']} | {r['runs']} | " + " | ".join(cells) + f" | {_fmt(r['final'])} (ep {r['episodes']}) | {_fmt(r['iqm_final'])} |"
        )
    return "\n".join(lines) + "\n"


def plot_curves(runs: list[dict[str, Any]], domain: str, window: int, out: Path) -> list[Path]:
    from dcmrl_envs.maze.plot import pyplot

    plt = pyplot()
    envs = sorted({r["env"] for r in runs})
    fig, axes = plt.subplots(1, len(envs), figsize=(6.2 * len(envs), 4.4), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    methods = list(dict.fromkeys(r["method"] for r in runs))
    for ax, env in zip(axes[0], envs):
        for k, method in enumerate(methods):
            group = [r for r in runs if r["env"] == env and r["method"] == method]
            if not group:
                continue
            n = min(len(r["score"]) for r in group)
            curves = np.stack([smooth(r["score"][:n], window) for r in group])
            x = np.arange(1, n + 1)
            mean = curves.mean(axis=0)
            band = np.array([bootstrap_ci(curves[:, t], seed=t)[1:] for t in range(n)]) if len(group) > 1 else np.stack([mean, mean], 1)
            c = colours[k % len(colours)]
            ax.plot(x, mean, color=c, label=f"{method} ({len(group)} runs)")
            ax.fill_between(x, band[:, 0], band[:, 1], color=c, alpha=0.2, lw=0)
        n_max = max(len(r["score"]) for r in runs if r["env"] == env)
        labelled: set[str] = set()
        for label, e0, e1, level in PAPER_LEVELS.get(domain, []):
            if e0 > n_max:  # beyond this run's budget
                continue
            style = {"color": REFERENCE_COLOURS.get(label.split(" ")[0], "gray"), "lw": 1.0}
            name = None if label in labelled else label
            labelled.add(label)
            if e0 == e1:
                ax.plot([e0], [level], marker="x", ms=7, linestyle="none", label=name, **style)
            else:
                ax.hlines(level, e0, min(e1, n_max), linestyles="--", label=name, **style)
        ax.set_xlim(0, n_max + 1)
        ax.set_title(env)
        ax.set_xlabel("target-task episode")
        ax.set_ylabel("subtasks completed (smoothed)" if domain == "kitchen" else f"success (mean of last {window})")
        ax.set_ylim(-0.05, 4.2 if domain == "kitchen" else 1.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    paths = [out / "curves.png", out / "curves.svg"]
    for p in paths:
        fig.savefig(p, dpi=110)
    plt.close(fig)
    return paths


def plot_trajectories(runs: list[dict[str, Any]], out: Path) -> Optional[Path]:
    """Maze: positions of the episodes 20, 40, 100 of one run per method that saved trajectories."""
    from dcmrl_envs.maze.layout import paper_layout
    from dcmrl_envs.maze.plot import draw_layout, pyplot

    picked = {}
    for r in runs:
        path = r["folder"] / RUN / "trajectories.npz"
        if r["domain"] == "maze" and path.exists() and r["method"] not in picked:
            picked[r["method"]] = (r, np.load(path))
    if not picked:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(len(picked), len(TRAJECTORY_EPISODES), figsize=(3.4 * len(TRAJECTORY_EPISODES), 3.4 * len(picked)), squeeze=False)
    import gymnasium as gym

    for row, (method, (r, data)) in enumerate(picked.items()):
        env = gym.make(r["env"])
        goal = env.unwrapped.tasks[r["task"]].goal
        env.close()
        for col, ep in enumerate(TRAJECTORY_EPISODES):
            ax = axes[row, col]
            draw_layout(ax, paper_layout())
            key = f"episode_{ep - 1}"  # the ep-th episode; the CSV counts from 0
            if key in data:
                p = data[key]
                ax.plot(p[:, 0], p[:, 1], lw=1.0, color="tab:blue")
            ax.plot([goal[0]], [goal[1]], "r*", ms=12)
            ax.set_title(f"{method}, episode {ep}" + ("" if key in data else " (not saved)"), fontsize=9)
            ax.set_xlabel("")
            ax.set_ylabel("")
    fig.tight_layout()
    path = out / "trajectories.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_meta_training(out: Path, window: int) -> Optional[Path]:
    """Training-task success (kitchen: subtasks completed in order) over meta-training epochs, one line per meta stage."""
    from dcmrl_envs.maze.plot import pyplot

    curves = []
    kitchen = False
    for stage_file in [f / STAGE for f in _current(out, "meta/*/" + STAGE)]:
        progress = stage_file.parent / RUN / "progress.csv"
        if not progress.exists():
            continue
        config = json.loads(stage_file.read_text())
        with progress.open(newline="") as f:
            rows = list(csv.DictReader(f))
        stage_kitchen = "kitchen" in str(config.get("env", "")).lower()
        kitchen = kitchen or stage_kitchen
        column = "train_return" if stage_kitchen else "train_success"
        if rows and column in rows[0]:
            label = f"{config['method']}{' ' + ' '.join(config['args']) if config.get('args') else ''}, seed {config['seed']}"
            curves.append((label, np.array([float(r[column]) for r in rows])))
    if not curves:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.2, 4.2))
    for label, y in curves:
        ax.plot(np.arange(1, len(y) + 1), smooth(y, window), label=label)
    ax.set_xlabel("meta-training epoch")
    what = "training-task subtasks in order" if kitchen else "training-task success"
    ax.set_ylabel(f"{what}\n(mean of last {window} epochs)")
    ax.set_ylim(-0.02, 4.08 if kitchen else 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "meta_training.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = OneLineParser(prog="python -m benchmarks.report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", help="the output folder of python -m benchmarks.run")
    parser.add_argument("--window", type=positive_int, default=10, help="episodes each run's score is smoothed over (default 10)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the bootstrap (default 0)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if not out.is_dir():
        print(f"benchmarks.report: error: no folder {out}", file=sys.stderr)
        return 2
    try:
        runs = load_runs(out)
    except ValueError as err:
        print(f"benchmarks.report: error: {err}", file=sys.stderr)
        return 2
    if not runs:
        print(f"benchmarks.report: error: no finished trial with an episodes.csv under {out}", file=sys.stderr)
        return 2
    stale = stale_stages(out)
    if stale:
        print(f"ignoring {len(stale)} stage folder(s) of an earlier plan (the suite or a preset changed since): " + ", ".join(stale))
    domain = runs[0]["domain"]
    write_tidy(runs, out / "results_tidy.csv")
    table = markdown_table(summarise(runs, args.window, args.seed), domain, args.window)
    (out / "results.md").write_text(table)
    written = [out / "results_tidy.csv", out / "results.md", *plot_curves(runs, domain, args.window, out)]
    for extra in (plot_trajectories(runs, out), plot_meta_training(out, args.window)):
        if extra:
            written.append(extra)
    print(table)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _main(argv: Optional[Sequence[str]] = None) -> int:
    try:
        return main(argv)
    except OSError as err:  # a full or read-only disk while writing the tables and plots
        from dcmrl_envs.argtypes import describe_os_error

        print(f"benchmarks.report: error: {describe_os_error(err)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(_main())
