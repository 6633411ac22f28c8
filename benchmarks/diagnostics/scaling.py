"""The compute study's report: target-task success and context diagnostics against meta-training CPU-hours.

    python -m benchmarks.run maze-scaling --workers 2 --cpus-per-trial 1      # the runs (resumable)
    python -m benchmarks.diagnostics.scaling runs/benchmarks/maze-scaling --out docs/results/maze-scaling

Reads the runner's output folder of a study suite (``benchmarks/suites/maze-scaling.yaml``: every
method is a meta-learner, named ``FAMILY-SETTING``, one meta-training seed) and writes, into ``--out``:

- the ordinary report of :mod:`benchmarks.report` (``results.md``, ``summary.csv``, curves,
  ``meta_training.png`` with the context diagnostics);
- ``scaling.csv`` and ``scaling.md``: one row per method (family and setting): its meta-training's
  epochs, updates and CPU-hours (``progress.csv`` ``cpu_s``: the process CPU time of the
  meta-training, warm-up included; the adaptations are not counted), the end levels of the
  training-task success in posterior and prior mode and of the diagnostics (mean of the last
  ``--window`` epochs), and the target-task scores (conditioning, ep 30, ep 50, ep 100: mean over
  the trials with a 95% bootstrap interval, as :mod:`benchmarks.report` scores them);
- ``scaling.png``: target success at episode 30 and episode 100 against meta-training CPU-hours (log
  scale), one line per family, with the ``paper`` preset's projected cost marked.

``--with-csv FILE`` adds the rows of an earlier study's ``scaling.csv`` to the table and the plot (their
method marked with the file's folder name, a line of its own), so a follow-up study whose runs are gone can still be
read against the first one's points:

    python -m benchmarks.diagnostics.scaling runs/benchmarks/maze-epochs --out docs/results/maze-epochs \\
        --with-csv docs/results/maze-scaling/scaling.csv

The ``paper`` preset's cost is projected, not run: the reference's number of updates (1000 epochs
of ``int(256 * new high-level transitions / (30 * 1024))`` updates, with the new transitions per
epoch measured in these runs) times the CPU seconds per ``paper`` update measured by
``benchmarks/perf/bench_meta.py`` (``docs/benchmarks/bench_meta.json``, updates per CPU-second, one thread).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional

import numpy as np

from benchmarks.report import load_runs, meta_progress, summarise, write_report
from benchmarks.report.files import csv_float
from dcmrl_envs.argtypes import OneLineParser, positive_int

BENCH_META = Path(__file__).resolve().parents[2] / "docs" / "benchmarks" / "bench_meta.json"
#: the reference's meta-training (SiMPL's maze script): epochs, reuse rate, tasks x transitions per update
REFERENCE_EPOCHS, REFERENCE_REUSE, REFERENCE_BATCH = 1000, 256, 30 * 1024
SKILL_HORIZON = 10
TARGET_METRICS = ("conditioning", "ep30", "ep50", "ep100")
COLUMNS = [
    "family", "setting", "method", "settings", "epochs", "updates", "cpu_hours", "train_posterior", "train_prior",
    "rewarded_sets", "rewarded_batches", "probe_accuracy", "encoder_kl", "runs",
    *(f"{m}{part}" for m in TARGET_METRICS for part in ("", "_low", "_high")),
]  # fmt: skip


def family_of(config: dict[str, Any]) -> str:
    """The method a meta stage trains: ``dcmrl``, ``simpl`` or ``simpl-clip`` (SiMPL with the critic on the clipped skill)."""
    if config["method"] == "simpl" and "--critic-clips-skills" in config.get("args", []):
        return "simpl-clip"
    return str(config["method"])


def settings_of(args: Sequence[str]) -> str:
    """The stage's arguments as a short text: ``epochs 100, posterior_transitions=1024, ...``."""
    out, it = [], iter(args)
    for a in it:
        if a == "--epochs":
            out.append(f"epochs {next(it)}")
        elif a == "--set":
            out.append(next(it))
        elif a != "--critic-clips-skills":
            out.append(a.lstrip("-"))
    return ", ".join(out)


def _mean_last(rows: list[dict[str, str]], column: str, window: int) -> float:
    values = [float(r[column]) for r in rows[-window:] if r.get(column) not in (None, "")]
    values = [v for v in values if math.isfinite(v)]
    return float(np.mean(values)) if values else float("nan")


