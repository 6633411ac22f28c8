"""The method registry: one table of every method the project trains, compares and reports.

Each entry (:class:`MethodSpec`) says how a method is trained and meta-tested (entry points as
``"module:attribute"`` strings, resolved only when asked: :func:`resolve`), which config class and
preset it runs with, whether it needs the pre-trained skills, has a meta-training stage and starts
its trials with conditioning episodes, how the report names and orders it, and the levels the
papers report for it. The benchmark runner (``benchmarks.suite``, ``benchmarks.stages``), the
report (``benchmarks.report``, :mod:`dcmrl_agent.scoring`) and the CLI's ``baseline`` help read this
table instead of keeping their own lists::

    >>> import dcmrl_agent
    >>> [m.name for m in dcmrl_agent.list_methods()]
    ['sac', 'spirl', 'simpl', 'dcmrl', 'pearl', 'pearl-ft', 'pearl-sac', 'mtrl']

Adding a method is its folder (trainer, meta-test, config) plus one entry in :data:`METHODS`; the
runner then plans its stages by its ``family`` (:data:`FAMILIES`), the suites accept its name and
the report labels and ranks it. ``tests/agent/test_methods.py`` checks every entry against the
runner, the CLI and the report.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Optional

#: how a method's stages are built (``benchmarks.stages``):
#: ``single-task``: no meta-training; each trial trains the method on its target task (``dcmrl baseline NAME``);
#: ``skill-meta``: meta-training over the skills, trials run ``dcmrl adapt`` (DCMRL's code path);
#: ``baseline-meta``: a baseline's meta-training (``dcmrl baseline NAME``), trials run ``dcmrl adapt``,
#: which dispatches on the meta run to the baseline's own meta-test (``benchmarks.stages_baselines``)
FAMILIES = ("single-task", "skill-meta", "baseline-meta")


@dataclass(frozen=True)
class PaperLevel:
    """A level read off a paper's figure: ``label`` at episodes ``first..last`` of ``domain``'s target tasks.

    ``first == last`` is drawn as a marker, otherwise as a dashed segment (:mod:`benchmarks.report`).
    """

    domain: str
    label: str
    first: int
    last: int
    level: float
    colour: str = "gray"


@dataclass(frozen=True)
class MethodSpec:
    """One method of the registry.

    :param name: the method's name in suites, stage configs and reports (``dcmrl``, ``pearl-ft``...)
    :param label: how reports and the docs' tables name it (``DCMRL``, ``PEARL-ft``...)
    :param rank: order of the report's rows and of each pair's "X" in P(X > Y): lower first (the
        more elaborate method), ties in the suite's order
    :param family: how its stages are built, one of :data:`FAMILIES`
    :param command: the ``dcmrl`` subcommand of its training (its meta-training for a meta method)
    :param trainer: ``"module:function"`` of its training (meta-training) loop
    :param config: ``"module:Class"`` of its training config
    :param preset: ``"module:function"`` ``(preset, domain) -> config`` of its training config
    :param meta_test: ``"module:function"`` of its meta-test on a target task (meta methods only)
    :param test_config: ``"module:Class"`` of its meta-test's config
    :param test_preset: ``"module:function"`` ``(preset, domain) -> config`` of its meta-test's config
    :param needs_skills: whether it needs the pre-trained skills (``--skills``)
    :param meta_trained: whether it has a meta-training stage (its trials adapt a meta-trained model)
    :param conditioned: whether its trials start with conditioning episodes (they count in the budget)
    :param meta_stage: the meta-training stage it shares with other methods (PEARL's three methods
        share one PEARL meta-training); ``None``: its own
    :param test_args: flags of ``dcmrl adapt`` that select this method's meta-test of the shared run
    :param env_kwargs: whether a suite may give its envs ``gym.make`` kwargs (``--env-kwargs``)
    :param meta_key_omits: preset fields left out of its meta stage's key (fields added after stages
        were run, so that those stages stay valid)
    :param paper_levels: the levels the papers report for it, drawn on the report's curves
    :param summary: one line on what it is
    """

    name: str
    label: str
    rank: int
    family: str
    command: tuple[str, ...]
    trainer: str
    config: str
    preset: str
    meta_test: Optional[str] = None
    test_config: Optional[str] = None
    test_preset: Optional[str] = None
    needs_skills: bool = False
    meta_trained: bool = False
    conditioned: bool = False
    meta_stage: Optional[str] = None
    test_args: tuple[str, ...] = ()
    env_kwargs: bool = False
    meta_key_omits: tuple[str, ...] = ()
    paper_levels: tuple[PaperLevel, ...] = ()
    summary: str = ""

    @property
    def meta_trainer(self) -> str:
        """The name of the method whose meta-training this method's trials adapt (its own, or the shared one)."""
        return self.meta_stage or self.name

    def train_preset(self, preset: str, domain: str) -> Any:
        """The resolved preset of its training (meta-training) config."""
        return resolve(self.preset)(preset, domain)

    def trial_preset(self, preset: str, domain: str) -> Any:
        """The resolved preset a trial runs with: the meta-test's, or the training's for a single-task method."""
        return resolve(self.test_preset or self.preset)(preset, domain)


