"""Benchmark suites: YAML files under ``benchmarks/suites/`` naming what to compare, on what, how long.

A suite (every field checked, errors name the field)::

    name: maze-quick
    domain: maze                      # maze | kitchen
    preset: quick                     # agent preset of every stage: smoke | quick | paper
    dataset: {preset: quick, seed: 0} # generator options (maze: preset | steps | episodes; kitchen: episodes)
    skills_seed: 0                    # one skill pre-training shared by every method and seed
    skills: pretrained:maze-skills    # optional: shipped skills instead (no dataset, no pre-training)
    meta_train_env: DCMRLMaze-train10-v0
    targets:                          # or the shorthand  target_env: ID  +  tasks: [...]
      - {env: DCMRLMaze-target-v0, tasks: [0, 1, 2]}
    seeds: [0, 1]
    episodes: 50                      # target-task episodes per trial (conditioning episodes included)
    condition_episodes: 20            # DCMRL / SiMPL: episodes that condition the meta-trained policy
    meta_seed: 0                      # optional: every trial adapts the meta-training of this seed
                                      # (default: trial seed s adapts the meta-training of seed s)
    env_kwargs: {reward_type: dense}  # optional gym.make kwargs of every env (PEARL methods only)
    meta_env_kwargs: {goals: [[2, 4]]} # optional: merged over env_kwargs for the meta-training env only
    target_env_kwargs: {goals: [[6, 4]]} #   ... and for the target env only (held-out goals)
    methods:                          # a registered method (dcmrl_agent.list_methods()), or a variant:
      - sac
      - dcmrl
      - {name: dcmrl-no-gqvae, method: dcmrl, args: [--no-gqvae]}
      - {name: dcmrl-40-tasks, method: dcmrl, meta_train_env: DCMRLMaze-train-v0}
      - {name: sac, method: sac, tasks: [0, 1, 2], seeds: [0]}   # fewer trials for one method
      - {name: simpl, method: simpl, meta: pretrained:maze-simpl} # a shipped meta-training

The registered methods (:mod:`dcmrl_agent.methods`) are sac, spirl, simpl, dcmrl, pearl, pearl-ft,
pearl-sac and mtrl; what each needs (skills, a meta-training, conditioning episodes, env kwargs) is
read from its registry entry.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Union

from dcmrl_agent import methods as registry

SUITES_DIR = Path(__file__).parent / "suites"
PRESETS = ("smoke", "quick", "paper")
DOMAINS = ("maze", "kitchen")


class SuiteError(ValueError):
    """A suite file is malformed; the message names the field."""


@dataclass(frozen=True)
class Method:
    """One compared method: a base method plus its options."""

    name: str
    method: str
    args: tuple[str, ...] = ()
    meta_train_env: Optional[str] = None  # overrides the suite's (meta methods only)
    tasks: Optional[tuple[int, ...]] = None  # overrides every target's tasks (e.g. SAC on fewer tasks)
    meta: Optional[str] = None  # a shipped meta-trained model (pretrained:NAME): no meta-training stage
    episodes: Optional[int] = None  # overrides the suite's target-task episode budget
    seeds: Optional[tuple[int, ...]] = None  # overrides the suite's trial seeds


@dataclass(frozen=True)
class Target:
    env: str
    tasks: tuple[int, ...]


@dataclass(frozen=True)
class Suite:
    name: str
    domain: str
    preset: str
    dataset: dict[str, Any]
    meta_train_env: str
    targets: tuple[Target, ...]
    seeds: tuple[int, ...]
    episodes: int
    methods: tuple[Method, ...]
    condition_episodes: int = 20
    skills_seed: int = 0
    meta_seed: Optional[int] = None
    #: shipped skills (pretrained:NAME) instead of a dataset and a skill pre-training stage
    skills: Optional[str] = None
    description: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    #: merged over ``env_kwargs`` for the meta-training env / the target env only
    meta_env_kwargs: dict[str, Any] = field(default_factory=dict)
    target_env_kwargs: dict[str, Any] = field(default_factory=dict)

    def kwargs_of(self, role: str) -> dict[str, Any]:
        """The ``gym.make`` kwargs of the ``"meta"`` (meta-training) or ``"target"`` env."""
        return {**self.env_kwargs, **(self.meta_env_kwargs if role == "meta" else self.target_env_kwargs)}

    def meta_env(self, method: Method) -> str:
        return method.meta_train_env or self.meta_train_env

    def meta_seeds(self, method: Optional[Method] = None) -> tuple[int, ...]:
        """Seeds of the meta-training runs (of ``method``): ``meta_seed`` alone, or one per trial seed."""
        return self.trial_seeds(method) if self.meta_seed is None else (self.meta_seed,)

    def trial_seeds(self, method: Optional[Method] = None) -> tuple[int, ...]:
        """The trial seeds of ``method``: its own ``seeds``, else the suite's."""
        return method.seeds if method is not None and method.seeds is not None else self.seeds

    def meta_seed_of(self, seed: int) -> int:
        return seed if self.meta_seed is None else self.meta_seed

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _need(data: dict, key: str, kind: Union[type, tuple[type, ...]], where: str = "") -> Any:
    name = f"{where}{key}"
    if key not in data:
        raise SuiteError(f"missing field '{name}'")
    value = data[key]
    if isinstance(value, bool) and kind is not bool or not isinstance(value, kind):
        kinds = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise SuiteError(f"field '{name}' must be {kinds}, got {value!r}")
    return value


