name: maze-smoke
description: Seconds-sized end-to-end check of every stage on the maze (used by the tests). Numbers mean nothing.
domain: maze
preset: smoke
dataset: {preset: smoke, seed: 0}
meta_train_env: DCMRLMaze-train10-v0
target_env: DCMRLMaze-target-v0
tasks: [0]
seeds: [0]
episodes: 3
condition_episodes: 1
methods: [sac, spirl, simpl, dcmrl, pearl, pearl-ft, mtrl]