def paper_projection(runs_rows: list[list[dict[str, str]]], bench: Path = BENCH_META) -> Optional[dict[str, float]]:
    """The ``paper`` preset's projected meta-training cost (CPU-hours), or ``None`` without the benchmark file."""
    if not bench.is_file() or not runs_rows:
        return None
    cases = json.loads(bench.read_text())["cases"]
    case = cases.get("new/paper/1") or next((v for k, v in cases.items() if k.endswith("paper/1")), None)
    if case is None:
        return None
    per_epoch = []  # new high-level transitions per epoch, from the low-level steps
    for rows in runs_rows:
        steps = [float(r["env_steps"]) for r in rows]
        if len(steps) > 1:
            per_epoch.append((steps[-1] - steps[0]) / (len(steps) - 1) / SKILL_HORIZON)
    if not per_epoch:
        return None
    new = float(np.mean(per_epoch))
    updates = REFERENCE_EPOCHS * int(REFERENCE_REUSE * new / REFERENCE_BATCH)
    cpu_s = 1.0 / float(case["updates_per_cpu_s_median"])
    return {"new_transitions_per_epoch": new, "updates": float(updates), "cpu_s_per_update": cpu_s,
            "wall_s_per_update": float(case["ms_per_update"]) / 1000, "cpu_hours": updates * cpu_s / 3600}  # fmt: skip