def _int_list(value: Any, name: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value):
        raise SuiteError(f"field '{name}' must be a non-empty list of non-negative integers, got {value!r}")
    if len(set(value)) != len(value):
        raise SuiteError(f"field '{name}' lists a value twice: {value!r}")
    return tuple(value)


def _env_id(value: Any, name: str, domain: str) -> str:
    import dcmrl_envs

    known = dcmrl_envs.MAZE_IDS if domain == "maze" else dcmrl_envs.KITCHEN_IDS
    if value not in known:
        raise SuiteError(f"field '{name}' must be a {domain} env id ({', '.join(known)}), got {value!r}")
    return value


def family_size(env_id: str) -> int:
    """The number of tasks in the family of a dcmrl env id (no env is built)."""
    import dcmrl_envs

    if env_id in dcmrl_envs.MAZE_IDS:
        from dcmrl_envs.maze.families import family_goals

        return len(family_goals(dcmrl_envs.MAZE_IDS[env_id]))
    from dcmrl_envs.kitchen.families import family_tasks

    return len(family_tasks(dcmrl_envs.KITCHEN_IDS[env_id]))


def _task_ids(value: Any, name: str, env: str) -> tuple[int, ...]:
    tasks = _int_list(value, name)
    n = family_size(env)
    bad = [t for t in tasks if t >= n]
    if bad:
        raise SuiteError(f"field '{name}' lists task(s) {bad}, but {env} has {n} tasks (0..{n - 1})")
    return tasks


#: the flags the runner sets on every stage's command, and the suite field that chooses each instead
RUNNER_FLAGS: dict[str, str] = {
    "--seed": "seeds, skills_seed, meta_seed", "--out": "the runner's --out", "--env": "meta_train_env, targets",
    "--task": "targets / tasks", "--resume": "the runner resumes unfinished stages itself", "--skills": "skills",
    "--meta": "meta", "--preset": "preset", "--dataset": "dataset", "--domain": "domain", "--episodes": "episodes",
    "--condition-episodes": "condition_episodes", "--threads": "the runner's --threads", "--no-progress": "none",
    "--print-config": "none", "--env-kwargs": "env_kwargs, meta_env_kwargs, target_env_kwargs",
    "--no-fine-tune": "method (pearl)", "--from-scratch": "method (pearl-sac)",
}  # fmt: skip


def runner_flag(args: Sequence[str]) -> Optional[str]:
    """The first runner-owned flag (:data:`RUNNER_FLAGS`) that ``args`` sets, ``None`` if none.

    ``--seed=3`` counts, and so does an abbreviation argparse would expand (``--se 3``); values are not flags.
    """
    for arg in args:
        if not arg.startswith("--") or arg == "--":
            continue
        name = arg.split("=", 1)[0]
        for flag in RUNNER_FLAGS:
            if name == flag or (len(name) > 2 and flag.startswith(name) and not _other_flag(name)):
                return flag
    return None


def _other_flag(name: str) -> bool:
    """Whether ``name`` is, or abbreviates only, a flag the runner leaves to the methods (``--env-workers``...)."""
    return any(f.startswith(name) for f in _METHOD_FLAGS) and not any(f == name for f in RUNNER_FLAGS)