def resolve(path: str) -> Any:
    """The object that ``"package.module:attribute"`` names (imported now, not when the registry is)."""
    module, _, attribute = path.partition(":")
    if not attribute:
        raise ValueError(f"{path!r} is not 'module:attribute'")
    return getattr(importlib.import_module(module), attribute)


def mtrl_finetune_preset(preset: str, domain: str = "maze") -> Any:
    """MTRL's fine-tuning config at ``preset``: the baseline preset with the shared policy's network sizes."""
    mtrl_preset: Callable[[str, str], Any] = resolve(_MTRL + ":mtrl_preset")
    return resolve(_MTRL + ":finetune_config_from")(preset, domain, mtrl_preset(preset, domain))


_MTRL = "dcmrl_agent.baselines.mtrl"
_PEARL = "dcmrl_agent.baselines.pearl"
_BASELINE = {"config": "dcmrl_agent.common.config:BaselineConfig", "preset": "dcmrl_agent.common.config:baseline_preset"}
_SKILL_META = {
    "family": "skill-meta", "trainer": "dcmrl_agent.meta.train:meta_train", "config": "dcmrl_agent.meta.config:MetaConfig",
    "preset": "dcmrl_agent.meta.config:meta_preset", "meta_test": "dcmrl_agent.adapt:adapt",
    "test_config": "dcmrl_agent.adapt:AdaptConfig", "test_preset": "dcmrl_agent.adapt:adapt_preset",
    "needs_skills": True, "meta_trained": True, "conditioned": True,
}  # fmt: skip
_PEARL_FAMILY = {
    "rank": 4, "family": "baseline-meta", "command": ("baseline", "pearl"), "trainer": f"{_PEARL}:meta_train_pearl",
    "config": f"{_PEARL}:PearlConfig", "preset": f"{_PEARL}:pearl_preset", "meta_test": f"{_PEARL}.adapt:adapt_pearl",
    "test_config": f"{_PEARL}:PearlAdaptConfig", "test_preset": f"{_PEARL}:pearl_adapt_preset",
    "meta_trained": True, "meta_stage": "pearl", "env_kwargs": True,
}  # fmt: skip


def _levels(label: str, colour: str, **by_domain: tuple[tuple[int, int, float], ...]) -> tuple[PaperLevel, ...]:
    return tuple(PaperLevel(domain, label, *level, colour=colour) for domain, levels in by_domain.items() for level in levels)


