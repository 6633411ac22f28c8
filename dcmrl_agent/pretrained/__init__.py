"""Pretrained models shipped inside the package: run directories addressed as ``pretrained:NAME``.

Every command and loader that takes a run directory (``--skills``, ``--meta``, ``load_skill_model``,
``load_meta_agent``) also takes ``pretrained:NAME``; ``dcmrl pretrained list`` shows what ships.
Each model is an ordinary run directory (``config.json`` + a ``checkpoint.pt`` of state_dicts,
stripped of optimiser and buffers) made by the project's own pipeline; ``index.json`` records, per
model, what it is, the command that produced it and the measured numbers. The records name their
inputs as ``pretrained:NAME`` too, so a pretrained meta-learner finds its pretrained skills.
``scripts/export_pretrained.py`` writes them from finished runs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

PREFIX = "pretrained:"
ROOT = Path(__file__).parent
INDEX = ROOT / "index.json"


def is_pretrained(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` names a shipped model (``pretrained:NAME``)."""
    return isinstance(path, str) and path.startswith(PREFIX)


def list_pretrained() -> list[dict[str, Any]]:
    """The shipped models: one entry per model, as recorded in ``index.json`` (name first)."""
    if not INDEX.exists():
        return []
    return list(json.loads(INDEX.read_text()).get("models", []))


def resolve_run_dir(path: str | os.PathLike[str]) -> str:
    """``path`` itself, or the package folder of ``pretrained:NAME``.

    Raises:
        FileNotFoundError: an unknown name (the message lists the shipped ones).
    """
    if not is_pretrained(path):
        return os.fspath(path)
    name = str(path)[len(PREFIX) :]
    folder = ROOT / name
    if not name or "/" in name or not (folder / "config.json").exists():
        known = ", ".join(m["name"] for m in list_pretrained()) or "none"
        raise FileNotFoundError(f"no pretrained model {name!r}; shipped: {known} (see `dcmrl pretrained list`)")
    return str(folder)


def run_dir_label(path: str | os.PathLike[str]) -> str:
    """How a run directory is recorded in another run's ``config.json``: ``pretrained:NAME`` verbatim
    (portable across installs), otherwise its absolute path."""
    return str(path) if is_pretrained(path) else os.path.abspath(os.fspath(path))