#: flags of the stage commands that start like a runner flag but belong to the method
_METHOD_FLAGS = ("--env-workers", "--epochs", "--execute-codes", "--stop-after", "--set", "--skill-codes", "--device")


def _method(entry: Any, k: int, domain: str) -> Method:
    where = f"methods[{k}]"
    if isinstance(entry, str):
        entry = {"name": entry, "method": entry}
    if not isinstance(entry, dict):
        raise SuiteError(f"field '{where}' must be a method name or a mapping, got {entry!r}")
    unknown = set(entry) - {"name", "method", "args", "meta_train_env", "tasks", "seeds", "meta", "episodes"}
    if unknown:
        raise SuiteError(f"field '{where}' has unknown key(s) {sorted(unknown)}")
    method = _need(entry, "method", str, f"{where}.")
    if method not in registry.METHODS:
        raise SuiteError(f"field '{where}.method' must be one of {', '.join(registry.names())}, got {method!r}")
    spec = registry.get(method)
    meta_methods = ", ".join(m.name for m in registry.list_methods() if m.meta_trained)
    name = entry.get("name", method)
    if not isinstance(name, str) or not name or "/" in name:
        raise SuiteError(f"field '{where}.name' must be a non-empty name without '/', got {name!r}")
    args = entry.get("args", [])
    if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
        raise SuiteError(f"field '{where}.args' must be a list of strings, got {args!r}")
    owned = runner_flag(args)
    if owned:
        raise SuiteError(
            f"method {name!r} ({where}.args): {owned} is set by the runner for every stage, not by a method's args "
            f"(use the suite's fields: {RUNNER_FLAGS[owned]})"
        )
    meta_env = entry.get("meta_train_env")
    if meta_env is not None:
        if not spec.meta_trained:
            raise SuiteError(f"field '{where}.meta_train_env' only applies to {meta_methods}")
        _env_id(meta_env, f"{where}.meta_train_env", domain)
    tasks = _int_list(entry["tasks"], f"{where}.tasks") if "tasks" in entry else None
    seeds = _int_list(entry["seeds"], f"{where}.seeds") if "seeds" in entry else None
    meta = entry.get("meta")
    if meta is not None and (not spec.meta_trained or not isinstance(meta, str) or not meta.startswith("pretrained:")):
        raise SuiteError(f"field '{where}.meta' must be pretrained:NAME on a meta method ({meta_methods}), got {meta!r}")
    episodes = entry.get("episodes")
    if episodes is not None and (not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1):
        raise SuiteError(f"field '{where}.episodes' must be a positive integer, got {episodes!r}")
    return Method(
        name=name, method=method, args=tuple(args), meta_train_env=meta_env, tasks=tasks, seeds=seeds, meta=meta, episodes=episodes
    )


