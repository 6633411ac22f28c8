#!/usr/bin/env bash
# Run a suite's methods group by group from a git worktree of a committed revision, so that edits to
# the checkout cannot break the long runs, and so that each group's adaptations finish before the
# next group's meta-trainings start. Resumes: run it again (finished stages are skipped).
#
#   QUEUE=runs/queue.txt WORKTREE=../study REF=main SUITE=maze-scaling OUT=runs/benchmarks/maze-scaling \
#       nohup bash scripts/queue.sh >> runs/queue.log 2>&1 &
#
# QUEUE: a file, one --methods list per line (the first line runs, then is removed);
# WORKTREE: made with `git worktree add` if missing, checked out at REF (a commit, or a file holding
# one) before each group; the runner uses this checkout's .venv (VENV to override).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
: "${QUEUE:?set QUEUE}" "${WORKTREE:?set WORKTREE}" "${SUITE:?set SUITE}" "${OUT:?set OUT}"
REF=${REF:-HEAD}
PY=${VENV:-$repo/.venv}/bin/python
QUEUE=$(realpath "$QUEUE"); OUT=$(realpath -m "$OUT")
[ -d "$WORKTREE" ] || git -C "$repo" worktree add --detach "$WORKTREE" HEAD
export PYTHONPATH=$(realpath "$WORKTREE") OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
while [ -s "$QUEUE" ]; do
    methods=$(head -1 "$QUEUE")
    ref=$REF; [ -f "$REF" ] && ref=$(cat "$REF")
    git -C "$WORKTREE" checkout -q --detach "$ref"
    echo "== $(date -u +%FT%TZ) $methods at $(git -C "$WORKTREE" log --oneline -1)"
    (cd "$WORKTREE" && "$PY" -m benchmarks.run "$SUITE" --out "$OUT" --workers 2 --cpus-per-trial 1 --no-progress --methods "$methods")
    sed -i 1d "$QUEUE"
done
echo "== $(date -u +%FT%TZ) queue empty"
