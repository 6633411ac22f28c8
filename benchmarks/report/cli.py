"""Tables and plots of a benchmark run, scored as the papers do.

    python -m benchmarks.report OUT                      # the runner's output folder
    python -m benchmarks.report --from-tidy OUT/results_tidy.csv [MORE.csv ...] --out DIR [--suite NAME]
    python -m benchmarks.report OUT --with-tidy docs/results/SUITE/results_tidy.csv   # add another session's seeds
    python -m benchmarks.report --markdown DIR/summary.csv [--table results|improvement]   # print a docs table

Reads every finished trial under ``OUT`` (``trial/**/stage.json`` with ``run/episodes.csv``) of the
runner's latest plan (``plan.json``; folders of an earlier plan are named and ignored; an output
folder without ``plan.json`` is read whole), or, with ``--from-tidy``, the runs of a report's own
``results_tidy.csv`` (the trajectories plot needs the run folders and is then not drawn; ``--suite``
fills a ``meta_seed`` column that an older tidy file lacks). A tidy file's meta-training curves come
with it from the ``meta_progress.csv`` beside it, where its report wrote one: run folders need not
outlive the session that made them, the committed report carries what later reports need.

**Scoring.** Episodes are numbered from 1, the meta-learners' conditioning episodes included. A
run's score at episode K is its mean score (maze: success; kitchen: subtasks completed in order)
over its *non-conditioning* episodes among K-9..K (``--window``); empty for a run with none there.
The conditioning episodes (contexts drawn from the prior) are scored apart, as ``conditioning``:
the papers log only the episodes after them (SiMPL's curves start at episode 21).

The scoring and statistics are :mod:`dcmrl_agent.scoring` (importable from the installed package,
to score another agent's runs the same way). **Statistics** (rliable, Agarwal et al. 2021; :mod:`dcmrl_agent.stats`): means, medians and
interquartile means (IQM) over runs with 95% *stratified* bootstrap intervals (target tasks are the
strata, runs are resampled within each task), the probability of improvement P(X > Y) of each pair
of methods with its interval, and performance profiles. Every bootstrap is seeded (``--seed``).

Writes into ``OUT`` (or ``--out``):

- ``results_tidy.csv``: one row per (method, env, task, seed, episode); ``episode`` from 1,
  ``conditioning`` 0/1, ``meta_seed`` the seed of the meta-training a meta-learner's trial adapted
  (empty for SAC and SPiRL);
- ``summary.csv``: ``method, env, metric, mean, ci_low, ci_high, runs, versus`` with the metrics
  ``conditioning``, ``ep30``, ``ep50``, ... (the checkpoints the budget reaches), ``final``,
  ``median_final``, ``iqm_final`` (``mean`` holds the point estimate of each), and
  ``prob_improvement_final`` / ``_ep30`` / ``_ep50`` (P(method > versus)); for meta-learners
  whose meta stages it has (the run folder's, or a tidy file's ``meta_progress.csv``), ``train_posterior`` / ``train_prior`` / ``train``: the meta-training's
  end level (training-task score over its last epochs, posterior-mode / prior-mode / all episodes;
  ``env`` = the meta-training env), the mean over meta-training seeds (``runs``) with a bootstrap
  interval over them;
- ``results.md``: the tables, and the meta-learners' scores per meta-training seed beside each
  meta-training's end level (training-task score over its last epochs);
- ``curves.png`` / ``curves.svg``: mean score per episode from the first fine-tuning episode on,
  with stratified-bootstrap 95% bands, the conditioning episodes' score as a shaded band over their
  episodes, and the levels the papers report at their episodes;
- ``profiles.png``: performance profiles at the final episode (fraction of runs above each score);
- ``improvement.png``: P(X > Y) with intervals, at the final episode and at episode 50;
- ``trajectories.png`` (maze, when trials saved ``run/trajectories.npz``): adaptation trajectories at
  episodes 20, 40 and 100, like the paper's qualitative figure;
- ``meta_training.png``: training-task success (kitchen: subtasks completed in order) over the
  meta-training epochs of each meta stage, with the context diagnostics;
- ``meta_progress.csv``: every meta stage's ``progress.csv`` in one file (``meta_key, method,
  base_method, meta_seed, env, tasks``, then the progress columns), read back with ``--with-tidy``;
- ``MANIFEST.json``: the report's provenance (commit, date, commands, suite file hash, presets,
  machine, GPU use, stage and CPU seconds; :mod:`benchmarks.report.provenance`).

``--markdown`` prints the docs' tables from a ``summary.csv`` (:mod:`benchmarks.report.tables`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional

from benchmarks.report.files import (
    META_PROGRESS,
    MetaStage,
    link_meta_keys,
    load_meta_progress,
    load_runs,
    load_tidy,
    merge_meta_stages,
    merge_runs,
    meta_progress,
    meta_training_levels,
    parse_tidy_source,
    planned_stages,
    stale_stages,
    take_methods,
    write_meta_progress,
    write_summary,
    write_tidy,
)
from benchmarks.report.markdown import markdown_report, per_seed_markdown
from benchmarks.report.plots import plot_curves, plot_improvement, plot_meta_training, plot_profiles, plot_trajectories
from dcmrl_agent import scoring, stats
from dcmrl_envs.argtypes import OneLineParser, positive_int
from dcmrl_envs.argtypes import seed as seed_arg


def meta_level_rows(runs: list[dict[str, Any]], stages: Sequence[MetaStage], window: int, seed: int = 0,
                    reps: Optional[int] = None) -> list[dict[str, Any]]:
    """The summary's ``train_posterior`` / ``train_prior`` / ``train`` rows of the meta stages ``stages``
    (:func:`dcmrl_agent.scoring.meta_level_rows`; the ``env`` column holds the meta-training env)."""
    envs = {key: str(config.get("env", "")) for key, config, _ in stages}
    return scoring.meta_level_rows(runs, meta_training_levels(stages, window), envs, seed, reps)


def write_report(runs: list[dict[str, Any]], out: Path, window: int = 10, seed: int = 0, reps: Optional[int] = None,
                 run_dir: Optional[Path] = None, meta: Optional[Sequence[MetaStage]] = None) -> tuple[str, list[Path]]:
    """Every file of the report into ``out``; ``run_dir`` (the runner's folder) adds the plots that need it.

    ``meta`` are the meta stages whose levels and curves the report shows (default: those of ``run_dir``);
    they are also written to ``meta_progress.csv``, which ``--with-tidy`` reads back."""
    domain = runs[0]["domain"]
    out.mkdir(parents=True, exist_ok=True)
    stages = list(meta if meta is not None else (meta_progress(run_dir) if run_dir is not None else ()))
    link_meta_keys(runs, stages)
    write_tidy(runs, out / "results_tidy.csv")
    rows = scoring.summarise(runs, window, seed, reps)
    pois = scoring.improvements(runs, window, seed, reps)
    write_summary(rows, pois, out / "summary.csv", meta_level_rows(runs, stages, window, seed, reps))
    table = markdown_report(rows, pois, domain, window, scoring.checkpoints(runs))
    table += per_seed_markdown(scoring.per_meta_seed(runs, window, seed, reps), meta_training_levels(stages, window), window)
    (out / "results.md").write_text(table)
    written = [out / "results_tidy.csv", out / "summary.csv", out / "results.md", *plot_curves(runs, domain, window, out, seed, reps),
               plot_profiles(runs, domain, window, out, seed, reps)]
    extras = [plot_improvement(pois, out)]
    if run_dir is not None:
        extras.append(plot_trajectories(runs, out))
    if stages:
        write_meta_progress(stages, out / META_PROGRESS)
        extras += [out / META_PROGRESS, plot_meta_training(stages, window, out)]
    written += [p for p in extras if p]
    return table, written


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = OneLineParser(prog="python -m benchmarks.report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", nargs="?", help="the output folder of python -m benchmarks.run")
    parser.add_argument("--from-tidy", metavar="CSV", nargs="+", default=None,
                        help="rebuild the report from results_tidy.csv files instead (several: their runs together)")
    parser.add_argument("--with-tidy", metavar="CSV[:NAME[=NEW],...]", nargs="+", default=(),
                        help="add the runs of earlier reports' results_tidy.csv files to those of OUT (e.g. other "
                             "seeds run in another session); a run in two sources is refused. After a colon, take only "
                             "these methods of the file, NAME=NEW renamed (a method of another suite that is this "
                             "suite's stage in effect, e.g. maze-epochs/results_tidy.csv:dcmrl-e300=dcmrl)")
    parser.add_argument("--out", dest="dest", metavar="DIR", default=None,
                        help="where the report goes (default: OUT, or the folder of --from-tidy's file)")
    parser.add_argument("--suite", default=None, help="with --from-tidy: the suite, to fill a missing meta_seed column")
    parser.add_argument("--window", type=positive_int, default=10, help="episodes each run's score is smoothed over (default 10)")
    parser.add_argument("--seed", type=seed_arg, default=0, help="seed of every bootstrap (default 0)")
    parser.add_argument("--reps", type=positive_int, default=None,
                        help=f"bootstrap replications (default {stats.REPS} for the table, {stats.POI_REPS} for P(X > Y), "
                             f"{stats.CURVE_REPS} for curves and profiles)")
    parser.add_argument("--run-command", default=None, metavar="CMD", help="the runner's command line, recorded in MANIFEST.json")
    parser.add_argument("--markdown", metavar="CSV", default=None, help="print the docs' table of a summary.csv and exit")
    parser.add_argument("--table", choices=("results", "improvement"), default="results", help="with --markdown: which table")
    args = parser.parse_args(argv)
    if args.markdown is not None:
        from benchmarks.report.tables import table as markdown_table

        try:
            print(markdown_table(Path(args.markdown), args.table), end="")
        except (OSError, ValueError, KeyError) as err:
            print(f"benchmarks.report: error: {args.markdown}: {err}", file=sys.stderr)
            return 2
        return 0
    if (args.out is None) == (args.from_tidy is None):
        print("benchmarks.report: error: give either a run folder OUT or --from-tidy CSV", file=sys.stderr)
        return 2
    try:
        sources = [parse_tidy_source(t) for t in [*(args.from_tidy or []), *args.with_tidy]]
        tidies = [t for t, _ in sources]
        for tidy in tidies:
            if not tidy.is_file():
                print(f"benchmarks.report: error: no file {tidy}", file=sys.stderr)
                return 2
        suite = None
        if args.suite:
            from benchmarks.suite import load_suite

            suite = load_suite(args.suite)
        if args.from_tidy:
            runs, run_dir = [], None
            dest = Path(args.dest) if args.dest else tidies[0].parent
        else:
            run_dir = Path(args.out)
            if not run_dir.is_dir():
                print(f"benchmarks.report: error: no folder {run_dir}", file=sys.stderr)
                return 2
            runs = load_runs(run_dir)
            dest = Path(args.dest) if args.dest else run_dir
        run_sources = [(str(run_dir), runs)] if run_dir is not None else []
        meta_sources = [(str(run_dir), meta_progress(run_dir))] if run_dir is not None else []
        for tidy, taken in sources:
            # the meta-training curves of each tidy file's report (its meta_progress.csv, where it wrote one)
            progress = tidy.parent / META_PROGRESS
            stages = load_meta_progress(progress) if progress.is_file() else []
            tidy_runs, tidy_stages = take_methods(load_tidy(tidy, suite), stages, taken, str(tidy))
            run_sources.append((str(tidy), tidy_runs))
            meta_sources.append((str(progress), tidy_stages))
        runs = merge_runs(run_sources)
        meta = merge_meta_stages(meta_sources)
    except ValueError as err:
        print(f"benchmarks.report: error: {err}", file=sys.stderr)
        return 2
    if not runs:
        print(f"benchmarks.report: error: no finished trial with an episodes.csv under {args.out}", file=sys.stderr)
        return 2
    if run_dir is not None:
        stale = stale_stages(run_dir)
        if stale:
            print(f"ignoring {len(stale)} stage folder(s) of an earlier plan (the suite or a preset changed since): " + ", ".join(stale))
    if len({r["domain"] for r in runs}) > 1:
        print("benchmarks.report: error: the runs mix maze and kitchen envs", file=sys.stderr)
        return 2
    table, written = write_report(runs, dest, args.window, args.seed, args.reps, run_dir, meta)
    from benchmarks.report.provenance import build_manifest, write_manifest

    manifest = build_manifest(list(sys.argv[1:] if argv is None else argv), args.suite, run_dir,
                              planned_stages(run_dir) if run_dir is not None else None, args.run_command)
    written.append(write_manifest(dest, manifest))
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
