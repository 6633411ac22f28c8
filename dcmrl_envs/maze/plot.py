"""Pictures of maze layouts, task families and trajectories (matplotlib; ``pip install dcmrl[viz]``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np

from dcmrl_envs.maze.families import family_goals, paper_start, paper_success_radius

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: colours per family: meta-training families blue/green, target families red/orange
FAMILY_COLOURS = {
    "train": "tab:blue",
    "train20": "tab:cyan",
    "train10": "tab:green",
    "target": "tab:red",
    "top-train": "tab:purple",
    "top-target": "tab:orange",
    "bottom-target": "tab:brown",
}


def pyplot():
    """Import matplotlib's pyplot with a non-interactive backend, or explain how to install it."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("plotting needs matplotlib: pip install 'dcmrl[viz]'") from err
    return plt


def save_figure(fig: Figure, out: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Lay ``fig`` out, save it as ``out`` (its folder made) and close it; returns ``out`` as a path."""
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    pyplot().close(fig)
    return out


def draw_layout(ax: Axes, layout: np.ndarray) -> None:
    """Draw walls (dark) and free cells (light) in the task frame: x (row) to the right, y (column) up.

    This is the orientation of the paper's figures, where the "top" goals have large y.
    """
    h, w = layout.shape
    ax.imshow(
        np.asarray(layout).T, cmap="Greys", vmin=0, vmax=1.6, origin="lower",
        extent=(-0.5, h - 0.5, -0.5, w - 0.5), interpolation="nearest",
    )
    ax.set_xlim(-0.5, h - 0.5)
    ax.set_ylim(-0.5, w - 0.5)
    ax.set_xlabel("x (row)")
    ax.set_ylabel("y (column)")
    ax.set_aspect("equal")


def draw_goals(
    ax: Axes,
    goals: Sequence[Sequence[float]],
    colour: str,
    label: str,
    radius: Optional[float] = None,
) -> None:
    """Draw goals as dots with their success discs (``radius``, default the paper's 1.0)."""
    from matplotlib.patches import Circle

    radius = paper_success_radius() if radius is None else radius
    for gx, gy in goals:
        ax.add_patch(Circle((gx, gy), radius, color=colour, alpha=0.18, lw=0))
    g = np.asarray(goals, dtype=float)
    ax.scatter(g[:, 0], g[:, 1], s=22, c=colour, label=f"{label} ({len(g)})", zorder=3, edgecolors="white", linewidths=0.5)


def draw_start(ax: Axes, start: Optional[Sequence[float]] = None) -> None:
    sx, sy = paper_start() if start is None else start
    ax.scatter([sx], [sy], marker="*", s=160, c="gold", edgecolors="black", zorder=4, label="start")


def plot_families(
    layout: np.ndarray,
    groups: Sequence[Sequence[str]],
    titles: Optional[Sequence[str]] = None,
    trajectories: Optional[dict[int, np.ndarray]] = None,
) -> Figure:
    """One panel per group of families, each family's goals in its own colour.

    Args:
        layout: the maze layout.
        groups: e.g. ``[["train", "target"], ["top-train", "top-target", "bottom-target"]]``.
        titles: one title per panel.
        trajectories: optional ``{panel index: (T, >=2) array of task-frame positions}`` to overlay.
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, len(groups), figsize=(5.2 * len(groups), 6.0), squeeze=False)
    for k, (ax, group) in enumerate(zip(axes[0], groups)):
        draw_layout(ax, layout)
        for name in group:
            draw_goals(ax, family_goals(name), FAMILY_COLOURS.get(name, "tab:gray"), name)
        if trajectories and k in trajectories:
            traj = np.asarray(trajectories[k])
            ax.plot(traj[:, 0], traj[:, 1], color="black", lw=1.2, label="episode", zorder=2)
        draw_start(ax)
        ax.set_title(titles[k] if titles else " vs ".join(group))
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=8, frameon=False)
    fig.tight_layout()
    return fig
