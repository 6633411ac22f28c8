"""The report's discovery and I/O: the runner's finished trials and meta stages, the tidy and summary CSVs.

A trial counts when its stage folder (``trial/**/stage.json``) is in the runner's latest plan
(``plan.json``; folders of an earlier plan are named and ignored, an output folder without one is read
whole), has ``DONE.json`` and ``run/episodes.csv``. Each becomes a run as :mod:`dcmrl_agent.scoring`
takes it (episodes numbered from 1; kitchen scores the subtasks completed in order, maze success).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Hashable, Sequence
from pathlib import Path
from typing import Any, Optional, TypeVar

import numpy as np

from benchmarks.stages import DONE, PLAN, RUN, STAGE
from dcmrl_agent import methods as registry

TIDY_COLUMNS = ["method", "base_method", "env", "task", "seed", "meta_seed", "episode", "env_steps", "return", "success", "score", "conditioning"]
SUMMARY_COLUMNS = ["method", "env", "metric", "mean", "ci_low", "ci_high", "runs", "versus"]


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


def _truthy(value: str) -> float:
    return float(value in ("1", "True", "true", "1.0"))


def _meta_seeds(out: Path) -> dict[str, int]:
    """The seed of every meta-training stage under ``out``, by stage key (the folder name's last part)."""
    seeds = {}
    for stage_file in out.glob("meta/*/" + STAGE):
        config = json.loads(stage_file.read_text())
        if "seed" in config:
            seeds[stage_file.parent.name.rsplit("-", 1)[-1]] = int(config["seed"])
    return seeds


def _meta_seed_of(config: dict[str, Any], meta_seeds: dict[str, int]) -> Optional[int]:
    """The seed of the meta-training a trial adapted: its input stage (``inputs`` holds the stage keys)."""
    if not registry.is_meta(config.get("method")):
        return None
    found = [meta_seeds[k] for k in config.get("inputs", []) if k in meta_seeds]
    return found[0] if found else None


def domain_of(env: str) -> str:
    import dcmrl_envs

    return "kitchen" if env in dcmrl_envs.KITCHEN_IDS or "kitchen" in env.lower() else "maze"


def load_runs(out: Path) -> list[dict[str, Any]]:
    """Every finished trial of the latest plan: its stage config plus its per-episode arrays."""
    runs = []
    meta_seeds = _meta_seeds(out)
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
        # kitchen: subtasks credited in order (the return, in older files without the column); maze: success
        score_col = ("subtasks" if "subtasks" in rows[0] else "return") if domain == "kitchen" else "success"
        runs.append(
            {
                "method": config.get("name", config["method"]),
                "base_method": config["method"],
                "env": config["env"],
                "task": int(config["task"]),
                "seed": int(config["seed"]),
                "meta_seed": _meta_seed_of(config, meta_seeds),
                "meta_key": next((k for k in config.get("inputs", []) if k in meta_seeds), None),
                "domain": domain,
                "folder": folder,
                "episode": np.arange(1, len(rows) + 1),  # numbered from 1; the CSV counts from 0
                "env_steps": np.array([int(float(r["env_steps"])) for r in rows]),
                "return": np.array([float(r["return"]) for r in rows]),
                "success": np.array([_truthy(r["success"]) for r in rows]),
                "conditioning": np.array([int(float(r.get("conditioning", 0) or 0)) for r in rows]),
                "score": np.array([_truthy(r["success"]) if score_col == "success" else float(r[score_col]) for r in rows]),
            }
        )
    return runs


def load_tidy(path: Path, suite: Any = None) -> list[dict[str, Any]]:
    """The runs of a report's ``results_tidy.csv`` (rows of one run in episode order).

    The episodes of each run are numbered from 1 in file order (older files counted from 0). A
    ``meta_seed`` missing from the file is taken from ``suite`` (a :class:`benchmarks.suite.Suite`)
    when given.
    """
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no rows")
    missing = {"method", "env", "task", "seed", "episode", "score"} - set(rows[0])
    if missing:
        raise ValueError(f"{path}: missing column(s) {sorted(missing)}")
    grouped: dict[tuple, list[dict[str, str]]] = {}
    for r in rows:
        grouped.setdefault((r["method"], r["env"], int(r["task"]), int(r["seed"])), []).append(r)
    runs = []
    for (method, env, task, seed), group in grouped.items():
        group.sort(key=lambda r: int(r["episode"]))
        numbers = [int(r["episode"]) for r in group]
        if numbers != list(range(numbers[0], numbers[0] + len(numbers))) or numbers[0] not in (0, 1):
            raise ValueError(f"{path}: run {method}/{env}/task{task}-seed{seed}: episodes are not consecutive from 0 or 1")
        base = group[0].get("base_method") or method
        meta = group[0].get("meta_seed", "")
        if meta not in (None, ""):
            meta_seed: Optional[int] = int(meta)
        elif suite is not None and registry.is_meta(base):
            meta_seed = suite.meta_seed_of(seed)
        else:
            meta_seed = None
        runs.append(
            {
                "method": method,
                "base_method": base,
                "env": env,
                "task": task,
                "seed": seed,
                "meta_seed": meta_seed,
                "domain": domain_of(env),
                "folder": None,
                "episode": np.arange(1, len(group) + 1),
                "env_steps": np.array([int(float(r.get("env_steps", 0) or 0)) for r in group]),
                "return": np.array([float(r.get("return", "nan") or "nan") for r in group]),
                "success": np.array([_truthy(r.get("success", "0")) for r in group]),
                "conditioning": np.array([int(float(r.get("conditioning", 0) or 0)) for r in group]),
                "score": np.array([float(r["score"]) for r in group]),
            }
        )
    return runs


def write_tidy(runs: list[dict[str, Any]], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TIDY_COLUMNS)
        for r in runs:
            meta = "" if r.get("meta_seed") is None else r["meta_seed"]
            for k in range(len(r["episode"])):
                w.writerow([r["method"], r["base_method"], r["env"], r["task"], r["seed"], meta, r["episode"][k], r["env_steps"][k],
                            r["return"][k], int(r["success"][k]), r["score"][k], r["conditioning"][k]])



def csv_float(v: float) -> str:
    """A float for a CSV that is read back and rounded again: the shortest string that reads back as the
    same float. At fewer digits the reader rounds another number (a mean of 0.5049999... written as
    0.505 printed 0.51 in the docs' tables beside results.md's 0.50)."""
    return repr(float(v))


def write_summary(rows: list[dict[str, Any]], pois: list[dict[str, Any]], path: Path, levels: Sequence[dict[str, Any]] = ()) -> None:
    def num(v: float) -> str:
        return "" if not np.isfinite(v) else csv_float(v)

    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SUMMARY_COLUMNS)
        for r in rows:
            for metric, n in r["counts"].items():
                point, low, high = r[metric]
                w.writerow([r["method"], r["env"], metric, num(point), num(low), num(high), n, ""])
        for p in pois:
            point, low, high = p["value"]
            w.writerow([p["x"], p["env"], f"prob_improvement_{p['at']}", num(point), num(low), num(high), p["runs_x"], p["y"]])
        for lv in levels:
            point, low, high = lv["value"]
            w.writerow([lv["method"], lv["env"], lv["metric"], num(point), num(low), num(high), lv["runs"], ""])



