"""The stages of a benchmark suite and the one function that runs any of them.

A suite expands into a graph of stages, each run once and shared by everything downstream:

    dataset  ->  skills  ->  meta-train (simpl, dcmrl and variants; per seed)  ->  trials
                        \\->  trials of spirl                     sac trials need nothing

Each stage's folder is named by a hash of its configuration (and of its inputs' hashes: the keys of
the stages it reads, the SHA-256 of the shipped models it reads), so a
rerun finds finished stages by their ``DONE`` file and skips them, a stage whose configuration
changed gets a new folder, and a crashed or killed stage (no ``DONE``) is run again on its own.
The configuration includes the resolved preset of the stage's command (``settings``), so editing a
preset's values reruns what it affects instead of reusing outputs made with the old values.
:func:`run_stage` is a plain module-level function of JSON-like arguments, so the same call runs
in-process, in a process pool or as a Ray task.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

from benchmarks.suite import Suite
from dcmrl_agent import methods as registry

DATASET_IDS = {"maze": "dcmrl/maze-planner-v0", "kitchen": "dcmrl/kitchen-scripted-v0"}
DONE = "DONE.json"
FAILED = "FAILED.txt"
STAGE = "stage.json"
PLAN = "plan.json"  # the runner's list of the suite's current stage folders (what the report reads)
RUN = "run"  # the folder handed to the command as --out


@dataclass(frozen=True)
class Stage:
    """One unit of work: ``kind`` is dataset | skills | meta | trial; ``deps`` are stage keys."""

    kind: str
    key: str
    dir: str  # relative to the suite's output folder
    config: dict[str, Any]
    deps: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return self.dir


def _key(config: dict[str, Any]) -> str:
    return hashlib.sha1(json.dumps(config, sort_keys=True).encode()).hexdigest()[:10]


def input_digest(model: str) -> str:
    """The SHA-256 of a shipped model's checkpoint (``pretrained:NAME``): part of the key of every stage
    that reads it, so a model re-exported since a stage ran gives that stage a new folder instead of
    reusing outputs made from the old one.

    Raises:
        FileNotFoundError: an unknown name, or a model folder without its checkpoint.
    """
    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, file_digest
    from dcmrl_agent.pretrained import resolve_run_dir

    path = Path(resolve_run_dir(model)) / CHECKPOINT_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{model}: no checkpoint at {path}")
    return file_digest(path)


def preset_settings(kind: str, method: str, preset: str, domain: str) -> dict[str, Any]:
    """The resolved preset a stage's command runs with.

    Part of the stage's config, hence of its key: a stage made with other preset values (a preset
    edited since) is never reused under the same name; it gets a new folder and runs again. A meta
    stage's settings are the method's training preset less its registry entry's ``meta_key_omits``
    (SiMPL runs with ``critic_clips_skills`` off whatever the preset says, and its meta stages predate
    the switch); a trial's are its meta-test's preset (a single-task method's: its training preset).
    """
    from dcmrl_agent.common.config import skill_preset, to_dict

    if kind == "skills":
        return to_dict(skill_preset(preset, domain))
    spec = registry.get(method)
    if kind == "meta":
        settings = to_dict(spec.train_preset(preset, domain))
        for name in spec.meta_key_omits:
            settings.pop(name)
        return settings
    return to_dict(spec.trial_preset(preset, domain))


def plan(suite: Suite) -> list[Stage]:
    """The stages of ``suite`` in dependency order (each stage after its inputs)."""
    stages: list[Stage] = []

    def add(kind: str, name: str, config: dict[str, Any], deps: tuple[Stage, ...] = ()) -> Stage:
        full = {"kind": kind, **config, "inputs": [d.key for d in deps]}
        key = _key(full)
        for known in stages:  # PEARL's three methods share one meta-training
            if known.key == key:
                return known
        stage = Stage(kind=kind, key=key, dir=f"{kind}/{name}-{key}", config=full, deps=tuple(d.key for d in deps))
        stages.append(stage)
        return stage

    digests: dict[str, str] = {}

    def digest(model: str) -> str:  # each shipped model hashed once per plan
        if model not in digests:
            digests[model] = input_digest(model)
        return digests[model]

    spec = {m.method: registry.get(m.method) for m in suite.methods}
    needs_skills = suite.skills is None and any(
        spec[m.method].needs_skills and not (spec[m.method].meta_trained and m.meta is not None) for m in suite.methods
    )
    dataset = skills = None
    if needs_skills:
        dataset = add("dataset", suite.domain, {"domain": suite.domain, "options": suite.dataset})
        skills = add(
            "skills", f"{suite.domain}-{suite.preset}",
            {"domain": suite.domain, "preset": suite.preset, "seed": suite.skills_seed,
             "settings": preset_settings("skills", "", suite.preset, suite.domain)},
            (dataset,),
        )
    metas: dict[tuple[str, int], Stage] = {}
    for method in suite.methods:
        if not spec[method.method].meta_trained or method.meta is not None:
            continue
        trainer = spec[method.method].meta_trainer
        # methods sharing a meta-training (PEARL's three) name its stage after it, unless args make it their own
        name = trainer if spec[method.method].meta_stage and not method.args else method.name
        trains_on_skills = registry.get(trainer).needs_skills
        extra: dict[str, Any] = {"env_kwargs": suite.kwargs_of("meta")} if suite.kwargs_of("meta") else {}
        if trains_on_skills and suite.skills is not None:
            extra["skills"] = suite.skills  # shipped skills: no skills stage to wait for
            extra["skills_sha256"] = digest(suite.skills)
        for seed in suite.meta_seeds(method):
            metas[method.name, seed] = add(
                "meta", f"{name}-seed{seed}",
                {"method": trainer, "args": list(method.args), "env": suite.meta_env(method),
                 "preset": suite.preset, "seed": seed,
                 "settings": preset_settings("meta", trainer, suite.preset, suite.domain), **extra},
                (skills,) if trains_on_skills and skills is not None else (),  # type: ignore[arg-type]
            )
    for method in suite.methods:
        for target in suite.targets:
            for task in method.tasks if method.tasks is not None else target.tasks:
                for seed in suite.trial_seeds(method):
                    config = {
                        "method": method.method, "name": method.name, "args": list(method.args),
                        "env": target.env, "task": task, "seed": seed, "preset": suite.preset,
                        "episodes": method.episodes or suite.episodes, "domain": suite.domain,
                        "settings": preset_settings("trial", method.method, suite.preset, suite.domain),
                    }
                    if spec[method.method].meta_trained:
                        if spec[method.method].conditioned:
                            config["condition_episodes"] = suite.condition_episodes
                        if spec[method.method].env_kwargs and suite.kwargs_of("target"):
                            config["env_kwargs"] = suite.kwargs_of("target")
                        if method.meta is not None:
                            config["meta"] = method.meta
                            config["meta_sha256"] = digest(method.meta)
                            deps: tuple[Stage, ...] = ()
                        else:
                            deps = (metas[method.name, suite.meta_seed_of(seed)],)
                    elif spec[method.method].needs_skills:  # a single-task method over the skills (SPiRL)
                        if suite.skills is not None:
                            config["skills"] = suite.skills
                            config["skills_sha256"] = digest(suite.skills)
                        deps = (skills,) if skills is not None else ()  # type: ignore[assignment]
                    else:
                        deps = ()
                    add("trial", f"{method.name}/{target.env}/task{task}-seed{seed}", config, deps)
    return sorted(stages, key=_run_order)


def _run_order(stage: Stage) -> tuple[int, float, int]:
    """Seed by seed: every method's seed-0 meta-training and trials before seed 1's (a single-task
    method without skills, SAC, the costliest and least informative, last), so an interrupted suite
    leaves complete groups. The runner starts any stage whose inputs are done in this order."""
    c = stage.config
    if stage.kind in ("dataset", "skills"):
        return (0, 0.0, 0)
    spec = registry.get(c["method"])
    last = not spec.meta_trained and not spec.needs_skills
    rank = 0 if stage.kind == "meta" else 1 if spec.meta_trained else 2 if spec.needs_skills else 3
    return (1, float("inf") if last else float(c.get("seed", 0)), rank)


# ---------------------------------------------------------------------------------------------- running
def _call(main: Any, argv: list[str], what: str) -> None:
    from dcmrl_envs.argtypes import EXIT_CTRL_C, EXIT_SIGTERM, Terminated

    rc = main(argv)
    if rc in (EXIT_CTRL_C, EXIT_SIGTERM):  # the command stopped on Ctrl-C / SIGTERM: so does the runner
        raise Terminated(what) if rc == EXIT_SIGTERM else KeyboardInterrupt(what)
    if rc != 0:
        raise RuntimeError(f"{what} exited with status {rc}: {' '.join(argv)}")


def _set_env(name: str, value: Optional[str]) -> Optional[str]:
    old = os.environ.get(name)
    if value is None:
        os.environ.pop(name, None)
    else:
        os.environ[name] = value
    return old


def stage_command(
    config: dict[str, Any], stage_dir: str, input_dirs: dict[str, str], threads: int = 0, resume: bool = False
) -> tuple[str, list[str]]:
    """The command line a stage runs: ``("dcmrl-datasets" | "dcmrl", argv)`` (its ``--out`` is ``stage_dir/run``)."""
    run = Path(stage_dir) / RUN
    kind = config["kind"]
    common = ["--seed", str(config.get("seed", 0)), "--out", str(run), "--no-progress"]
    if threads:
        common += ["--threads", str(threads)]
    if resume:
        common.append("--resume")
    if kind == "dataset":
        domain, options = config["domain"], config["options"]
        argv = [domain, "--dataset-id", DATASET_IDS[domain], "--overwrite", "--no-progress"]
        for name, value in options.items():
            argv += [f"--{name.replace('_', '-')}", str(value)]
        return "dcmrl-datasets", argv
    if kind == "skills":
        return "dcmrl", ["pretrain-skills", "--dataset", DATASET_IDS[config["domain"]], "--preset", config["preset"], *common]
    if kind not in ("meta", "trial"):
        raise ValueError(f"unknown stage kind {kind!r}")
    spec = registry.get(config["method"])
    if spec.family == "baseline-meta":
        from benchmarks.stages_baselines import meta_argv, trial_argv

        return "dcmrl", (meta_argv if kind == "meta" else trial_argv)(config, input_dirs, common)
    trains = kind == "meta" or spec.family == "single-task"  # an adaptation takes its skills from the meta run
    skills = ["--skills", config.get("skills") or str(Path(input_dirs["skills"]) / RUN)] if trains and spec.needs_skills else []
    if kind == "meta":  # skill-meta: meta-train (DCMRL) or baseline simpl (every DCMRL addition off)
        argv = [*spec.command, "--env", config["env"], *skills, "--preset", config["preset"], *common]
        return "dcmrl", argv + list(config["args"])
    task = ["--env", config["env"], "--task", str(config["task"]), "--episodes", str(config["episodes"])]
    if spec.family == "single-task":
        return "dcmrl", [*spec.command, *task, *skills, "--preset", config["preset"], *common, *config["args"]]
    # a meta method's args went to its meta-training; adaptation follows the meta run's config
    meta = config.get("meta") or str(Path(input_dirs["meta"]) / RUN)
    condition = config["condition_episodes"]
    task[-1] = str(config["episodes"] - condition)  # the same budget: conditioning episodes count
    return "dcmrl", ["adapt", "--meta", meta, *task, "--condition-episodes", str(condition), *common]


def check_plan(stages: list[Stage], out: Path) -> list[str]:
    """Every stage's command line parsed by its command's own parser, before any stage runs.

    Returns one line per stage whose arguments its command would refuse (an unknown flag in a
    method's ``args``, a bad dataset option...), naming the stage.
    """
    import contextlib
    import io

    from dcmrl_agent.cli import build_parser as agent_parser
    from dcmrl_envs.cli import build_parser as envs_parser

    parsers = {"dcmrl": agent_parser(), "dcmrl-datasets": envs_parser()}
    by_key = {s.key: s for s in stages}
    problems = []
    for stage in stages:
        inputs = {by_key[d].kind: str(out / by_key[d].dir) for d in stage.deps}
        try:
            prog, argv = stage_command(stage.config, str(out / stage.dir), inputs, threads=1)
        except (KeyError, ValueError) as err:
            problems.append(f"stage {stage.label}: {err}")
            continue
        stderr = io.StringIO()
        try:
            with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
                parsers[prog].parse_args(argv)
        except SystemExit:
            message = stderr.getvalue().strip().splitlines()
            problems.append(f"stage {stage.label}: {prog} refuses its arguments: {message[-1] if message else ' '.join(argv)}")
    return problems


def run_stage(config: dict[str, Any], stage_dir: str, input_dirs: dict[str, str], threads: int = 0) -> dict[str, Any]:
    """Run one stage into ``stage_dir`` (its command writes into ``stage_dir/run``).

    ``input_dirs`` maps the kind of each input stage (dataset, skills, meta) to its folder.
    Returns a small JSON summary (wall time). Raises if the stage's command fails.
    """
    from dcmrl_agent.cli import main as agent_main
    from dcmrl_envs.cli import main as envs_main

    t0 = time.perf_counter()
    stage = Path(stage_dir)
    run = stage / RUN
    kind = config["kind"]
    resumable = kind != "dataset"  # skills, meta-training and every trial continue from their checkpoints
    if run.exists() and not resumable:
        shutil.rmtree(run)  # an interrupted earlier attempt: start it over
    # --resume only where there is a checkpoint to resume from (a run killed before its first one starts over)
    prog, argv = stage_command(config, stage_dir, input_dirs, threads, resume=resumable and (run / "checkpoint.pt").exists())
    from dcmrl_envs.argtypes import QUIET_INTERRUPTS_ENV

    minari_dir = str((Path(input_dirs.get("dataset", stage_dir)) / "minari").resolve())
    old = _set_env("MINARI_DATASETS_PATH", minari_dir)
    old_quiet = _set_env(QUIET_INTERRUPTS_ENV, "1")  # on Ctrl-C the runner prints the one line, not each stage
    try:
        what = {"dataset": f"dcmrl-datasets {config.get('domain')}", "skills": "pretrain-skills", "meta": "meta-train"}
        _call(envs_main if prog == "dcmrl-datasets" else agent_main, argv, what.get(kind, f"{config.get('method')} trial"))
    finally:
        _set_env("MINARI_DATASETS_PATH", old)
        _set_env(QUIET_INTERRUPTS_ENV, old_quiet)
    return {"seconds": time.perf_counter() - t0}


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)
