"""dcmrl_agent: skill pre-training, KL-regularised SAC over skills, meta-training and baselines for DCMRL.

Modules are imported on demand (``from dcmrl_agent.skills import pretrain_skills``); importing the
package itself loads nothing heavy. The ``dcmrl`` console script is :func:`dcmrl_agent.cli.main`.
"""

__all__: list[str] = []
