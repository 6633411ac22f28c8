"""MTRL: per-task skill policies distilled Distral-style into one shared policy, over the pre-trained skills.

One folder, one job per module (the shape of every method here):

* :mod:`~dcmrl_agent.baselines.mtrl.config`: :class:`MTRLConfig`, its presets, the target-task stage's SPiRL config;
* :mod:`~dcmrl_agent.baselines.mtrl.model`: the task and shared policies, the critics, the run loader;
* :mod:`~dcmrl_agent.baselines.mtrl.losses`: the per-task SAC losses, the distillation, the fit to the skill prior;
* :mod:`~dcmrl_agent.baselines.mtrl.train`: training on the task family (``dcmrl baseline mtrl``);
* :mod:`~dcmrl_agent.baselines.mtrl.adapt`: the target-task stage (``dcmrl adapt --meta MTRL_RUN``);
* :mod:`~dcmrl_agent.baselines.mtrl.cli`: those two commands' options.
"""

from __future__ import annotations

from dcmrl_envs.lazy import lazy_names

#: the modules and the names they define (loaded on first access: the CLI builds its parser without torch)
_WHERE, __getattr__ = lazy_names(__name__, {
    "dcmrl_agent.baselines.mtrl.config": ("MTRLConfig", "STAGE", "finetune_config_from", "mtrl_config_from", "mtrl_preset"),
    "dcmrl_agent.baselines.mtrl.model": ("MTRLAgent", "load_shared_policy"),
    "dcmrl_agent.baselines.mtrl.losses": ("fit_to_prior", "mtrl_losses"),
    "dcmrl_agent.baselines.mtrl.train": ("MTRLResult", "progress_fields", "train_mtrl"),
    "dcmrl_agent.baselines.mtrl.adapt": ("SharedStartSAC", "evaluate_shared", "finetune_mtrl"),
})  # fmt: skip
__all__ = sorted(_WHERE)
