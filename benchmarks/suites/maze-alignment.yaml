name: maze-alignment
description: Meta-training and target task distribution analysis - meta-train on the top of the maze, adapt to aligned (top) and misaligned (bottom) target goals.
domain: maze
preset: paper
dataset: {preset: paper, seed: 0}
meta_train_env: DCMRLMaze-top-train-v0
targets:
  - {env: DCMRLMaze-top-target-v0, tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  - {env: DCMRLMaze-bottom-target-v0, tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
seeds: [0, 1, 2, 3, 4]
episodes: 500
condition_episodes: 20
methods: [spirl, simpl, dcmrl]
