name: kitchen-paper
description: The paper's kitchen experiment - 23 meta-training orderings, all 10 target orderings, 5 seeds, 200 episodes.
domain: kitchen
preset: paper
dataset: {episodes: 600, seed: 0}
meta_train_env: DCMRLKitchen-train-v0
target_env: DCMRLKitchen-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
seeds: [0, 1, 2, 3, 4]
episodes: 200
condition_episodes: 20
methods: [sac, spirl, simpl, dcmrl, pearl, pearl-ft, mtrl]
