"""dcmrl_agent: skill pre-training, KL-regularised SAC over skills, meta-training and baselines for DCMRL.

The subpackages follow the pipeline (offline data -> skills -> meta-training -> adaptation, the
baselines beside it)::

    skills/      stage 1: skill model, pre-training, skill env, skill evaluation
    meta/        stage 2: DCMRL / SiMPL meta-training (encoder, triplet loss, GQ-VAEs, agent, losses, loop)
    adapt.py     stage 3: meta-testing on a target task (condition, then fine-tune)
    baselines/   SPiRL and SAC on one target task (SiMPL is meta/ with DCMRL's additions off)
    rl/          KL-regularised SAC over skills, the replay buffer
    common/      configs, checkpoints, networks, envs, the lockstep collector, logs
    cli.py       the ``dcmrl`` console script: parses and dispatches only

Importing the package itself loads nothing heavy; ``dcmrl`` is :func:`dcmrl_agent.cli.main`.
"""

__all__: list[str] = []
