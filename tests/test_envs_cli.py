"""The ``dcmrl-datasets`` command line: demo and task pictures, called in-process."""

from __future__ import annotations

import json

import pytest

from dcmrl_envs.cli import main


def test_plot_tasks_writes_a_png(tmp_path):
    out = tmp_path / "pics" / "families.png"
    assert main(["plot-tasks", "--families", "top-train", "bottom-target", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_tasks_rejects_unknown_family(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plot-tasks", "--families", "everything", "--out", str(tmp_path / "x.png")])
    assert exc.value.code == 2
    assert "invalid choice: 'everything'" in capsys.readouterr().err


def test_demo_drives_every_family_to_its_goal(tmp_path):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "demo.json").read_text())
    assert len(rows) == 7 and all(r["success"] and r["return"] == 1.0 for r in rows)
    for name in ("task_families.png", "render_target_task0.png"):
        assert (tmp_path / name).stat().st_size > 1000


def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "demo" in text and "plot-tasks" in text


def test_version_prints_the_package_version(capsys):
    import dcmrl_envs

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"dcmrl-datasets {dcmrl_envs.__version__}"


def test_a_missing_extra_is_named(monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_minari(name, *args, **kwargs):
        if name == "minari" or name.startswith("minari."):
            raise ModuleNotFoundError("No module named 'minari'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_minari)
    assert main(["check", "dcmrl/anything-v0"]) == 2
    assert "pip install 'dcmrl[datasets]'" in capsys.readouterr().err
