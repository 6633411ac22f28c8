"""Run a benchmark suite: every stage once, in parallel, locally or on a Ray cluster; resume by default.

    python -m benchmarks.run maze-smoke
    python -m benchmarks.run maze-quick --workers 2 --cpus-per-trial 1
    python -m benchmarks.run kitchen-paper --backend ray --address auto --cpus-per-trial 4 --gpus-per-trial 0.25 --out /shared/runs

Outputs go to ``--out`` (default ``runs/benchmarks/SUITE``): one folder per stage, named by a hash
of its configuration, with ``stage.json``, the command's own output in ``run/`` and ``DONE.json``
once finished (``FAILED.txt`` with the traceback if it failed). A rerun skips finished stages and
reruns failed or interrupted ones; ``--no-resume`` starts from scratch. Then run
``python -m benchmarks.report OUT`` for the tables and plots (``--report`` does it at the end).

``local`` runs stages in a process pool (in this process when ``--workers 1``) without importing
Ray. ``ray`` runs the same stage function as Ray tasks with ``--cpus-per-trial`` /
``--gpus-per-trial`` resources; ``--address`` joins an existing cluster (``auto`` or ``HOST:PORT``),
otherwise a local Ray instance is started and stopped. On a cluster, ``--out`` and this repository
must be on storage that every node sees at the same path.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import os
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Optional

from benchmarks.stages import DONE, FAILED, PLAN, STAGE, Stage, check_plan, plan, run_stage, write_json_atomic
from benchmarks.suite import SuiteError, load_suite
from dcmrl_agent.common.locks import FolderLockedError, lock_folder
from dcmrl_envs.argtypes import (
    OneLineParser,
    describe_os_error,
    interrupt_status,
    interrupts_as_exceptions,
    positive_float,
    positive_int,
)

REPO = Path(__file__).resolve().parent.parent


class InlineExecutor:
    """Runs each submitted call at once in this process (``--workers 1``): simple to debug and test."""

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args))
        except BaseException as err:  # noqa: BLE001 - reported per stage
            if isinstance(err, KeyboardInterrupt):
                raise
            future.set_exception(err)
        return future

    def shutdown(self, interrupted: bool = False) -> None:
        pass


class RayExecutor:
    """Submits calls as Ray tasks with per-trial resources; futures come from ``ObjectRef.future()``."""

    def __init__(self, address: Optional[str], cpus: float, gpus: float, workers: int) -> None:
        import ray

        self.ray = ray
        self.started = not ray.is_initialized()
        if self.started:
            runtime_env = {"env_vars": {"PYTHONPATH": str(REPO)}}
            if address:
                ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
            else:
                ray.init(num_cpus=max(1, int(workers * cpus)), num_gpus=None, runtime_env=runtime_env,
                         include_dashboard=False, log_to_driver=False)
        self.remote = ray.remote(num_cpus=cpus, num_gpus=gpus, max_retries=0)(run_stage)

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        assert fn is run_stage
        return self.remote.remote(*args).future()

    def shutdown(self, interrupted: bool = False) -> None:
        if self.started:
            self.ray.shutdown()


def _stage_worker() -> None:
    """A pool worker dies with the runner (even by ``kill -9``) and leaves Ctrl-C to it: the runner stops
    the workers (SIGTERM, which each stage's command ends on quietly) and prints the one line."""
    from dcmrl_envs.argtypes import ignore_interrupts_in_worker
    from dcmrl_envs.datasets.workers import die_with_parent

    die_with_parent()
    ignore_interrupts_in_worker()


class PoolExecutor:
    """A spawn process pool whose workers are terminated, not orphaned, when the run is interrupted."""

    def __init__(self, workers: int) -> None:
        self.pool = cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_stage_worker)

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        return self.pool.submit(fn, *args)

    def shutdown(self, interrupted: bool = False) -> None:
        if interrupted:
            # SIGTERM: each stage's command ends with its one line (its last checkpoint is on disk);
            # a worker still there after the grace period is killed, so the runner never hangs
            processes = list(getattr(self.pool, "_processes", {}).values())
            for process in processes:
                process.terminate()
            for process in processes:
                process.join(timeout=30)
                if process.is_alive():
                    process.kill()
            self.pool.shutdown(wait=False, cancel_futures=True)
            return
        self.pool.shutdown(wait=True, cancel_futures=True)


