"""Markdown tables from a report's ``summary.csv``, and the generated blocks of the docs.

    python -m benchmarks.report --markdown docs/results/maze-evidence/summary.csv            # the results table
    python -m benchmarks.report --markdown docs/results/maze-evidence/summary.csv --table improvement
    python -m benchmarks.report.tables README.md docs/results/*/README.md      # rewrite every generated block
    python -m benchmarks.report.tables --check README.md ...                   # exit 1 when a block is out of date

A generated block in a Markdown file is::

    <!-- table:SUITE[:KIND] -->
    ...
    <!-- /table -->

``SUITE`` names ``docs/results/SUITE/summary.csv``; ``KIND`` is ``results`` (default: one row per
method, the mean over runs with its 95% stratified bootstrap interval at each checkpoint the budget
reaches, the final window and the IQM of the final window) or ``improvement`` (P(X > Y) of every pair
with its interval, and the report's verdict). The text between the markers is replaced; nothing in
the docs' result tables is typed by hand.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Optional

from dcmrl_agent import methods as registry
from dcmrl_agent.scoring import verdict

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "docs" / "results"
KINDS = ("results", "improvement")
#: how the docs name the suites' variants (a registered method by its registry label: :func:`name`)
VARIANT_NAMES = {
    "simpl-clip": "SiMPL + critic clip", "simpl-clip-goal": "SiMPL + clip + goal forcing", "sac-scratch": "SAC from scratch",
    "dcmrl-e200": "DCMRL, 200 epochs", "simpl-clip-e200": "SiMPL + clip, 200 epochs", "dcmrl-e300": "DCMRL, 300 epochs",
}  # fmt: skip
BLOCK = re.compile(r"(<!-- table:(?P<suite>[A-Za-z0-9_.-]+?)(?::(?P<kind>[a-z]+))? -->\n)(?P<body>.*?)(<!-- /table -->)", re.S)

Cell = tuple[float, float, float]


def _num(text: str) -> float:
    return float(text) if text.strip() else math.nan


def read_summary(path: Path) -> list[dict[str, str]]:
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def _cell(row: dict[str, str]) -> Cell:
    return _num(row["mean"]), _num(row["ci_low"]), _num(row["ci_high"])


def fmt(cell: Optional[Cell]) -> str:
    """``mean [low, high]``; the mean alone without an interval; ``—`` for no value."""
    if cell is None or not math.isfinite(cell[0]):
        return "—"
    point, low, high = cell
    if not (math.isfinite(low) and math.isfinite(high)):
        return f"{point:.2f}"
    return f"{point:.2f} [{low:.2f}, {high:.2f}]"


def name(method: str) -> str:
    """How the docs name ``method``: its registry label, a variant's name, else ``method`` itself."""
    spec = registry.find(method)
    return spec.label if spec is not None else VARIANT_NAMES.get(method, method)


def results_table(path: Path) -> str:
    """One row per (env, method) in the file's order: runs, conditioning, ep K, final, IQM final."""
    rows = read_summary(path)
    by: dict[tuple[str, str], dict[str, dict[str, str]]] = {}
    for r in rows:
        if r["metric"].startswith("prob_improvement_") or r["metric"].startswith("train"):
            continue
        by.setdefault((r["env"], r["method"]), {})[r["metric"]] = r
    if not by:
        raise ValueError(f"{path}: no per-method rows")
    checkpoints = sorted({int(m[2:]) for d in by.values() for m in d if re.fullmatch(r"ep\d+", m)})
    # a checkpoint that is every method's final window says nothing the final column does not
    if checkpoints:
        last = f"ep{checkpoints[-1]}"
        if all(last in d and "final" in d and _cell(d[last]) == _cell(d["final"]) for d in by.values()):
            checkpoints = checkpoints[:-1]
            final_label = f"final (ep {last[2:]})"
        else:
            final_label = "final"
    else:
        final_label = "final"
    envs = list(dict.fromkeys(env for env, _ in by))
    show_env = len(envs) > 1
    head = (["target env"] if show_env else []) + ["method", "runs", "conditioning"] + [f"ep {k}" for k in checkpoints] + \
        [final_label, "IQM final"]
    lines = ["| " + " | ".join(head) + " |",
             "| " + " | ".join(["---"] * (2 if show_env else 1) + ["---:"] * (len(head) - (2 if show_env else 1))) + " |"]
    for (env, method), d in by.items():
        runs = d.get("final", next(iter(d.values())))["runs"]
        cells = [fmt(_cell(d[m])) if m in d else "—" for m in ["conditioning", *[f"ep{k}" for k in checkpoints], "final", "iqm_final"]]
        lines.append("| " + " | ".join(([env] if show_env else []) + [name(method), runs, *cells]) + " |")
    return "\n".join(lines) + "\n"