#: one meta stage as the report reads it: ``(stage key, stage config, progress.csv rows)``
MetaStage = tuple[str, dict[str, Any], list[dict[str, str]]]

#: the columns ``meta_progress.csv`` puts before each stage's progress.csv columns
META_COLUMNS = ["meta_key", "method", "base_method", "meta_seed", "env", "tasks"]
META_PROGRESS = "meta_progress.csv"


def meta_progress(out: Path) -> list[MetaStage]:
    """``(stage key, stage config, progress.csv rows)`` of every meta stage of the run folder's plan that logged any
    (the config's ``_label``: the folder's ``NAME-seedS``; ``_tasks``: the run's number of meta-training tasks,
    where its ``config.json`` says)."""
    found = []
    for stage_file in [f / STAGE for f in _current(out, "meta/*/" + STAGE)]:
        progress = stage_file.parent / RUN / "progress.csv"
        if not progress.exists():
            continue
        with progress.open(newline="") as f:
            rows = list(csv.DictReader(f))
        if rows:
            config = json.loads(stage_file.read_text())
            config["_label"] = stage_file.parent.name.rsplit("-", 1)[0]  # NAME-seedS, the folder name less its key
            run_config = stage_file.parent / RUN / "config.json"
            if run_config.exists():  # the number of meta-training tasks (the probe's chance level is 1 / tasks)
                config["_tasks"] = len(json.loads(run_config.read_text()).get("task_ids", [])) or None
            found.append((stage_file.parent.name.rsplit("-", 1)[-1], config, rows))
    return found


