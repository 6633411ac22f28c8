"""Same seeds, same numbers: smoke runs of every training stage against stored outputs.

The stored files under ``tests/agent/golden/`` were written by ``python tests/agent/test_golden.py``
(see :func:`write_golden`). A change that is meant to leave the numbers alone (a refactor, a
speed-up) must keep this test passing; a change that is meant to change them (a new default)
regenerates the files in the same commit and says so in its message.

Every stage runs through the ``dcmrl`` CLI only, so the test does not depend on module paths.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from pathlib import Path

import pytest
import torch

GOLDEN = Path(__file__).parent / "golden"
#: columns that measure wall time, not numbers the seed fixes
TIME_COLUMNS = {"time_s", "cpu_s", "wall_s", "seconds"}
#: tensors whose gradient is zero in exact arithmetic (softmax ignores a bias added to every key's
#: logit), so Adam moves them by normalised rounding noise, which differs between CPUs (measured: an
#: AMD EPYC and an Intel Xeon with AMX agree on every other tensor within 1e-5, on these to 2e-5)
NOISE_TENSORS = ("k_proj.bias",)
NOISE_REL_TOL = 1e-3


def _write_skills(out: Path) -> str:
    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, save_checkpoint, save_config_json
    from dcmrl_agent.common.config import skill_preset, to_dict
    from dcmrl_agent.common.nets import init_params_

    try:  # the package layout changed; the skill model's numbers did not
        from dcmrl_agent.skills.model import SkillModel
        from dcmrl_agent.skills.pretrain import STAGE
    except ImportError:  # pragma: no cover - the flat layout before
        from dcmrl_agent.skills.model import STAGE, SkillModel

    os.makedirs(out, exist_ok=True)
    cfg = skill_preset("smoke", "maze")
    save_config_json(out, {"stage": STAGE, "dataset_id": "none", "seed": 0, "config": to_dict(cfg)})
    model = init_params_(SkillModel(cfg), torch.Generator().manual_seed(0))
    save_checkpoint(os.path.join(out, CHECKPOINT_NAME), {"model": model.state_dict()})
    return str(out)


def run_stages(root: Path) -> dict[str, Path]:
    """Smoke DCMRL and SiMPL meta-training, adaptation of each, and a SPiRL baseline; returns the CSVs."""
    from dcmrl_agent.cli import main

    torch.set_num_threads(1)
    skills = _write_skills(root / "skills")
    common = ["--preset", "smoke", "--seed", "0", "--device", "cpu", "--no-progress"]
    outputs: dict[str, Path] = {}
    for method, command in (("dcmrl", ["meta-train"]), ("simpl", ["baseline", "simpl"])):
        meta = root / method
        assert main([*command, "--env", "DCMRLMaze-train10-v0", "--skills", skills, "--out", str(meta), *common]) == 0
        outputs[f"{method}_progress.csv"] = meta / "progress.csv"
        adapt = root / f"{method}-adapt"
        assert main(["adapt", "--meta", str(meta), "--env", "DCMRLMaze-target-v0", "--task", "0", "--out", str(adapt),
                     *common]) == 0  # fmt: skip
        outputs[f"{method}_adapt_episodes.csv"] = adapt / "episodes.csv"
    spirl = root / "spirl"
    assert main(["baseline", "spirl", "--env", "DCMRLMaze-target-v0", "--task", "0", "--skills", skills,
                 "--out", str(spirl), *common]) == 0  # fmt: skip
    outputs["spirl_episodes.csv"] = spirl / "episodes.csv"
    outputs["agents.csv"] = _agent_digest(root, ["dcmrl", "dcmrl-adapt", "simpl", "simpl-adapt", "spirl"])
    return outputs


def _agent_digest(root: Path, runs: list[str]) -> Path:
    """Per run and parameter tensor of the final agent: its sum and its sum of squares."""
    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, load_checkpoint

    path = root / "agents.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", "tensor", "sum", "sum_sq"])
        for run in runs:
            state = load_checkpoint(root / run / CHECKPOINT_NAME, ["agent"])["agent"]
            for key in sorted(state):
                t = state[key]
                if torch.is_tensor(t) and t.is_floating_point():
                    w.writerow([run, key, repr(float(t.double().sum())), repr(float(t.double().pow(2).sum()))])
    return path


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIME_COLUMNS} for row in csv.DictReader(f)]


def _close(a: str, b: str, rel_tol: float = 1e-5) -> bool:
    if a == b:
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    return (math.isnan(x) and math.isnan(y)) or math.isclose(x, y, rel_tol=rel_tol, abs_tol=1e-7)


@pytest.mark.slow
def test_smoke_runs_reproduce_the_stored_numbers(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    outputs = run_stages(tmp_path)
    for name, path in outputs.items():
        got, want = _rows(path), _rows(GOLDEN / name)
        assert len(got) == len(want), name
        assert list(got[0]) == list(want[0]), f"{name}: columns differ"
        for i, (g, w) in enumerate(zip(got, want)):
            tol = NOISE_REL_TOL if w.get("tensor", "").endswith(NOISE_TENSORS) else 1e-5
            bad = {k: (g[k], w[k]) for k in w if not _close(g[k], w[k], tol)}
            assert not bad, f"{name} row {i + 1}: (got, stored) {bad}"


def write_golden() -> None:
    """Regenerate the stored files (run from the repository root)."""
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MINARI_DATASETS_PATH"] = os.path.join(tmp, "minari")
        outputs = run_stages(Path(tmp))
        GOLDEN.mkdir(exist_ok=True)
        for name, path in outputs.items():
            shutil.copyfile(path, GOLDEN / name)
            print(f"wrote {GOLDEN / name}")


if __name__ == "__main__":
    sys.exit(write_golden())
