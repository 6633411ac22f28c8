name: maze-quick
description: CPU-sized maze comparison (quick presets) on 3 target tasks, 2 adaptation seeds of one meta-training (seed 0). Measured on a shared 2-core CPU - 75 min wall time with --workers 2.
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
