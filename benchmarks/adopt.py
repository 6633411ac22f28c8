"""Reuse finished stages made elsewhere in a suite's run folder.

    python -m benchmarks.adopt maze-evidence --out runs/benchmarks/maze-evidence \\
        --from runs/benchmarks/maze-epochs --run dcmrl:1=runs/longer/dcmrl-seed1     # says what it would do
    python -m benchmarks.adopt maze-evidence --out ... --from ... --run ... --apply   # does it

The runner's stage keys hash a suite's arguments as written, so ``--epochs 200`` in a method's
arguments and a preset of 200 epochs are two keys, and a meta-training continued exactly
(``dcmrl meta-train ... --resume --epochs N``: the checkpoint holds every RNG state, buffer and
optimiser, and nothing in a meta-training depends on its total epoch count) has no key at all,
although each is the planned stage's run. This copies such runs into the suite's folder ``--out``
under the planned stage's folder, with the planned ``stage.json``, once it has checked that they are:

- ``--from DIR`` (another runner's output folder): a finished stage whose configuration equals the
  planned one once a meta stage's ``--epochs N`` argument is read into its settings (a meta-learner's
  trial without the method's name and arguments, which went to its meta-training), and whose inputs
  are the planned stage's inputs or stages adopted in the same call;
- ``--run NAME:SEED=PATH`` (a meta-training's run folder, e.g. a continued copy): its ``progress.csv``
  has exactly the planned epochs, and its ``config.json`` records the planned method, environment,
  seed and skills digest and the very configuration the planned stage's command would run with (its
  ``--print-config``).

Sources are copied, never moved or changed; a stage already done in ``--out`` is left alone;
nothing is written without ``--apply``, which takes the runner's lock on ``--out`` (refused while a
runner writes it). Each adopted stage's ``DONE.json`` says where it came from. The exit status is 1
when a named run was refused (the others are still adopted), 2 on bad input. Then
``python -m benchmarks.run SUITE --out OUT`` runs what is still to do.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import os
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

from benchmarks.run import RUNNER_LOCK
from benchmarks.stages import DONE, RUN, STAGE, Stage, plan, stage_command, write_json_atomic
from benchmarks.suite import SuiteError, load_suite
from dcmrl_agent import methods as registry
from dcmrl_agent.common.locks import FolderLockedError, lock_folder
from dcmrl_envs.argtypes import OneLineParser


@dataclass(frozen=True)
class Adoption:
    """One planned stage and the finished folder that becomes it."""

    stage: Stage
    source: Path
    bare_run: bool  # a meta-training's run folder, not a stage folder


def effective(config: dict[str, Any]) -> dict[str, Any]:
    """A stage configuration as the stage runs it, without its inputs (see the module docstring)."""
    c = json.loads(json.dumps(config))
    c.pop("inputs", None)
    if c.get("kind") == "trial" and registry.get(c["method"]).family == "skill-meta":
        # its trial runs what its meta input says; its args went to the meta-training (stages.stage_command)
        c.pop("name", None)
        c.pop("args", None)
        return c
    args = list(c.get("args", []))
    if c.get("kind") == "meta" and "--epochs" in args:
        i = args.index("--epochs")
        c.setdefault("settings", {})["epochs"] = int(args[i + 1])
        del args[i : i + 2]
    if "args" in c:
        c["args"] = args
    return c


def _finished_stages(folders: Sequence[Path]) -> dict[str, list[tuple[Path, list[str]]]]:
    found: dict[str, list[tuple[Path, list[str]]]] = {}
    for root in folders:
        for path in sorted(root.glob("*/**/" + STAGE)):
            folder = path.parent
            if (folder / DONE).is_file():
                config = json.loads(path.read_text())
                found.setdefault(json.dumps(effective(config), sort_keys=True), []).append((folder, list(config.get("inputs", []))))
    return found


def planned_config(stage: Stage, input_dirs: dict[str, str]) -> dict[str, Any]:
    """The configuration the planned meta stage's command would run with (its ``--print-config``)."""
    from dcmrl_agent.cli import main as dcmrl_main

    prog, argv = stage_command(stage.config, "/nonexistent", input_dirs, threads=1)
    if prog != "dcmrl":
        raise ValueError(f"{stage.dir}: a {prog} stage has no --print-config")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = dcmrl_main([*argv, "--print-config"])
    if code != 0:
        raise ValueError(f"{stage.dir}: --print-config exited {code}")
    config = json.loads(out.getvalue())
    return {k: v for k, v in config.items() if k not in ("type", "preset")}


