"""The report's plots: curves with the papers' levels, performance profiles, P(X > Y), maze trajectories, meta-training."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional

import numpy as np

from benchmarks.report.files import MetaStage
from benchmarks.stages import RUN
from dcmrl_agent import methods as registry
from dcmrl_agent import stats
from dcmrl_agent.scoring import matrix_of
from dcmrl_agent.scoring import methods_of as _methods

TRAJECTORY_EPISODES = (20, 40, 100)


def paper_levels(domain: str) -> list[tuple[str, int, int, float, str]]:
    """``(label, first episode, last episode, level, colour)`` of every registered method's paper levels on
    ``domain`` (:class:`dcmrl_agent.methods.PaperLevel`), the methods by rank (SiMPL, SPiRL, SAC)."""
    specs = sorted(registry.list_methods(), key=lambda m: m.rank)
    return [(p.label, p.first, p.last, p.level, p.colour) for m in specs for p in m.paper_levels if p.domain == domain]


def _colours(methods: Sequence[str]) -> dict[str, Any]:
    from dcmrl_envs.maze.plot import pyplot

    cycle = pyplot().rcParams["axes.prop_cycle"].by_key()["color"]
    return {m: cycle[k % len(cycle)] for k, m in enumerate(methods)}


def _ylabel(domain: str, window: int) -> str:
    what = "subtasks completed in order" if domain == "kitchen" else "success"
    return f"{what}\n(mean of the last {window} episodes, conditioning left out)"


def plot_curves(runs: list[dict[str, Any]], domain: str, window: int, out: Path, seed: int = 0, reps: Optional[int] = None) -> list[Path]:
    """Mean score per episode from the first fine-tuning episode on, stratified-bootstrap 95% bands; the
    conditioning episodes' score as a band over their episodes; the papers' levels at their episodes."""
    from dcmrl_envs.maze.plot import pyplot

    plt = pyplot()
    kw = {"seed": seed, **({"reps": reps} if reps else {})}
    envs = sorted({r["env"] for r in runs})
    fig, axes = plt.subplots(1, len(envs), figsize=(6.4 * len(envs), 4.6), squeeze=False)
    methods = _methods(runs)
    colours = _colours(methods)
    for ax, env in zip(axes[0], envs):
        n_max = max(len(r["score"]) for r in runs if r["env"] == env)
        for method in methods:
            group = [r for r in runs if r["env"] == env and r["method"] == method]
            if not group:
                continue
            c = colours[method]
            n = min(len(r["score"]) for r in group)
            start = min(stats.first_finetuning_episode(r["conditioning"][:n]) for r in group)
            cond = [stats.conditioning_score(r["score"], r["conditioning"]) for r in group]
            m_cond = stats.score_matrix([r["task"] for r in group], cond)
            if m_cond is not None:
                point, low, high = stats.aggregate_estimates(m_cond, ("mean",), **kw)["mean"]
                last = max(int(r["conditioning"].sum()) for r in group)
                ax.fill_between([1, last], [low, low], [high, high], color=c, alpha=0.12, lw=0)
                ax.hlines(point, 1, last, colors=c, linestyles=":", lw=1.5, label=f"{method}: conditioning, episodes 1-{last}")
            if start > n:
                continue
            curves = [stats.window_scores(r["score"][:n], r["conditioning"][:n], window)[start - 1 :] for r in group]
            matrix = stats.score_matrix([r["task"] for r in group], curves, drop_nan=False)
            mean, low, high = stats.curve_estimates(matrix.values, **kw)  # type: ignore[union-attr]
            x = np.arange(start, n + 1)
            ax.plot(x, mean, color=c, label=f"{method} ({len(group)} runs)")
            ax.fill_between(x, low, high, color=c, alpha=0.2, lw=0)
        labelled: set[str] = set()
        for label, e0, e1, level, colour in paper_levels(domain):
            if e0 > n_max + 1:  # beyond this run's budget
                continue
            style = {"color": colour, "lw": 1.0}
            name = None if label in labelled else label
            labelled.add(label)
            if e0 == e1:
                ax.plot([e0], [level], marker="x", ms=7, linestyle="none", label=name, **style)
            else:
                ax.hlines(level, e0, min(e1, n_max), linestyles="--", label=name, **style)
        ax.set_xlim(0, n_max + 2)
        ax.set_title(env)
        ax.set_xlabel("target-task episode (conditioning included)")
        ax.set_ylabel(_ylabel(domain, window))
        ax.set_ylim(-0.05, 4.2 if domain == "kitchen" else 1.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    paths = [out / "curves.png", out / "curves.svg"]
    for p in paths:
        fig.savefig(p, dpi=110)
    plt.close(fig)
    return paths


def plot_profiles(runs: list[dict[str, Any]], domain: str, window: int, out: Path, seed: int = 0, reps: Optional[int] = None) -> Path:
    """Performance profiles at the final episode: the fraction of runs scoring above each tau (rliable)."""
    from dcmrl_envs.maze.plot import pyplot

    plt = pyplot()
    from rliable import plot_utils

    kw = {"seed": seed, **({"reps": reps} if reps else {})}
    envs = sorted({r["env"] for r in runs})
    top = 4.0 if domain == "kitchen" else 1.0
    taus = np.linspace(0.0, top, 81)
    colours = _colours(_methods(runs))
    fig, axes = plt.subplots(1, len(envs), figsize=(6.0 * len(envs), 4.2), squeeze=False)
    for ax, env in zip(axes[0], envs):
        matrices = {}
        for method in _methods(runs, env):
            m = matrix_of([r for r in runs if r["env"] == env and r["method"] == method], "final", window)
            if m is not None:
                matrices[method] = m.values
        profiles, cis = stats.performance_profiles(matrices, taus, **kw)
        plot_utils.plot_performance_profiles(
            profiles, taus, performance_profile_cis=cis, ax=ax, colors={m: colours[m] for m in profiles},
            xlabel=r"score $\tau$ at the final episode", ylabel=r"fraction of runs with score $> \tau$",
            labelsize="medium", ticklabelsize="small", legend=True, legendsize="small",
        )
        ax.set_title(env)
    fig.tight_layout()
    path = out / "profiles.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_improvement(pois: list[dict[str, Any]], out: Path) -> Optional[Path]:
    """P(X > Y) with its interval for every pair, one panel per (target env, episode)."""
    if not pois:
        return None
    from dcmrl_envs.maze.plot import pyplot

    plt = pyplot()
    from rliable import plot_utils

    panels = list(dict.fromkeys((p["env"], p["at"]) for p in pois))
    pairs = max(sum(1 for p in pois if (p["env"], p["at"]) == k) for k in panels)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.0 * len(panels), 0.5 * pairs + 1.6), squeeze=False)
    for ax, (env, at) in zip(axes[0], panels):
        chosen = [p for p in pois if (p["env"], p["at"]) == (env, at)]
        point = {f"{p['x']},{p['y']}": p["value"][0] for p in chosen}
        interval = {f"{p['x']},{p['y']}": np.array(p["value"][1:]) for p in chosen}
        plot_utils.plot_probability_of_improvement(point, interval, ax=ax, xticks=[0.0, 0.25, 0.5, 0.75, 1.0],
                                                   labelsize="medium", ticklabelsize="small", ylabel_x_coordinate=0.08)
        ax.axvline(0.5, color="gray", lw=0.8, ls="--")
        ax.set_xlim(0.0, 1.0)
        ax.set_title(f"{env}, {'final episode' if at == 'final' else 'episode ' + at[2:]}", fontsize=9, pad=18)
    fig.tight_layout()
    path = out / "improvement.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_trajectories(runs: list[dict[str, Any]], out: Path) -> Optional[Path]:
    """Maze: positions of the episodes 20, 40, 100 of one run per method that saved trajectories."""
    from dcmrl_envs.maze.layout import paper_layout
    from dcmrl_envs.maze.plot import draw_layout, pyplot

    picked = {}
    for r in runs:
        if r["folder"] is None:
            continue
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


#: the meta-training plot's panels: (title, progress.csv columns drawn (solid, then dashed), y range or None)
META_PANELS = (
    ("training-task score, all episodes", ("train",), "score"),
    ("posterior mode (solid) vs prior mode (dashed)", ("posterior", "prior"), "score"),
    ("with a rewarded transition: posterior sets (solid), critic batches (dashed)",
     ("diag/rewarded_sets", "diag/rewarded_batches"), (-0.02, 1.02)),
    ("context probe: nearest-centroid accuracy", ("diag/probe_accuracy",), (-0.02, 1.02)),
    ("encoder KL to N(0, I) (mean over tasks)", ("diag/encoder_kl_mean",), None),
)


def plot_meta_training(stages: Sequence[MetaStage], window: int, dest: Path) -> Optional[Path]:
    """Meta-training curves of every meta stage (:func:`benchmarks.report.files.meta_progress` of a run folder,
    or :func:`~benchmarks.report.files.load_meta_progress` of a report), one line per stage, one
    panel per quantity of :data:`META_PANELS` that some stage logged: the training-task score
    (maze: success; kitchen: subtasks completed in order), posterior- against prior-mode score, and
    the context diagnostics (:mod:`dcmrl_agent.meta.diagnostics`; the probe's chance level 1 / tasks
    dotted). Scores are smoothed over ``window`` epochs. The picture goes to ``dest``."""
    from dcmrl_envs.maze.plot import pyplot

    lines = []
    kitchen = False
    for _, config, rows in stages:
        stage_kitchen = "kitchen" in str(config.get("env", "")).lower()
        kitchen = kitchen or stage_kitchen
        suffix = "return" if stage_kitchen else "success"
        label = config.get("_label") or f"{config['method']}, seed {config['seed']}"
        columns = {}
        for name in {c for _, cs, _ in META_PANELS for c in cs}:
            column = f"{name}_{suffix}" if "/" not in name else name
            if rows and column in rows[0]:
                values = np.array([float(r[column]) if r[column] not in ("", None) else np.nan for r in rows])
                columns[name] = values if "/" in name else stats.window_scores(values, None, window)
        lines.append((label, columns, config.get("_tasks")))
    panels = [p for p in META_PANELS if any(c in cols for _, cols, _ in lines for c in p[1])]
    if not panels:
        return None
    plt = pyplot()
    ncols = min(3, len(panels))
    nrows = -(-len(panels) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 3.6 * nrows), squeeze=False)
    colours = _colours([label for label, _, _ in lines])
    what = "subtasks in order" if kitchen else "success"
    for ax, (title, names, ylim) in zip(axes.flat, panels):
        for label, columns, _ in lines:
            for style, name in zip(("-", "--"), names):
                if name in columns:
                    y = columns[name]
                    ax.plot(np.arange(1, len(y) + 1), y, style, color=colours[label], label=label if style == "-" else None)
        if names == ("diag/probe_accuracy",):
            for tasks in sorted({t for _, _, t in lines if t}):
                ax.axhline(1.0 / tasks, color="gray", linestyle=":", linewidth=1)
                ax.text(1, 1.0 / tasks + 0.01, f"chance (1/{tasks})", fontsize=7, color="gray")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("meta-training epoch")
        if ylim == "score":
            ax.set_ylabel(f"training-task {what}\n(mean of last {window} epochs)")
            ax.set_ylim(-0.02, 4.08 if kitchen else 1.02)
        elif ylim is not None:
            ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0.04 + 0.025 * ((len(labels) + 3) // 4), 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=8, frameon=False)
    path = dest / "meta_training.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

