name: maze-ntasks
description: Effect of the number of meta-training tasks (10, 20, 40) on adaptation to the 10 target goals.
domain: maze
preset: paper
dataset: {preset: paper, seed: 0}
meta_train_env: DCMRLMaze-train-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
seeds: [0, 1, 2, 3, 4]
episodes: 500
condition_episodes: 20
methods:
  - {name: simpl-10, method: simpl, meta_train_env: DCMRLMaze-train10-v0}
  - {name: simpl-20, method: simpl, meta_train_env: DCMRLMaze-train20-v0}
  - {name: simpl-40, method: simpl, meta_train_env: DCMRLMaze-train-v0}
  - {name: dcmrl-10, method: dcmrl, meta_train_env: DCMRLMaze-train10-v0}
  - {name: dcmrl-20, method: dcmrl, meta_train_env: DCMRLMaze-train20-v0}
  - {name: dcmrl-40, method: dcmrl, meta_train_env: DCMRLMaze-train-v0}
