name: maze-quick
description: CPU-sized maze comparison (quick presets) on 3 target tasks, 2 adaptation seeds of one meta-training (seed 0). Each skill-based meta-training costs about 2 CPU-hours (300 epochs, docs/fidelity.md); with --workers 2 the whole suite takes a few hours.
domain: maze
preset: quick
dataset: {preset: quick, seed: 0}
meta_train_env: DCMRLMaze-train10-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 1, 2]
seeds: [0, 1]
meta_seed: 0
episodes: 50
condition_episodes: 20
methods: [dcmrl, simpl, spirl, sac, pearl, pearl-ft, mtrl]
