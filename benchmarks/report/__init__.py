"""The benchmark report: tables and plots of a runner's output folder, scored as the papers do.

    python -m benchmarks.report OUT            # see benchmarks.report.cli for every option

The package is split by concern:

    files.py       discovery and I/O: the plan's finished trials and meta stages, the tidy and summary CSVs
    markdown.py    results.md: the results, P(X > Y) and per-meta-seed tables
    tables.py      the docs' tables from a summary.csv and the generated blocks (python -m benchmarks.report.tables)
    plots.py       curves, performance profiles, P(X > Y), maze trajectories, meta-training curves
    provenance.py  MANIFEST.json
    cli.py         write_report and the command line

The scoring itself (windowed scores, stratified bootstrap, P(X > Y), the verdict rule) is
:mod:`dcmrl_agent.scoring`, importable from the installed package.
"""

from __future__ import annotations

from dcmrl_envs.lazy import lazy_names

#: the public names, by the module that defines them (imported on first use, so that
#: ``python -m benchmarks.report.tables`` runs its module only once)
_WHERE, __getattr__ = lazy_names(__name__, {
    "benchmarks.report.cli": ("main", "meta_level_rows", "write_report"),
    "benchmarks.report.files": ("load_meta_progress", "load_runs", "load_tidy", "meta_progress", "meta_training_levels",
                                "planned_stages", "stale_stages", "write_meta_progress", "write_summary", "write_tidy"),
    "dcmrl_agent.scoring": ("checkpoints", "improvements", "method_pairs", "per_meta_seed", "summarise", "verdict"),
})  # fmt: skip
__all__ = sorted(_WHERE)
