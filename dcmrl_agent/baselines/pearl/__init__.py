"""PEARL (Rakelly et al. 2019) on primitive actions, and PEARL-ft / the from-scratch SAC control at meta-test.

One folder, one job per module (the shape of every method here):

* :mod:`~dcmrl_agent.baselines.pearl.config`: :class:`PearlConfig` / :class:`PearlAdaptConfig` and their presets;
* :mod:`~dcmrl_agent.baselines.pearl.model`: the product-of-Gaussians encoder, the SAC agent, the run loader;
* :mod:`~dcmrl_agent.baselines.pearl.losses`: SAC's losses with the context, the encoder's KL;
* :mod:`~dcmrl_agent.baselines.pearl.buffers`: per-task encoder / RL buffers, lockstep collection;
* :mod:`~dcmrl_agent.baselines.pearl.train`: meta-training (``dcmrl baseline pearl``);
* :mod:`~dcmrl_agent.baselines.pearl.adapt`: meta-test (``dcmrl adapt --meta PEARL_RUN``);
* :mod:`~dcmrl_agent.baselines.pearl.cli`: those two commands' options.
"""

from __future__ import annotations

from dcmrl_envs.lazy import lazy_names

#: the modules and the names they define (loaded on first access: the CLI builds its parser without torch)
_WHERE, __getattr__ = lazy_names(__name__, {
    "dcmrl_agent.baselines.pearl.config": ("PearlAdaptConfig", "PearlConfig", "STAGE", "pearl_adapt_config_from",
                                           "pearl_adapt_preset", "pearl_config_from", "pearl_preset"),
    "dcmrl_agent.baselines.pearl.model": ("PearlAgent", "PearlEncoder", "load_pearl_agent", "product_of_gaussians",
                                          "tanh_log_prob", "transition_features"),
    "dcmrl_agent.baselines.pearl.losses": ("PearlBatch", "pearl_losses", "sac_losses"),
    "dcmrl_agent.baselines.pearl.buffers": ("PearlBuffers", "collect_primitive", "tanh_actions"),
    "dcmrl_agent.baselines.pearl.train": ("PearlResult", "meta_train_pearl"),
})  # fmt: skip
__all__ = sorted(_WHERE)
