"""Stage 2: DCMRL meta-training (and SiMPL, the same code path with DCMRL's additions off).

Read in this order:

* :mod:`~dcmrl_agent.meta.config`: :class:`MetaConfig` and its presets, the ablation switches;
* :mod:`~dcmrl_agent.meta.encoder`: the set-transformer task encoder ``q(c | X)``;
* :mod:`~dcmrl_agent.meta.contrastive`: the two-stage sampler and the cosine triplet loss;
* :mod:`~dcmrl_agent.meta.gqvae`: Gaussian-quantised VAEs on contexts and skills;
* :mod:`~dcmrl_agent.meta.agent`: the meta-learner (residual skill policy, Q-functions, KL coefficients);
* :mod:`~dcmrl_agent.meta.buffers`: per-task encoder and actor-critic buffers;
* :mod:`~dcmrl_agent.meta.actor_critic`: the KL-regularised actor-critic losses over skills, which
  meta-testing (:mod:`dcmrl_agent.adapt`) shares;
* :mod:`~dcmrl_agent.meta.losses`: every loss of one update;
* :mod:`~dcmrl_agent.meta.train`: the loop (``dcmrl meta-train``, ``dcmrl baseline simpl``).
"""

from dcmrl_agent.meta.agent import MetaAgent, load_meta_agent
from dcmrl_agent.meta.config import MetaConfig, meta_preset, with_switches
from dcmrl_agent.meta.train import MetaTrainResult, meta_train

__all__ = ["MetaAgent", "MetaConfig", "MetaTrainResult", "load_meta_agent", "meta_preset", "meta_train", "with_switches"]