def improvement_table(path: Path) -> str:
    """P(X > Y) of every pair the report compared: at the final episode, at episode 50, and the verdict."""
    rows = [r for r in read_summary(path) if r["metric"].startswith("prob_improvement_")]
    if not rows:
        return "No pair was compared (one method, or no runs in common).\n"
    ats = list(dict.fromkeys(r["metric"][len("prob_improvement_"):] for r in rows))
    label = {a: "final" if a == "final" else f"ep {a[2:]}" for a in ats}
    envs = list(dict.fromkeys(r["env"] for r in rows))
    show_env = len(envs) > 1
    head = (["target env"] if show_env else []) + ["X", "Y"] + [f"P(X > Y), {label[a]}" for a in ats] + ["verdict (final)"]
    lines = ["| " + " | ".join(head) + " |",
             "| " + " | ".join(["---"] * (3 if show_env else 2) + ["---:"] * len(ats) + ["---"]) + " |"]
    pairs = list(dict.fromkeys((r["env"], r["method"], r["versus"]) for r in rows))
    for env, x, y in pairs:
        cell = {r["metric"][len("prob_improvement_"):]: _cell(r) for r in rows if (r["env"], r["method"], r["versus"]) == (env, x, y)}
        claim = verdict(name(x), name(y), cell["final"], short=True) if "final" in cell else "—"
        lines.append("| " + " | ".join(([env] if show_env else []) + [name(x), name(y)] + [fmt(cell.get(a)) for a in ats] + [claim]) + " |")
    return "\n".join(lines) + "\n"


def table(path: Path, kind: str = "results") -> str:
    if kind == "results":
        return results_table(path)
    if kind == "improvement":
        return improvement_table(path)
    raise ValueError(f"unknown table kind {kind!r} (one of {', '.join(KINDS)})")


def summary_of(suite: str, results: Path = RESULTS) -> Path:
    return results / suite / "summary.csv"


def render(text: str, results: Path = RESULTS) -> str:
    """``text`` with every generated block rewritten from its suite's summary.csv."""
    def sub(m: re.Match[str]) -> str:
        path = summary_of(m["suite"], results)
        if not path.is_file():
            raise ValueError(f"<!-- table:{m['suite']} -->: no file {path}")
        return m.group(1) + table(path, m["kind"] or "results") + m.group(5)

    return BLOCK.sub(sub, text)


def blocks(text: str) -> list[tuple[str, str, str]]:
    """``(suite, kind, body)`` of every generated block in ``text``."""
    return [(m["suite"], m["kind"] or "results", m["body"]) for m in BLOCK.finditer(text)]


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.report.tables", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="+", help="Markdown files with <!-- table:SUITE --> blocks")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 when a block differs from its summary.csv")
    args = parser.parse_args(argv)
    stale = []
    for f in map(Path, args.files):
        text = f.read_text()
        try:
            new = render(text)
        except ValueError as err:
            print(f"benchmarks.report.tables: error: {f}: {err}", file=sys.stderr)
            return 2
        if new != text:
            stale.append(f)
            if not args.check:
                f.write_text(new)
    for f in stale:
        print(f"{'out of date' if args.check else 'rewrote'}: {f}")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
