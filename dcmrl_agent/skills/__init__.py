"""Stage 1: skills from offline data (SPiRL-style), and how to look at them.

* :mod:`~dcmrl_agent.skills.data`: complete episodes from a Minari dataset, H-step chunks;
* :mod:`~dcmrl_agent.skills.model`: skill encoder, closed-loop skill policy and skill prior;
* :mod:`~dcmrl_agent.skills.pretrain`: the training loop (``dcmrl pretrain-skills``);
* :mod:`~dcmrl_agent.skills.skill_env`: a Gymnasium wrapper whose action is a skill;
* :mod:`~dcmrl_agent.skills.evaluate` / :mod:`~dcmrl_agent.skills.evaluate_kitchen`: prior-driven
  skills against random actions (``dcmrl evaluate skills``).
"""

from dcmrl_agent.skills.data import DatasetError, load_episodes
from dcmrl_agent.skills.model import STAGE, SkillModel, load_skill_model
from dcmrl_agent.skills.pretrain import SkillTrainResult, pretrain_skills
from dcmrl_agent.skills.skill_env import SkillEnv, TorchSkillPolicy

__all__ = [
    "STAGE", "DatasetError", "SkillEnv", "SkillModel", "SkillTrainResult", "TorchSkillPolicy", "load_episodes",
    "load_skill_model", "pretrain_skills",
]  # fmt: skip
