"""KL-regularised SAC over skills: the high-level learner of SPiRL, and the replay buffer every
skill-level learner uses (with the frozen skill prior's outputs cached per transition)."""

from dcmrl_agent.rl.replay import Batch, ReplayBuffer
from dcmrl_agent.rl.sac import KLSAC, Callback, learn

__all__ = ["KLSAC", "Batch", "Callback", "ReplayBuffer", "learn"]
