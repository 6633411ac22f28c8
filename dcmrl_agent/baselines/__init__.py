"""The paper's baselines beside DCMRL, each on the same target tasks and budgets.

* :mod:`~dcmrl_agent.baselines.spirl`: SPiRL, KL-regularised SAC on the skill prior from scratch;
* :mod:`~dcmrl_agent.baselines.sac`: SAC (Stable-Baselines3) on raw actions;
* SiMPL is DCMRL's meta-training with its additions off (:func:`dcmrl_agent.meta.config.with_switches`),
  run by ``dcmrl baseline simpl``.
"""

from dcmrl_agent.baselines.common import BaselineResult
from dcmrl_agent.baselines.sac import run_sac
from dcmrl_agent.baselines.spirl import run_spirl

__all__ = ["BaselineResult", "run_sac", "run_spirl"]
