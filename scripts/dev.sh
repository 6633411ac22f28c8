#!/usr/bin/env bash
# The project's set-up and everyday commands. Needs only Python 3.11 with pip (and a compiler).
#   bash scripts/dev.sh demo    install what is missing, run the main job on small defaults
#   bash scripts/dev.sh test    install what is missing, run the test suite
#   bash scripts/dev.sh bench   install what is missing, run the benchmarks
#   bash scripts/dev.sh docs    install what is missing, check the generated tables, build the site (site/) with warnings as errors
# Environment: PYTHON (default python3.11, else python3), VENV (default .venv), OUT (default runs/demo).
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-$(command -v python3.11 || command -v python3)}
VENV=${VENV:-.venv}
PY="$VENV/bin/python"

setup() {
    [ -x "$PY" ] || "$PYTHON" -m venv "$VENV"
    # Reinstall only when the package metadata or the pins change.
    stamp="$VENV/.dcmrl-installed"
    want=$(cat setup.cfg pyproject.toml requirements/constraints.txt | sha256sum | cut -d' ' -f1)
    if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
        "$PY" -m pip install -q --upgrade pip
        # torch first: the pinned CPU wheel (an unpinned torch pulls a multi-GB CUDA build)
        "$PY" -m pip install -q "torch==2.13.0"
        "$PY" -m pip install -q -c requirements/constraints.txt -e ".[all]"
        echo "$want" > "$stamp"
    fi
}

cmd=${1:-}
case "$cmd" in
    setup) setup ;;
    demo)
        setup
        out=${OUT:-runs/demo}
        # 1. the environments: every maze family driven to a goal, pictures of the task families
        "$VENV/bin/dcmrl-datasets" demo --out "$out/envs"
        # 2. the pretrained meta-learners shipped with the package adapted to two target tasks,
        #    beside SPiRL (on the pretrained skills) and SAC; ends with the report and the curves
        "$VENV/bin/dcmrl" pretrained list
        "$PY" -m benchmarks.run maze-pretrained --out "$out/pretrained" --workers 2 --cpus-per-trial 1 --no-resume --no-progress --report
        echo "adaptation curves: $out/pretrained/curves.png, trajectories: $out/pretrained/trajectories.png"
        # 3. the shipped kitchen DCMRL adapted to the three target orderings, beside SPiRL on the shipped kitchen skills
        "$PY" -m benchmarks.run kitchen-pretrained --out "$out/kitchen" --workers 2 --cpus-per-trial 1 --no-resume --no-progress --report
        echo "kitchen: $out/kitchen/results.md"
        # the whole pipeline from scratch on smoke-sized defaults (machinery, not performance):
        #   "$PY" -m benchmarks.run maze-demo --out "$out/pipeline" --no-resume --report
        ;;
    test)
        setup
        shift
        "$PY" -m pytest -q -n 2 "$@"
        ;;
    bench)
        setup
        for b in bench_maze_env bench_maze_dataset bench_kitchen_env bench_sac bench_collector; do
            "$PY" "benchmarks/perf/$b.py" --out "${OUT:-runs/bench}"
        done
        ;;
    docs)
        setup
        # the result tables of the README and the docs are generated from docs/results/*/summary.csv
        "$PY" -m benchmarks.report.tables --check README.md docs/*.md docs/*/*.md docs/results/*/*.md
        NO_MKDOCS_2_WARNING=1 "$VENV/bin/mkdocs" build --strict --site-dir "${SITE:-site}"
        ;;
    *)
        echo "usage: bash scripts/dev.sh {setup|demo|test|bench|docs} [pytest args]" >&2
        exit 2
        ;;
esac
