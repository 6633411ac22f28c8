name: maze-paper
description: The paper's maze experiment - 40 meta-training tasks, all 10 target tasks, 5 seeds, 500 episodes. GPU or cluster sized.
domain: maze
preset: paper
dataset: {preset: paper, seed: 0}
meta_train_env: DCMRLMaze-train-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
seeds: [0, 1, 2, 3, 4]
episodes: 500
condition_episodes: 20
methods: [sac, spirl, simpl, dcmrl, pearl, pearl-ft, mtrl]
