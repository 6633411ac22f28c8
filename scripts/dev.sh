#!/usr/bin/env bash
# The project's set-up and everyday commands. Needs only Python 3.11 with pip (and a compiler).
#   bash scripts/dev.sh demo    install what is missing, run the main job on small defaults
#   bash scripts/dev.sh test    install what is missing, run the test suite
#   bash scripts/dev.sh bench   install what is missing, run the benchmarks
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
        "$VENV/bin/dcmrl-datasets" demo --out "${OUT:-runs/demo}"
        ;;
    test)
        setup
        shift
        "$PY" -m pytest -q -n 2 "$@"
        ;;
    bench)
        setup
        "$PY" benchmarks/bench_maze_env.py --out "${OUT:-runs/bench}"
        ;;
    *)
        echo "usage: bash scripts/dev.sh {setup|demo|test|bench} [pytest args]" >&2
        exit 2
        ;;
esac
