"""Ship finished runs inside the package as ``pretrained:NAME`` (state_dicts + JSON, a few MB).

    python scripts/export_pretrained.py --skills RUN --name maze-skills \\
        --meta dcmrl=RUN --meta simpl=RUN --prefix maze --command "python -m benchmarks.run maze-evidence ..."

A skills run keeps its model; a meta-training run keeps its agent (no optimiser, no buffers) and
its ``config.json`` names the exported skills as ``pretrained:NAME``. ``index.json`` records every
model with the command that produced it and the last row of its ``progress.csv``.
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
    keep = ("epoch", "step", "train_success", "prior_success", "posterior_success", "val_rec_mse", "val_prior_kl")
    size = sum(p.stat().st_size for p in out.iterdir())
    return {
        "name": name, "stage": record.get("stage"), "method": record.get("method"), "env": record.get("env"),
        "seed": record.get("seed"), "description": description, "command": command,
        "last_progress": {k: last[k] for k in keep if k in last}, "bytes": size,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--skills", required=True, type=Path, help="a pretrain-skills run directory")
    p.add_argument("--name", required=True, help="name of the exported skills, e.g. maze-skills")
    p.add_argument("--meta", action="append", default=[], help="METHOD=RUN, a meta-training run on those skills (repeatable)")
    p.add_argument("--prefix", default="maze", help="meta models are named PREFIX-METHOD (default maze)")
    p.add_argument("--command", required=True, help="the command that produced the runs (recorded)")
    args = p.parse_args(argv)
    models = {m["name"]: m for m in list_pretrained()}
    models[args.name] = _export(args.skills, args.name, ["model"], {}, "maze skills of the quick preset", args.command)
    for item in args.meta:
        method, _, run = item.partition("=")
        if not run:
            p.error(f"--meta must be METHOD=RUN, got {item!r}")
        name = f"{args.prefix}-{method}"
        desc = f"{method} meta-trained on {load_config_json(Path(run)).get('env')} (quick preset)"
        models[name] = _export(Path(run), name, ["agent", "epoch"], {"skills": f"pretrained:{args.name}"}, desc, args.command)
    INDEX.write_text(json.dumps({"models": sorted(models.values(), key=lambda m: m["name"])}, indent=2) + "\n")
    for m in models.values():
        print(f"{m['name']}: {m['bytes'] / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    torch.set_num_threads(1)
    sys.exit(main())