def check_run(stage: Stage, run: Path, input_dirs: dict[str, str]) -> Optional[str]:
    """Why the meta-training run folder ``run`` is not the planned meta stage's run, or ``None`` if it is.
    ``input_dirs``: the stage's inputs' folders by kind (``skills``), as the runner hands them over."""
    if not (run / "config.json").is_file() or not (run / "progress.csv").is_file():
        return f"{run}: not a meta-training run folder (no config.json and progress.csv)"
    with open(run / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    want = planned_config(stage, input_dirs)
    if len(rows) != want["epochs"] or not rows or int(float(rows[-1]["epoch"])) != want["epochs"]:
        return f"{run}: {len(rows)} epochs in progress.csv, the planned stage runs {want['epochs']}"
    record = json.loads((run / "config.json").read_text())
    for key in ("method", "env", "seed", "skills_sha256"):
        if key in stage.config and record.get(key) != stage.config[key]:
            return f"{run}: config.json records {key} {record.get(key)!r}, the planned stage {stage.config[key]!r}"
    got = record.get("config", {})
    differ = sorted(k for k in set(got) | set(want) if got.get(k) != want.get(k))
    if differ:
        return f"{run}: its configuration differs from the planned stage's in {', '.join(differ)}"
    return None


def find_adoptions(suite: str, out: Path, sources: Sequence[Path], runs: dict[tuple[str, int], Path]) -> tuple[list[Adoption], list[str]]:
    """What ``--apply`` would copy, in plan order, and why each named run that does not match was refused."""
    found = _finished_stages(sources)
    new_key: dict[str, str] = {}  # a source stage's key -> the planned key it becomes
    adoptions, refused = [], []
    stages = plan(load_suite(suite))
    by_key = {s.key: s for s in stages}
    for stage in stages:
        if (out / stage.dir / DONE).is_file():
            new_key[stage.key] = stage.key
            continue
        name_seed = next(((n, s) for (n, s) in runs if stage.kind == "meta" and stage.dir.startswith(f"meta/{n}-seed{s}-")), None)
        if name_seed is not None:
            reason = check_run(stage, runs[name_seed], {by_key[d].kind: str(out / by_key[d].dir) for d in stage.deps})
            if reason is None:
                adoptions.append(Adoption(stage, runs[name_seed], bare_run=True))
                new_key[stage.key] = stage.key
            else:
                refused.append(reason)
            continue
        for folder, inputs in found.get(json.dumps(effective(stage.config), sort_keys=True), []):
            if [new_key.get(k) for k in inputs] == list(stage.config.get("inputs", [])):
                adoptions.append(Adoption(stage, folder, bare_run=False))
                new_key[folder.name.rsplit("-", 1)[1]] = stage.key
                break
    return adoptions, refused


def apply(adoption: Adoption, out: Path) -> None:
    """Copy one source into place: a temporary folder renamed at the end, so a crash leaves no half stage."""
    dest = out / adoption.stage.dir
    if dest.exists():  # an unfinished stage of the runner's (no DONE): this replaces it
        shutil.rmtree(dest)
    tmp = dest.with_name(dest.name + ".adopting")
    shutil.rmtree(tmp, ignore_errors=True)
    if adoption.bare_run:
        shutil.copytree(adoption.source, tmp / RUN, symlinks=True)
        write_json_atomic(tmp / DONE, {"adopted": f"{adoption.source} (a meta-training run folder, checked against the planned stage)"})
    else:
        shutil.copytree(adoption.source, tmp, symlinks=True)
        done = json.loads((tmp / DONE).read_text() or "{}")
        write_json_atomic(tmp / DONE, {**done, "adopted_from": str(adoption.source)})
    write_json_atomic(tmp / STAGE, adoption.stage.config)
    tmp.rename(dest)


def _run_spec(text: str) -> tuple[tuple[str, int], Path]:
    spec, sep, path = text.partition("=")
    name, colon, seed = spec.rpartition(":")
    if not sep or not colon or not name or not seed.isdigit():
        raise argparse.ArgumentTypeError(f"expected NAME:SEED=PATH (e.g. dcmrl:1=runs/longer/dcmrl-seed1), got {text!r}")
    return (name, int(seed)), Path(path)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = OneLineParser(prog="python -m benchmarks.adopt", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("suite", help="the suite whose plan names the stages (a name under benchmarks/suites or a YAML path)")
    parser.add_argument("--out", required=True, type=Path, help="the suite's run folder (the runner's --out)")
    parser.add_argument("--from", dest="sources", action="append", default=[], type=Path, metavar="DIR",
                        help="another runner's output folder to take finished stages from (repeatable)")
    parser.add_argument("--run", dest="runs", action="append", default=[], type=_run_spec, metavar="NAME:SEED=PATH",
                        help="a meta-training run folder to become the meta stage of method NAME, meta seed SEED (repeatable)")
    parser.add_argument("--apply", action="store_true", help="copy them (without it: only say what would be copied)")
    args = parser.parse_args(argv)
    for folder in args.sources:
        if not folder.is_dir():
            print(f"benchmarks.adopt: error: --from {folder}: no such folder", file=sys.stderr)
            return 2
    for (name, seed), path in args.runs:
        if not path.is_dir():
            print(f"benchmarks.adopt: error: --run {name}:{seed}={path}: no such folder", file=sys.stderr)
            return 2
    try:
        adoptions, refused = find_adoptions(args.suite, args.out, args.sources, dict(args.runs))
    except (SuiteError, ValueError) as err:
        print(f"benchmarks.adopt: error: {err}", file=sys.stderr)
        return 2
    for reason in refused:
        print(f"refused: {reason}")
    lock = None
    if args.apply and adoptions:  # a runner replaces unfinished stage folders too: never both at once
        try:
            lock = lock_folder(args.out.parent, f".{args.out.name}{RUNNER_LOCK}")
        except FolderLockedError:
            print(f"benchmarks.adopt: error: --out {args.out}: a runner is writing it; stop it first", file=sys.stderr)
            return 2
    try:
        for a in adoptions:
            print(f"{'adopt' if args.apply else 'would adopt'} {a.source} -> {args.out / a.stage.dir}")
            if args.apply:
                apply(a, args.out)
    finally:
        if lock is not None:
            os.close(lock)
    print(f"{len(adoptions)} stage(s){'' if args.apply else ' (nothing written: --apply copies them)'}")
    return 1 if refused else 0


if __name__ == "__main__":
    raise SystemExit(main())