def study_rows(out: Path, window: int, seed: int = 0, reps: Optional[int] = None) -> tuple[list[dict[str, Any]], list[list[dict[str, str]]]]:
    """One row per method of the study (see the module docstring), and every meta stage's progress rows."""
    runs = load_runs(out)
    target = {r["method"]: r for r in summarise(runs, window, seed, reps)} if runs else {}
    meta_of = {r["method"]: r["meta_key"] for r in runs}
    stages = {key: (config, rows) for key, config, rows in meta_progress(out)}
    plan = json.loads((out / "suite.json").read_text()) if (out / "suite.json").is_file() else {}
    names = [m["name"] if isinstance(m, dict) else m for m in plan.get("methods", [])] or sorted(meta_of)
    found = []
    for name in names:
        key = meta_of.get(name)
        if key is None:  # not adapted yet: its meta-training, if any, by its folder name (meta/NAME-seedS-KEY)
            key = next((k for k in stages if any((out / "meta").glob(f"{name}-seed*-{k}"))), None)
        if key not in stages:
            continue
        config, rows = stages[key]
        family = family_of(config)
        row: dict[str, Any] = {
            "family": family, "method": name, "setting": name[len(family) + 1 :] if name.startswith(family + "-") else name,
            "settings": settings_of(config.get("args", [])), "epochs": len(rows), "updates": int(float(rows[-1]["updates"])),
            "cpu_hours": float(rows[-1].get("cpu_s") or rows[-1]["time_s"]) / 3600,
            "train_posterior": _mean_last(rows, "posterior_success", window), "train_prior": _mean_last(rows, "prior_success", window),
            "rewarded_sets": _mean_last(rows, "diag/rewarded_sets", window),
            "rewarded_batches": _mean_last(rows, "diag/rewarded_batches", window), "probe_accuracy": _mean_last(rows, "diag/probe_accuracy", window),
            "encoder_kl": _mean_last(rows, "diag/encoder_kl_mean", window), "runs": 0,
        }  # fmt: skip
        t = target.get(name)
        if t is not None:
            row["runs"] = t["runs"]
            for metric in TARGET_METRICS:
                cell = t.get(metric)
                if cell is not None:
                    row[metric], row[f"{metric}_low"], row[f"{metric}_high"] = cell
        found.append(row)
    return found, [rows for _, rows in stages.values()]


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``scaling.csv`` this module wrote, numbers as numbers, empty target cells left out."""
    ints, text = {"epochs", "updates", "runs"}, {"family", "setting", "method", "settings"}
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in ("family", "setting", "cpu_hours") if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path} is not a scaling.csv (no column {', '.join(missing)})")
        rows = []
        for raw in reader:
            row: dict[str, Any] = {}
            for k, v in raw.items():
                if k in text:
                    row[k] = v
                elif v not in (None, ""):
                    row[k] = int(float(v)) if k in ints else float(v)
                elif k not in TARGET_METRICS and not k.endswith(("_low", "_high")):
                    row[k] = float("nan")
            row["family"] = f"{row['family']} ({path.parent.name})"  # its own line in the plot
            rows.append(row)
    return rows


def _num(v: Any, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def markdown(rows: list[dict[str, Any]], paper: Optional[dict[str, float]], window: int, epochs_ran: dict[str, int]) -> str:
    lines = [
        "| method | setting | epochs | updates | CPU-h | train posterior / prior | rewarded sets / batches | probe acc. | encoder KL "
        "| runs | conditioning | ep 30 | ep 50 | ep 100 |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    def cell(r: dict[str, Any], m: str) -> str:
        return "—" if m not in r else f"{r[m]:.2f} [{_num(r[m + '_low'])}, {_num(r[m + '_high'])}]"

    for r in rows:
        lines.append(
            f"| {r['family']} | {r['setting']} | {r['epochs']} | {r['updates']} | {r['cpu_hours']:.2f} | "
            f"{_num(r['train_posterior'])} / {_num(r['train_prior'])} | {_num(r['rewarded_sets'])} / {_num(r['rewarded_batches'])} | "
            f"{_num(r['probe_accuracy'])} | "
            f"{_num(r['encoder_kl'], 1)} | {r['runs']} | " + " | ".join(cell(r, m) for m in TARGET_METRICS) + " |"
        )
    notes = [
        "",
        f"*Meta-training columns: the last {window} epochs' mean (training-task success of posterior- and prior-mode "
        "episodes; the shares of posterior sets and of actor-critic task batches with a rewarded transition; the nearest-centroid probe's accuracy, chance "
        "1/40; the encoder's KL to N(0, I), mean over tasks). CPU-h: the meta-training's process CPU time (adaptation not "
        "counted). Target columns: success on the 10 target tasks, one trial each (adaptation seed 0), mean with a 95% "
        "bootstrap interval over the tasks; a score at episode K is the mean over episodes K-9..K after conditioning.*",
        "",
        "Settings: " + "; ".join(f"**{r['setting']}** ({r['family']}): {r['settings']}" for r in rows) + ".",
    ]
    unfinished = [f"{m} ({n} epochs so far)" for m, n in epochs_ran.items() if n]
    if unfinished:
        notes += ["", "Meta-trainings still running when this report was written: " + ", ".join(unfinished) + "."]
    if paper:
        notes += [
            "",
            f"The `paper` preset, projected: {paper['updates']:.0f} updates (1000 epochs; "
            f"{paper['new_transitions_per_epoch']:.0f} new high-level transitions an epoch as measured here, reuse 256, "
            f"30 x 1024 transitions per update) x {paper['cpu_s_per_update']:.1f} CPU-s per update "
            f"(bench_meta, one thread) = **{paper['cpu_hours']:.0f} CPU-hours** "
            f"({paper['updates'] * paper['wall_s_per_update'] / 3600:.0f} h at the {paper['wall_s_per_update']:.1f} s wall "
            "time per update measured on a shared core).",
        ]
    return "\n".join(lines + notes) + "\n"


def plot(rows: list[dict[str, Any]], paper: Optional[dict[str, float]], path: Path) -> Optional[Path]:
    from dcmrl_envs.maze.plot import pyplot

    rows = [r for r in rows if "ep30" in r or "ep100" in r]
    if not rows:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    families = list(dict.fromkeys(r["family"] for r in rows))
    for k, family in enumerate(families):
        group = sorted((r for r in rows if r["family"] == family), key=lambda r: r["cpu_hours"])
        for metric, style, marker in (("ep30", "--", "o"), ("ep100", "-", "s")):
            pts = [r for r in group if metric in r]
            if not pts:
                continue
            x = np.array([r["cpu_hours"] for r in pts])
            y = np.array([r[metric] for r in pts])
            err = np.array([[r[metric] - r[f"{metric}_low"] for r in pts], [r[f"{metric}_high"] - r[metric] for r in pts]])
            ax.errorbar(x, y, yerr=np.nan_to_num(err), fmt=style + marker, color=cycle[k % len(cycle)], capsize=3,
                        label=f"{family}, ep {metric[2:]}", markerfacecolor="white" if metric == "ep30" else None)  # fmt: skip
            for r in pts:
                ax.annotate(r["setting"], (r["cpu_hours"], r[metric]), fontsize=6, xytext=(3, 3), textcoords="offset points")
    for level, metric in ((0.40, "ep 30"), (0.80, "ep 100")):
        ax.axhline(level, color="gray", linestyle=":", linewidth=1)
        ax.text(ax.get_xlim()[0], level + 0.01, f"aim at {metric}: {level:.2f}", fontsize=7, color="gray")
    ax.axvline(3.0, color="firebrick", linestyle=":", linewidth=1)
    ax.text(3.0, 0.02, " 3 CPU-h cap", fontsize=7, color="firebrick")
    if paper:
        ax.axvline(paper["cpu_hours"], color="black", linestyle="-.", linewidth=1)
        ax.text(paper["cpu_hours"], 0.5, f" paper preset\n (projected,\n {paper['cpu_hours']:.0f} CPU-h)", fontsize=7, ha="right")
    ax.set_xscale("log")
    ax.set_xlabel("meta-training CPU-hours (log scale)")
    ax.set_ylabel("target-task success (10 tasks)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = OneLineParser(prog="python -m benchmarks.diagnostics.scaling", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", help="the runner's output folder of the study (e.g. runs/benchmarks/maze-scaling)")
    parser.add_argument("--out", required=True, metavar="DIR", help="where the report goes (e.g. docs/results/maze-scaling)")
    parser.add_argument("--window", type=positive_int, default=10, help="episodes / epochs each score is averaged over (default 10)")
    parser.add_argument("--reps", type=positive_int, default=None, help="bootstrap resamples (default: rliable's)")
    parser.add_argument("--with-csv", action="append", default=[], metavar="FILE",
                        help="an earlier study's scaling.csv whose rows join the table and the plot (repeatable)")
    args = parser.parse_args(argv)
    earlier: list[dict[str, Any]] = []
    for path in map(Path, args.with_csv):
        if not path.is_file():
            print(f"benchmarks.diagnostics.scaling: error: --with-csv {path}: no such file", file=sys.stderr)
            return 2
        try:
            earlier += read_rows(path)
        except ValueError as err:
            print(f"benchmarks.diagnostics.scaling: error: --with-csv {err}", file=sys.stderr)
            return 2
    runs_dir, dest = Path(args.runs), Path(args.out)
    if not (runs_dir / "plan.json").is_file():
        print(f"benchmarks.diagnostics.scaling: error: {runs_dir} is not a runner's output folder (no plan.json)", file=sys.stderr)
        return 2
    dest.mkdir(parents=True, exist_ok=True)
    runs = load_runs(runs_dir)
    if runs:
        write_report(runs, dest, args.window, 0, args.reps, run_dir=runs_dir)
    rows, progress = study_rows(runs_dir, args.window, 0, args.reps)
    if not rows:
        print(f"benchmarks.diagnostics.scaling: error: no meta-training in {runs_dir} has logged an epoch yet", file=sys.stderr)
        return 1
    suite = json.loads((runs_dir / "suite.json").read_text()) if (runs_dir / "suite.json").is_file() else {}
    wanted = {}
    for m in suite.get("methods", []):
        if isinstance(m, dict):
            args_ = list(m.get("args", []))
            wanted[m["name"]] = int(args_[args_.index("--epochs") + 1]) if "--epochs" in args_ else None
    epochs_ran = {r["method"]: r["epochs"] for r in rows if wanted.get(r["method"]) and r["epochs"] < wanted[r["method"]]}
    paper = paper_projection(progress)
    with (dest / "scaling.csv").open("w", newline="") as f:  # this study's rows only: a later --with-csv reads them
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (csv_float(v) if isinstance(v, float) else v) for k, v in r.items()})
    (dest / "scaling.md").write_text(markdown(rows + earlier, paper, args.window, epochs_ran))
    plot(rows + earlier, paper, dest / "scaling.png")
    from benchmarks.report.provenance import build_manifest, write_manifest

    manifest = build_manifest(list(sys.argv[1:] if argv is None else argv), suite.get("name"), runs_dir,
                              prog="benchmarks.diagnostics.scaling")
    write_manifest(dest, manifest)
    print((dest / "scaling.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