def parse_suite(data: Any, source: str = "<suite>") -> Suite:
    """Validate a suite mapping (as read from YAML)."""
    if not isinstance(data, dict):
        raise SuiteError(f"{source}: a suite must be a mapping of fields, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(Suite)} | {"target_env", "tasks"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SuiteError(f"{source}: unknown field(s) {unknown}")
    try:
        name = _need(data, "name", str)
        domain = _need(data, "domain", str)
        if domain not in DOMAINS:
            raise SuiteError(f"field 'domain' must be one of {', '.join(DOMAINS)}, got {domain!r}")
        preset = _need(data, "preset", str)
        if preset not in PRESETS:
            raise SuiteError(f"field 'preset' must be one of {', '.join(PRESETS)}, got {preset!r}")
        dataset = _need(data, "dataset", dict)
        meta_train_env = _env_id(_need(data, "meta_train_env", str), "meta_train_env", domain)
        if "targets" in data:
            if "target_env" in data or "tasks" in data:
                raise SuiteError("give either 'targets' or 'target_env' with 'tasks', not both")
            raw = _need(data, "targets", list)
            if not raw:
                raise SuiteError("field 'targets' must list at least one target")
            targets = []
            for k, t in enumerate(raw):
                if not isinstance(t, dict):
                    raise SuiteError(f"field 'targets[{k}]' must be a mapping with 'env' and 'tasks'")
                env = _env_id(_need(t, "env", str, f"targets[{k}]."), f"targets[{k}].env", domain)
                targets.append(Target(env, _task_ids(t.get("tasks"), f"targets[{k}].tasks", env)))
        else:
            env = _env_id(_need(data, "target_env", str), "target_env", domain)
            targets = [Target(env, _task_ids(data.get("tasks"), "tasks", env))]
        seeds = _int_list(data.get("seeds"), "seeds")
        episodes = _need(data, "episodes", int)
        if episodes < 1:
            raise SuiteError(f"field 'episodes' must be positive, got {episodes}")
        condition = data.get("condition_episodes", 20)
        if not isinstance(condition, int) or isinstance(condition, bool) or not 0 <= condition < episodes:
            raise SuiteError(f"field 'condition_episodes' must be an integer in [0, episodes), got {condition!r}")
        skills_seed = data.get("skills_seed", 0)
        if not isinstance(skills_seed, int) or isinstance(skills_seed, bool) or skills_seed < 0:
            raise SuiteError(f"field 'skills_seed' must be a non-negative integer, got {skills_seed!r}")
        meta_seed = data.get("meta_seed")
        if meta_seed is not None and (not isinstance(meta_seed, int) or isinstance(meta_seed, bool) or meta_seed < 0):
            raise SuiteError(f"field 'meta_seed' must be a non-negative integer, got {meta_seed!r}")
        methods = tuple(_method(m, k, domain) for k, m in enumerate(_need(data, "methods", list)))
        if not methods:
            raise SuiteError("field 'methods' must list at least one method")
        for m in methods:
            if m.episodes is not None and registry.get(m.method).conditioned and m.episodes <= condition:
                raise SuiteError(f"method {m.name!r}: episodes {m.episodes} must exceed condition_episodes {condition}")
        names = [m.name for m in methods]
        if len(set(names)) != len(names):
            raise SuiteError(f"field 'methods' repeats a name: {names}")
        skills = data.get("skills")
        if skills is not None and (not isinstance(skills, str) or not skills.startswith("pretrained:")):
            raise SuiteError(f"field 'skills' must be pretrained:NAME, got {skills!r}")
        description = data.get("description", "")
        if not isinstance(description, str):
            raise SuiteError("field 'description' must be a string")
        kwargs = {}
        for key in ("env_kwargs", "meta_env_kwargs", "target_env_kwargs"):
            kwargs[key] = data.get(key, {})
            if not isinstance(kwargs[key], dict):
                raise SuiteError(f"field {key!r} must be a mapping, got {kwargs[key]!r}")
            if kwargs[key] and any(not registry.get(m.method).env_kwargs for m in methods):
                takers = ", ".join(m.name for m in registry.list_methods() if m.env_kwargs)
                raise SuiteError(f"field {key!r} applies to {takers} only; the suite also runs other methods")
    except SuiteError as err:
        raise SuiteError(f"{source}: {err}") from None
    return Suite(
        name=name,
        domain=domain,
        preset=preset,
        dataset=dict(dataset),
        meta_train_env=meta_train_env,
        targets=tuple(targets),
        seeds=seeds,
        episodes=episodes,
        methods=methods,
        condition_episodes=condition,
        skills_seed=skills_seed,
        meta_seed=meta_seed,
        skills=skills,
        description=description,
        env_kwargs=dict(kwargs["env_kwargs"]),
        meta_env_kwargs=dict(kwargs["meta_env_kwargs"]),
        target_env_kwargs=dict(kwargs["target_env_kwargs"]),
    )


def load_suite(name_or_path: str) -> Suite:
    """Load a suite by name (``benchmarks/suites/NAME.yaml``) or by path."""
    import yaml

    path = Path(name_or_path)
    if not path.exists():
        path = SUITES_DIR / f"{name_or_path}.yaml"
    if not path.exists():
        known = sorted(p.stem for p in SUITES_DIR.glob("*.yaml"))
        raise SuiteError(f"no suite {name_or_path!r}: not a file, and not one of {', '.join(known)}")
    if not path.is_file():
        raise SuiteError(f"{path} is not a suite file (a folder?)")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise SuiteError(f"{path}: not valid YAML: {' '.join(str(err).split())}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SuiteError(f"{path}: cannot be read: {err}") from None
    return parse_suite(data, source=str(path))
