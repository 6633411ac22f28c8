name: kitchen-quick
description: CPU-sized kitchen comparison (quick presets) on 3 target orderings and 1 seed. Measured on a shared 2-core CPU - stage times add up to 66 min, 33 min of wall time with --workers 2 --cpus-per-trial 1.
domain: kitchen
preset: quick
dataset: {episodes: 100, seed: 0}
meta_train_env: DCMRLKitchen-train-v0
target_env: DCMRLKitchen-target-v0
tasks: [0, 1, 2]
seeds: [0]
episodes: 20
condition_episodes: 5
methods: [sac, spirl, simpl, dcmrl, pearl, pearl-ft, mtrl]
