"""The docs' result tables equal what the report tool makes from the committed summary.csv files;
the README stays an overview whose links resolve; every results folder has its manifest and its line."""

import json
import re
from pathlib import Path

import pytest

from benchmarks.report import main as report_main
from benchmarks.report import tables

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
RESULTS = DOCS / "results"
MD_FILES = [README, *sorted(DOCS.rglob("*.md"))]


def test_the_blocks_of_the_readme_and_docs_pages_exist():
    pages = {p.relative_to(ROOT).as_posix() for p in MD_FILES if tables.blocks(p.read_text())}
    assert {"README.md", "docs/index.md", "docs/results/maze-evidence/README.md", "docs/results/kitchen-evidence/README.md"} <= pages


def test_readme_is_an_overview_with_one_generated_table_each_for_maze_and_kitchen():
    text = README.read_text()
    assert len(text.splitlines()) <= 300
    suites = [(s, k) for s, k, _ in tables.blocks(text)]
    assert ("maze-evidence", "results") in suites and ("kitchen-evidence", "results") in suites
    assert "bash scripts/dev.sh test" in text  # CI calls it; the README names it


@pytest.mark.parametrize("path", [p for p in MD_FILES if tables.blocks(p.read_text())], ids=lambda p: str(p.relative_to(ROOT)))
def test_every_generated_block_equals_the_committed_summary(path):
    text = path.read_text()
    found = tables.blocks(text)
    assert found
    for suite, kind, body in found:
        assert body == tables.table(tables.summary_of(suite), kind), f"{path}: <!-- table:{suite}:{kind} --> is stale: python -m benchmarks.report.tables {path}"


def test_a_typed_table_is_caught(tmp_path):
    text = README.read_text()
    suite, kind, body = tables.blocks(text)[0]
    line = next(ln for ln in body.splitlines() if re.search(r"\d\.\d\d", ln))
    edited = text.replace(line, re.sub(r"\d\.\d\d", "9.99", line, count=1), 1)
    assert tables.render(edited) == text  # rendering restores the generated numbers
    f = tmp_path / "page.md"
    f.write_text(edited)
    assert tables.main(["--check", str(f)]) == 1 and f.read_text() == edited
    assert tables.main([str(f)]) == 0 and f.read_text() == text


def test_report_markdown_prints_the_table_from_a_summary(tmp_path, capsys):
    summary = tmp_path / "summary.csv"
    summary.write_text(
        "method,env,metric,mean,ci_low,ci_high,runs,versus\n"
        "dcmrl,E,conditioning,0.2,0.1,0.3,6,\n"
        "dcmrl,E,ep30,0.5,0.4,0.6,6,\n"
        "dcmrl,E,final,0.5,0.4,0.6,6,\n"
        "dcmrl,E,iqm_final,0.55,,,6,\n"
        "sac,E,final,0.125,0.0,0.25,6,\n"
        "dcmrl,E,prob_improvement_final,0.8,0.6,0.95,6,sac\n"
        "sac,E,prob_improvement_final,0.45,0.3,0.55,6,dcmrl\n"
    )
    assert report_main(["--markdown", str(summary)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| method | runs | conditioning | ep 30 | final | IQM final |"  # SAC has no ep 30: the column stays
    assert out[2] == "| DCMRL | 6 | 0.20 [0.10, 0.30] | 0.50 [0.40, 0.60] | 0.50 [0.40, 0.60] | 0.55 |"
    assert out[3] == "| SAC | 6 | — | — | 0.12 [0.00, 0.25] | — |"
    assert report_main(["--markdown", str(summary), "--table", "improvement"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[2].endswith("| DCMRL | SAC | 0.80 [0.60, 0.95] | DCMRL better |")
    assert out[3].endswith("| SAC | DCMRL | 0.45 [0.30, 0.55] | not distinguishable |")


def test_readme_links_resolve():
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README.read_text()):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target


def test_every_results_folder_has_a_manifest_and_is_listed():
    listing = (RESULTS / "README.md").read_text()
    folders = [p for p in RESULTS.iterdir() if p.is_dir()]
    assert folders
    for folder in folders:
        manifest = json.loads((folder / "MANIFEST.json").read_text())
        for key in ("commit", "date", "command", "suite_sha256", "presets", "machine", "gpu", "notes"):
            assert key in manifest, (folder.name, key)
        assert re.fullmatch(r"[0-9a-f]{40}", manifest["commit"]), folder.name
        assert f"]({folder.name}/README.md)" in listing, folder.name
    assert not [p for p in RESULTS.iterdir() if p.is_file() and p.name != "README.md"]


def test_the_report_writes_a_manifest(tmp_path):
    tidy = RESULTS / "pearl-sanity" / "results_tidy.csv"
    out = tmp_path / "report"
    from benchmarks.report import main

    assert main(["--from-tidy", str(tidy), "--out", str(out), "--suite", "pearl-sanity", "--reps", "20", "--run-command", "python -m benchmarks.run pearl-sanity"]) == 0
    manifest = json.loads((out / "MANIFEST.json").read_text())
    assert manifest["suite"] == "pearl-sanity" and manifest["run_command"] == "python -m benchmarks.run pearl-sanity"
    assert manifest["suite_sha256"] == tables_sha(ROOT / "benchmarks" / "suites" / "pearl-sanity.yaml")
    assert manifest["command"].startswith("python -m benchmarks.report --from-tidy ")
    assert manifest["presets"] is None and manifest["gpu"] is None  # a tidy file does not say


def tables_sha(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _architecture_modules() -> set[str]:
    """The modules the architecture page's ``dcmrl_agent/`` tree names (folders by indentation)."""
    block = (DOCS / "architecture.md").read_text().split("```\ndcmrl_agent/\n", 1)[1].split("```", 1)[0]
    found, stack = set(), ["dcmrl_agent"]
    for line in block.splitlines():
        if not line.strip():
            continue
        depth = (len(line) - len(line.lstrip(" "))) // 2
        names = re.match(r"((?:[\w.]+/?,\s*)*[\w.]+/?)(\s|$)", line.strip()).group(1).split(",")
        del stack[depth:]
        for name in (n.strip() for n in names):
            if name.endswith("/"):
                stack.append(name.rstrip("/"))
            else:
                found.add("/".join([*stack, name]))
    return found


def test_the_architecture_page_names_every_module_of_the_agent():
    actual = {p.relative_to(ROOT).as_posix() for p in (ROOT / "dcmrl_agent").rglob("*.py") if p.name != "__init__.py"}
    listed = _architecture_modules()
    assert not actual - listed, f"modules missing from docs/architecture.md: {sorted(actual - listed)}"
    assert not listed - actual, f"docs/architecture.md names modules that are gone: {sorted(listed - actual)}"