def execute(
    stages: list[Stage],
    out: Path,
    executor: Any,
    workers: int,
    threads: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the stages that are not done yet, each once its inputs are; returns counts and failures."""
    from tqdm.auto import tqdm

    by_key = {s.key: s for s in stages}
    done = {s.key for s in stages if (out / s.dir / DONE).exists()}
    skipped = len(done)
    pending = [s for s in stages if s.key not in done]
    failed: dict[str, str] = {}
    running: dict[cf.Future, Stage] = {}
    t0 = time.perf_counter()
    bar = tqdm(total=len(stages), initial=skipped, unit="stage", desc="stages", disable=not progress, dynamic_ncols=True)

    def show() -> None:
        bar.set_postfix(done=len(done), running=len(running), failed=len(failed), refresh=True)

    def finish(future: cf.Future, stage: Stage) -> None:
        folder = out / stage.dir
        try:
            result = future.result()
        except Exception as err:  # noqa: BLE001 - one stage's failure must not stop the others
            failed[stage.key] = f"{type(err).__name__}: {err}"
            (folder / FAILED).write_text("".join(traceback.format_exception(err)))
            tqdm.write(f"FAILED {stage.label}: {failed[stage.key]}")
        else:
            write_json_atomic(folder / DONE, result)
            done.add(stage.key)
        bar.update(1)
        show()

    try:
        while pending or running:
            for stage in list(pending):
                if any(d in failed for d in stage.deps):
                    failed[stage.key] = "an input stage failed"
                    pending.remove(stage)
                    bar.update(1)
                elif all(d in done for d in stage.deps) and len(running) < workers:
                    folder = out / stage.dir
                    folder.mkdir(parents=True, exist_ok=True)
                    (folder / FAILED).unlink(missing_ok=True)
                    write_json_atomic(folder / STAGE, stage.config)
                    inputs = {by_key[d].kind: str(out / by_key[d].dir) for d in stage.deps}
                    pending.remove(stage)
                    future = executor.submit(run_stage, stage.config, str(folder), inputs, threads)
                    running[future] = stage
                    show()
                    if future.done():  # the inline executor
                        finish(future, running.pop(future))
            if not running:
                if pending:  # inputs neither done nor failed nor running cannot happen in a DAG
                    raise RuntimeError(f"stages cannot start: {[s.label for s in pending]}")
                break
            finished, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
            for future in finished:
                finish(future, running.pop(future))
    finally:
        bar.close()
    return {
        "stages": len(stages),
        "skipped": skipped,
        "ran": len(done) - skipped,
        "failed": {by_key[k].label: why for k, why in failed.items()},
        "seconds": time.perf_counter() - t0,
    }


#: the suffix of the runner's lock file beside its output folder OUT (``.OUT.runner.lock``; readers,
#: the report and --dry-run, take none)
RUNNER_LOCK = ".runner.lock"


def select_methods(stages: list[Stage], names: Sequence[str]) -> list[Stage]:
    """The stages of the methods named (by their suite name) and every stage they need, in plan order.

    Raises:
        ValueError: a name that is no method of the plan, or no name at all.
    """
    known = sorted({s.config["name"] for s in stages if "name" in s.config})
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ValueError(f"unknown method {', '.join(unknown) or '(none given)'}; the suite's methods: {', '.join(known)}")
    return _with_inputs(stages, [s for s in stages if s.config.get("name") in names])


def _with_inputs(stages: list[Stage], roots: Sequence[Stage]) -> list[Stage]:
    """``roots`` and every stage they need (their inputs, transitively), in plan order."""
    by_key = {s.key: s for s in stages}
    wanted: set[str] = set()
    todo = [s.key for s in roots]
    while todo:
        key = todo.pop()
        if key not in wanted:
            wanted.add(key)
            todo += list(by_key[key].deps)
    return [s for s in stages if s.key in wanted]


def select_seeds(stages: list[Stage], seeds: Sequence[int]) -> list[Stage]:
    """The meta-training and trial stages of the seeds given and every stage they need, in plan order
    (a later session runs the other seeds; ``benchmarks.report --with-tidy`` reports them together).

    Raises:
        ValueError: a seed that no stage of the plan has, or no seed at all.
    """
    known = sorted({int(s.config["seed"]) for s in stages if s.kind in ("meta", "trial")})
    unknown = [n for n in seeds if n not in known]
    if unknown or not seeds:
        raise ValueError(f"unknown seed {', '.join(map(str, unknown)) or '(none given)'}; the plan's seeds: {', '.join(map(str, known))}")
    return _with_inputs(stages, [s for s in stages if s.kind in ("meta", "trial") and int(s.config["seed"]) in seeds])


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="python -m benchmarks.run", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("suite", help="a suite name (benchmarks/suites/NAME.yaml) or a path to a suite file")
    parser.add_argument("--out", default=None, help="output folder (default: runs/benchmarks/SUITE)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="where stages run (default: local)")
    parser.add_argument("--workers", type=positive_int, default=1, help="stages at a time (default: 1, in this process)")
    parser.add_argument("--address", default=None, help="Ray cluster address (auto or HOST:PORT); default: a local Ray")
    parser.add_argument("--cpus-per-trial", type=positive_float, default=1.0, help="CPUs per stage; also torch's threads (default: 1)")
    parser.add_argument("--gpus-per-trial", type=float, default=0.0, help="GPUs per stage, Ray only (default: 0)")
    parser.add_argument("--no-resume", action="store_true", help="delete the output folder first and run everything")
    parser.add_argument("--dry-run", action="store_true", help="list the stages and whether they are done; run nothing")
    parser.add_argument(
        "--methods", default=None, metavar="NAME[,NAME...]",
        help="run only these methods' stages (and what they need); the plan and the report still cover the whole suite "
        "(e.g. --methods simpl-clip-q,dcmrl-q to finish one pair of a study before the next)",
    )
    parser.add_argument(
        "--seeds", default=None, metavar="S[,S...]",
        help="run only the meta-trainings and trials of these seeds (and what they need), e.g. --seeds 1 in a session "
        "that adds a seed to an earlier one's report (python -m benchmarks.report OUT --with-tidy EARLIER/results_tidy.csv)",
    )  # fmt: skip
    parser.add_argument("--report", action="store_true", help="write the report (python -m benchmarks.report) at the end")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    try:
        return _main(argv)
    except OSError as err:  # a full or read-only disk under --out, a path under a file...
        print(f"benchmarks.run: error: {describe_os_error(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM (Terminated): the workers are stopped, one line
        return interrupt_status("benchmarks.run", err, "; the same command resumes (finished stages are skipped)")


def _main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    if args.workers < 1 or args.cpus_per_trial <= 0 or args.gpus_per_trial < 0:
        print("benchmarks.run: error: --workers >= 1, --cpus-per-trial > 0, --gpus-per-trial >= 0", file=sys.stderr)
        return 2
    if args.backend == "local" and (args.address or args.gpus_per_trial):
        print("benchmarks.run: error: --address and --gpus-per-trial need --backend ray", file=sys.stderr)
        return 2
    try:
        suite = load_suite(args.suite)
    except SuiteError as err:
        print(f"benchmarks.run: error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out or f"runs/benchmarks/{suite.name}").resolve()
    if out.exists() and not out.is_dir():
        print(f"benchmarks.run: error: --out {out} is a file, not a folder", file=sys.stderr)
        return 2
    stages = plan(suite)
    problems = check_plan(stages, out)  # every stage's arguments, before any stage runs (or anything is deleted)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        print(f"benchmarks.run: error: {args.suite}: {problems[0]}{more}", file=sys.stderr)
        return 2
    selected = stages
    if args.methods is not None:
        try:
            selected = select_methods(stages, [m for m in args.methods.split(",") if m])
        except ValueError as err:
            print(f"benchmarks.run: error: --methods: {err}", file=sys.stderr)
            return 2
    if args.seeds is not None:
        try:
            seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
        except ValueError:
            print(f"benchmarks.run: error: --seeds: expected integers separated by commas, got {args.seeds!r}", file=sys.stderr)
            return 2
        try:
            chosen = {s.key for s in select_seeds(stages, seeds)}
        except ValueError as err:
            print(f"benchmarks.run: error: --seeds: {err}", file=sys.stderr)
            return 2
        selected = [s for s in selected if s.key in chosen]
    if args.dry_run:  # a reader: no lock
        for s in selected:
            state = "done" if (out / s.dir / DONE).exists() else "failed" if (out / s.dir / FAILED).exists() else "todo"
            print(f"{state:<6} {s.label}")
        return 0
    # one runner per output folder: the lock file sits beside it, so --no-resume's rmtree keeps it
    try:
        lock = lock_folder(out.parent, f".{out.name}{RUNNER_LOCK}")
    except FolderLockedError as err:
        print(f"benchmarks.run: error: --out {out}: another runner is writing it ({str(err).split('(', 1)[-1]}", file=sys.stderr)
        return 2
    try:
        return _execute(args, suite, stages, selected, out)
    finally:
        os.close(lock)


def _execute(args: argparse.Namespace, suite: Any, stages: list[Stage], selected: list[Stage], out: Path) -> int:
    if args.no_resume and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "suite.json", suite.as_dict())
    write_json_atomic(out / PLAN, {"stages": [s.dir for s in stages]})  # the report reads only these
    threads = max(1, int(args.cpus_per_trial))
    if args.backend == "ray":
        executor: Any = RayExecutor(args.address, args.cpus_per_trial, args.gpus_per_trial, args.workers)
    elif args.workers == 1:
        executor = InlineExecutor()
    else:
        executor = PoolExecutor(args.workers)
    interrupted = True
    with interrupts_as_exceptions():  # `kill` (SIGTERM) stops the workers too
        try:
            summary = execute(selected, out, executor, args.workers, threads=threads, progress=not args.no_progress)
            interrupted = False
        finally:
            executor.shutdown(interrupted=interrupted)
    write_json_atomic(out / "run_summary.json", summary)
    print(
        f"{suite.name}: {summary['ran']} stage(s) run, {summary['skipped']} already done, "
        f"{len(summary['failed'])} failed, {summary['seconds']:.1f} s; outputs in {out}"
    )
    for label, why in summary["failed"].items():
        print(f"  failed: {label}: {why}")
    if args.report:
        from benchmarks.report import main as report_main

        report_main([str(out)])
    return 1 if summary["failed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