#: the registry, in the suites' documented order. Levels read off the SiMPL paper's figures (as
#: summarised in the project's reference notes); its meta-learners' curves start at episode 21, after
#: 20 conditioning episodes that are not logged: "SiMPL at episode 20" is drawn at episode 21.
METHODS: dict[str, MethodSpec] = {
    m.name: m
    for m in (
        MethodSpec(
            "sac", "SAC", 3, "single-task", ("baseline", "sac"), "dcmrl_agent.baselines.sac:run_sac", **_BASELINE,
            paper_levels=(PaperLevel("maze", "SAC (paper, at most)", 1, 500, 0.10), PaperLevel("kitchen", "SAC (paper)", 1, 200, 0.10)),
            summary="SB3 SAC on raw actions, from scratch on one target task",
        ),
        MethodSpec(
            "spirl", "SPiRL", 2, "single-task", ("baseline", "spirl"), "dcmrl_agent.baselines.spirl:run_spirl", **_BASELINE,
            needs_skills=True, paper_levels=_levels("SPiRL (paper)", "saddlebrown", maze=((500, 500, 0.87),), kitchen=((200, 200, 2.20),)),
            summary="KL-SAC over the skills, regularised to the skill prior, on one target task",
        ),
        MethodSpec(
            "simpl", "SiMPL", 1, command=("baseline", "simpl"), **_SKILL_META, meta_key_omits=("critic_clips_skills",),
            paper_levels=_levels(
                "SiMPL (paper)", "black", maze=((21, 21, 0.43), (60, 100, 0.90), (350, 500, 1.00)),
                kitchen=((21, 21, 1.70), (100, 100, 2.55), (200, 200, 2.70)),
            ),
            summary="meta-RL over skills: DCMRL's code path with its additions off",
        ),
        MethodSpec("dcmrl", "DCMRL", 0, command=("meta-train",), **_SKILL_META,
                   summary="SiMPL plus the triplet loss, the GQ-VAEs and goal forcing (the paper's method)"),
        MethodSpec("pearl", "PEARL", **_PEARL_FAMILY, conditioned=True, test_args=("--no-fine-tune",),
                   summary="PEARL on raw actions: the posterior of its conditioning episodes, no fine-tuning"),
        MethodSpec("pearl-ft", "PEARL-ft", **_PEARL_FAMILY, conditioned=True,
                   summary="PEARL, then fine-tuned on the target task after its conditioning episodes"),
        MethodSpec("pearl-sac", "SAC (PEARL's learner, from scratch)", **_PEARL_FAMILY, test_args=("--from-scratch",),
                   summary="PEARL's SAC learner from scratch on the target task (no meta-training used)"),
        MethodSpec(
            "mtrl", "MTRL", 4, "baseline-meta", ("baseline", "mtrl"), f"{_MTRL}:train_mtrl", f"{_MTRL}:MTRLConfig",
            f"{_MTRL}:mtrl_preset", meta_test=f"{_MTRL}:finetune_mtrl", test_config=_BASELINE["config"],
            test_preset="dcmrl_agent.methods:mtrl_finetune_preset", needs_skills=True, meta_trained=True,
            summary="multi-task RL over skills, one shared policy fine-tuned on the target task",
        ),
    )
}  # fmt: skip


def list_methods() -> tuple[MethodSpec, ...]:
    """Every registered method, in the registry's order."""
    return tuple(METHODS.values())


def names() -> tuple[str, ...]:
    """The names of every registered method."""
    return tuple(METHODS)


def get(name: str) -> MethodSpec:
    """The registered method ``name``; :class:`KeyError` naming the known ones otherwise."""
    try:
        return METHODS[name]
    except KeyError:
        raise KeyError(f"unknown method {name!r} (one of {', '.join(METHODS)})") from None


def find(name: Optional[str]) -> Optional[MethodSpec]:
    """The registered method ``name``, ``None`` for an unknown name (a variant's or an older file's)."""
    return METHODS.get(name) if name is not None else None


def baseline_summary(short: bool = False) -> str:
    """What ``dcmrl baseline`` runs, from the registry (the CLI's help): each baseline and how it is adapted."""
    found = [m for m in METHODS.values() if m.command[0] == "baseline"]
    single = ", ".join(m.command[1] for m in found if not m.meta_trained)
    meta = ", ".join(dict.fromkeys(m.command[1] for m in found if m.meta_trained))
    if short:
        return f"{single} on one target task; {meta} meta-training"
    return (f"The baselines: {single} train on one target task; {meta} meta-train "
            "(meta-test them with dcmrl adapt --meta RUN). Methods: dcmrl_agent.list_methods().")  # fmt: skip


def rank(name: str) -> int:
    """The report's rank of method ``name`` (an unknown name ties with the last-ranked methods)."""
    spec = find(name)
    return spec.rank if spec is not None else max((m.rank for m in METHODS.values()), default=0)


def is_meta(name: Optional[str]) -> bool:
    """Whether ``name`` is a registered method with a meta-training stage."""
    spec = find(name)
    return spec is not None and spec.meta_trained