def _stage_name(config: dict[str, Any]) -> str:
    """A meta stage's method name in the suite (``simpl-clip``): its label less ``-seedS``, else its method."""
    label = str(config.get("_label") or "")
    return label.rsplit("-seed", 1)[0] if "-seed" in label else str(config.get("name") or config["method"])


def write_meta_progress(stages: Sequence[MetaStage], path: Path) -> None:
    """Every meta stage's progress.csv in one file (``meta_progress.csv``): :data:`META_COLUMNS`, then the union
    of the stages' progress columns in first-seen order (empty where a stage did not log one).

    The report writes it beside ``results_tidy.csv`` so that a later report that adds another session's
    seeds (``--with-tidy``) keeps those seeds' meta-training levels and curves: run folders do not
    outlive a session on every machine, the committed report does."""
    columns: list[str] = []
    for _, _, rows in stages:
        columns += [c for c in rows[0] if c not in columns]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(META_COLUMNS + columns)
        for key, config, rows in stages:
            head = [key, _stage_name(config), config["method"], config.get("seed", ""), config.get("env", ""), config.get("_tasks") or ""]
            for r in rows:
                w.writerow(head + [r.get(c, "") for c in columns])


def load_meta_progress(path: Path) -> list[MetaStage]:
    """The meta stages of a ``meta_progress.csv`` (:func:`write_meta_progress`), as :func:`meta_progress` gives them."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if rows:
        missing = set(META_COLUMNS) - set(rows[0])
        if missing:
            raise ValueError(f"{path}: missing column(s) {sorted(missing)}")
    grouped: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        grouped.setdefault(r["meta_key"], []).append(r)
    found = []
    for key, group in grouped.items():
        first = group[0]
        config: dict[str, Any] = {"kind": "meta", "method": first["base_method"], "env": first["env"],
                                  "_label": f"{first['method']}-seed{first['meta_seed']}",
                                  "_tasks": int(first["tasks"]) if first["tasks"] else None}  # fmt: skip
        if first["meta_seed"] != "":
            config["seed"] = int(first["meta_seed"])
        found.append((key, config, [{c: v for c, v in r.items() if c not in META_COLUMNS} for r in group]))
    return found


_Item = TypeVar("_Item")


def merge_sources(sources: Sequence[tuple[str, Sequence[_Item]]], key: Callable[[_Item], Hashable],
                  describe: Callable[[_Item], str]) -> list[_Item]:
    """The items of every ``(name, items)`` source together, in order; a second item of the same ``key`` is a
    :class:`ValueError` ``"DESCRIBE is in both NAME and NAME"`` (the same result counted twice)."""
    seen: dict[Hashable, str] = {}
    merged: list[_Item] = []
    for name, items in sources:
        for item in items:
            k = key(item)
            if k in seen:
                raise ValueError(f"{describe(item)} is in both {seen[k]} and {name}")
            seen[k] = name
            merged.append(item)
    return merged


def merge_runs(sources: Sequence[tuple[str, Sequence[dict[str, Any]]]]) -> list[dict[str, Any]]:
    """The runs of every ``(name, runs)`` source together; a run (method, env, task, seed) found in two
    sources is a :class:`ValueError` naming both (the same trial reported twice would count twice)."""
    return merge_sources(sources, lambda r: (r["method"], r["env"], r["task"], r["seed"]),
                         lambda r: f"run {r['method']}/{r['env']}/task{r['task']}-seed{r['seed']}")


def merge_meta_stages(sources: Sequence[tuple[str, Sequence[MetaStage]]]) -> list[MetaStage]:
    """The meta stages of every ``(name, stages)`` source together; one meta-training (method and seed) in
    two sources is a :class:`ValueError` naming both (its levels would count twice)."""
    return merge_sources(sources, lambda st: (_stage_name(st[1]), st[1].get("seed")),
                         lambda st: f"the meta-training {_stage_name(st[1])}, seed {st[1].get('seed')}")


def link_meta_keys(runs: list[dict[str, Any]], stages: Sequence[MetaStage]) -> None:
    """Give each run read from a tidy file (no ``meta_key``) the key of the meta stage it adapted: the one of
    the same method name and meta seed, where ``stages`` has it."""
    keys = {(_stage_name(config), config.get("seed")): key for key, config, _ in stages}
    for run in runs:
        if run.get("meta_key") is None and run.get("meta_seed") is not None:
            run["meta_key"] = keys.get((run["method"], run["meta_seed"]))


def parse_tidy_source(spec: str) -> tuple[Path, Optional[dict[str, str]]]:
    """``PATH`` or ``PATH:NAME[=NEW][,NAME...]``: a ``results_tidy.csv`` and, after the colon, which of its methods
    to take (all without one), each under its own name or ``NEW``. :class:`ValueError` on an empty name."""
    path, sep, names = spec.rpartition(":")
    if not sep or "/" in names or not path:
        return Path(spec), None
    taken: dict[str, str] = {}
    for item in names.split(","):
        old, equals, new = item.partition("=")
        if not old.strip() or (equals and not new.strip()):
            raise ValueError(f"tidy source {spec!r}: {item!r} is not NAME or NAME=NEW (e.g. {path}:dcmrl-e300=dcmrl,spirl)")
        taken[old.strip()] = (new or old).strip()
    return Path(path), taken


def take_methods(runs: list[dict[str, Any]], stages: Sequence[MetaStage], taken: Optional[dict[str, str]],
                 source: str) -> tuple[list[dict[str, Any]], list[MetaStage]]:
    """The runs and meta stages of one tidy source whose method ``taken`` names, renamed as it says (all, unchanged,
    for ``None``). A name the source does not hold is a :class:`ValueError` listing those it does."""
    if taken is None:
        return runs, list(stages)
    held = sorted({r["method"] for r in runs})
    unknown = sorted(set(taken) - set(held))
    if unknown:
        raise ValueError(f"{source} has no method {', '.join(unknown)} (it has {', '.join(held)})")
    kept_runs = [{**r, "method": taken[r["method"]]} for r in runs if r["method"] in taken]
    kept_stages = []
    for key, config, rows in stages:
        name = _stage_name(config)
        if name in taken:
            kept_stages.append((key, {**config, "_label": f"{taken[name]}-seed{config.get('seed')}"}, rows))
    return kept_runs, kept_stages


def meta_training_levels(stages: Sequence[MetaStage], window: int) -> dict[str, dict[str, float]]:
    """Stage key of each meta stage (:func:`meta_progress`) -> its epochs run and the mean of the last
    ``window`` epochs' training-task score (``train``), and in posterior / prior mode where logged."""
    levels = {}
    for key, config, rows in stages:
        kitchen = "kitchen" in str(config.get("env", "")).lower()
        level = {"epochs": float(len(rows))}
        for mode in ("train", "posterior", "prior"):
            name = f"{mode}_{'return' if kitchen else 'success'}"
            values = [float(r[name]) for r in rows[-window:] if r.get(name) not in (None, "")]
            if values:
                level[mode] = float(np.mean(values))
        levels[key] = level
    return levels

