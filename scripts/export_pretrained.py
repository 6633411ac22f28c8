"""Ship finished runs inside the package as ``pretrained:NAME`` (state_dicts + JSON, a few MB).

    python scripts/export_pretrained.py --skills RUN --name maze-skills \\
        --meta dcmrl=RUN --meta simpl=RUN --prefix maze --command "python -m benchmarks.run maze-evidence ..."
    python scripts/export_pretrained.py --meta dcmrl=RUN --prefix maze --command "..."   # on shipped skills

A skills run keeps its model; a meta-training run keeps its agent (no optimiser, no buffers) and
its ``config.json`` names the exported skills as ``pretrained:NAME`` with the exported file's
SHA-256 (the meta run must have been trained on those skills: its recorded SHA-256 is checked
against the skills run's checkpoint). A meta run trained on shipped skills (``pretrained:NAME``)
keeps its record, checked against the shipped file. ``index.json`` records every model with the
command that produced it and the last row of its ``progress.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import torch

from dcmrl_agent.common.checkpoint import (
    CHECKPOINT_NAME,
    load_checkpoint,
    load_config_json,
    save_checkpoint,
    save_config_json,
)
from dcmrl_agent.pretrained import INDEX, ROOT, list_pretrained


def _last_progress(run: Path) -> dict[str, str]:
    path = run / "progress.csv"
    if not path.exists():
        return {}
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return rows[-1] if rows else {}


def _export(run: Path, name: str, keys: list[str], record_changes: dict, description: str, command: str) -> dict:
    record = load_config_json(run)
    state = load_checkpoint(run / CHECKPOINT_NAME, keys, map_location="cpu")
    out = ROOT / name
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out / CHECKPOINT_NAME, {k: state[k] for k in keys})
    save_config_json(out, {**record, **record_changes})
    last = _last_progress(run)
    keep = ("epoch", "step", "train_success", "prior_success", "posterior_success", "train_return", "prior_return",
            "posterior_return", "val_rec_mse", "val_prior_kl")
    size = sum(p.stat().st_size for p in out.iterdir())
    return {
        "name": name, "stage": record.get("stage"), "method": record.get("method"), "env": record.get("env"),
        "seed": record.get("seed"), "description": description, "command": command,
        "last_progress": {k: last[k] for k in keep if k in last}, "bytes": size,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from dcmrl_agent.common.checkpoint import file_digest
    from dcmrl_agent.pretrained import is_pretrained, resolve_run_dir

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--skills", type=Path, help="a pretrain-skills run directory (omit: the meta runs' skills are shipped)")
    p.add_argument("--name", help="name of the exported skills, e.g. maze-skills (with --skills)")
    p.add_argument("--meta", action="append", default=[], help="METHOD=RUN, a meta-training run on those skills (repeatable)")
    p.add_argument("--prefix", default="maze", help="models are named PREFIX-METHOD and described as PREFIX's (default maze)")
    p.add_argument("--note", default="quick preset", help="what the description says of the runs' settings (default: quick preset)")
    p.add_argument("--command", required=True, help="the command that produced the runs (recorded)")
    args = p.parse_args(argv)
    if (args.skills is None) != (args.name is None):
        p.error("--skills and --name go together")
    models = {m["name"]: m for m in list_pretrained()}
    skills_sha = None
    if args.skills is not None:
        source_sha = file_digest(args.skills / CHECKPOINT_NAME)
        models[args.name] = _export(args.skills, args.name, ["model"], {}, f"{args.prefix} skills ({args.note})", args.command)
        skills_sha = file_digest(ROOT / args.name / CHECKPOINT_NAME)
    for item in args.meta:
        method, _, run = item.partition("=")
        if not run:
            p.error(f"--meta must be METHOD=RUN, got {item!r}")
        record = load_config_json(Path(run))
        if args.skills is not None:
            if record.get("skills_sha256") != source_sha:
                p.error(f"--meta {run}: not meta-trained on the skills of --skills {args.skills} (their SHA-256 differ)")
            changes = {"skills": f"pretrained:{args.name}", "skills_sha256": skills_sha}
        else:
            skills = str(record.get("skills"))
            if not is_pretrained(skills):
                p.error(f"--meta {run}: trained on the skills in {skills}, which are not shipped; give --skills and --name")
            if record.get("skills_sha256") != file_digest(Path(resolve_run_dir(skills)) / CHECKPOINT_NAME):
                p.error(f"--meta {run}: its recorded skills SHA-256 is not that of the shipped {skills}")
            changes = {}
        name = f"{args.prefix}-{method}"
        desc = f"{method} meta-trained on {record.get('env')} ({args.note})"
        models[name] = _export(Path(run), name, ["agent", "epoch"], changes, desc, args.command)
    INDEX.write_text(json.dumps({"models": sorted(models.values(), key=lambda m: m["name"])}, indent=2) + "\n")
    for m in models.values():
        print(f"{m['name']}: {m['bytes'] / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    torch.set_num_threads(1)
    sys.exit(main())
