"""The runner's stage keys do not move: a long study resumes from its stage folders, named by them.

``tests/stage_keys.json`` holds the stage folders (``KIND/NAME-KEY``) that :func:`benchmarks.stages.plan`
gave for ``maze-evidence`` and ``maze-scaling`` before the method registry (:mod:`dcmrl_agent.methods`)
replaced the runner's hand-kept method tuples, and for ``maze-epochs`` when it was added. A refactor of the runner, the registry or a preset that
changes one of them would make the study start those stages over: if a change is meant, say so in the
changelog and regenerate the file.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.stages import plan
from benchmarks.suite import load_suite

KEYS = json.loads((Path(__file__).parent / "stage_keys.json").read_text())


@pytest.mark.parametrize("suite", sorted(KEYS))
def test_stage_keys_unchanged(suite: str) -> None:
    found = [stage.dir for stage in plan(load_suite(suite))]
    assert found == KEYS[suite]


def test_shipped_inputs_are_part_of_the_key(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stage that reads a shipped model records its checkpoint's SHA-256, so re-exporting the model
    (same name, other weights) moves the stage to a new folder instead of reusing the old outputs."""
    import benchmarks.stages as stages
    from dcmrl_agent.common.checkpoint import file_digest
    from dcmrl_agent.pretrained import resolve_run_dir

    suite = load_suite("maze-evidence")
    shipped = file_digest(Path(resolve_run_dir("pretrained:maze-skills")) / "checkpoint.pt")
    before = plan(suite)
    reads = [s for s in before if s.config.get("skills") == "pretrained:maze-skills"]
    assert reads and all(s.config["skills_sha256"] == shipped for s in reads)
    monkeypatch.setattr(stages, "input_digest", lambda model: "0" * 64)
    after = {s.dir for s in plan(suite)}
    assert not {s.dir for s in reads} & after  # every stage on the skills moved
    assert {s.dir for s in before if s.kind == "meta" and s.config["method"] == "pearl"} <= after  # PEARL reads none


def test_a_shipped_meta_training_is_part_of_the_key() -> None:
    from dcmrl_agent.common.checkpoint import file_digest
    from dcmrl_agent.pretrained import resolve_run_dir

    trials = [s for s in plan(load_suite("maze-pretrained")) if s.config.get("meta")]
    assert trials
    for stage in trials:
        path = Path(resolve_run_dir(stage.config["meta"])) / "checkpoint.pt"
        assert stage.config["meta_sha256"] == file_digest(path)
