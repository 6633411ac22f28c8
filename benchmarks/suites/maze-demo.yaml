name: maze-demo
description: The README's main job - the whole pipeline (dataset, skills, meta-training, adaptation, baselines) on small defaults, in a few minutes on a laptop CPU. Smoke-sized networks and budgets - the curves show the machinery, not the methods' real performance.
domain: maze
preset: smoke
dataset: {preset: smoke, seed: 0}
meta_train_env: DCMRLMaze-train10-v0
target_env: DCMRLMaze-target-v0
tasks: [0]
seeds: [0]
episodes: 20
condition_episodes: 5
methods: [sac, spirl, simpl, dcmrl]
